"""One campaign trial, run in whatever process gets it (the campaign's own, a pool worker, a Dask worker).

Cost per trial: the closed loop is built (planned, tuned, assembled) once per *structurally distinct* scenario
and kept in a per-process cache; trials that differ only in context fields (``spec.context_fields``: disturbance
amplitudes, timing and seeds, mass and inertia scales, the sensor-noise seed, and with
``controller.gains_in_context`` the gain scales) reuse it with a fresh Simulator and context, so a trial
costs its ``AdvanceTo`` plus reading the log back.
"""

import dataclasses
import time
from collections import OrderedDict

from diagrams.scenario import Scenario

CACHE_SIZE = 4
_CACHE: "OrderedDict[str, object]" = OrderedDict()
STATS = {"builds": 0, "reuses": 0}
"""Per-process counts of built and reused closed loops."""


def trial_scenario(trial: dict) -> Scenario:
    """The trial's resolved scenario: the base scenario file (or the case study) with the trial's overrides."""
    from diagrams.scenario import load_scenario

    scenario = load_scenario(trial["scenario_path"] or None, trial["overrides"])
    scenario.outputs = dataclasses.replace(scenario.outputs, plots=False, replay=False, diagram_svg=False)
    return scenario


def structure_key(scenario: Scenario) -> str:
    """The scenario with its context fields set to fixed values: equal keys share one built diagram."""
    from diagrams.scenario import scenario_yaml
    from idse.campaign.spec import context_fields

    s = dataclasses.replace(scenario)
    for group, names in context_fields(scenario).items():
        if not group:
            s = dataclasses.replace(s, **{n: type(getattr(s, n))(0) for n in names})
            continue
        setattr(s, group, dataclasses.replace(getattr(s, group), **{n: type(getattr(getattr(s, group), n))(0)
                                                                   for n in names}))
    return scenario_yaml(s)


_KEYS: dict[tuple, str] = {}


def _trial_structure_key(trial: dict, scenario: Scenario) -> str:
    """``structure_key`` memoized on what determines it: the base file (and its modification time) and the
    overrides other than context fields (dumping the scenario costs tens of milliseconds per trial)."""
    import os

    from idse.campaign.spec import context_fields, context_prefixes

    context = context_prefixes(context_fields(scenario))
    path = trial["scenario_path"]
    stamp = os.stat(path).st_mtime_ns if path else 0
    memo = (path, stamp, tuple(o for o in trial["overrides"] if not o.startswith(context)))
    if memo not in _KEYS:
        if len(_KEYS) > 1000:
            _KEYS.clear()
        _KEYS[memo] = structure_key(scenario)
    return _KEYS[memo]


def built_run(scenario: Scenario, key: str | None = None):
    """A built closed loop for ``scenario`` from the per-process cache, or freshly built (and cached)."""
    from diagrams.run import build_run

    key = key or structure_key(scenario)
    run = _CACHE.get(key)
    if run is None:
        run = build_run(scenario)
        STATS["builds"] += 1
        _CACHE[key] = run
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    else:
        STATS["reuses"] += 1
        _CACHE.move_to_end(key)
    run.scenario = scenario  # only context fields differ from the build's scenario
    return run


def prebuild(trials: list[dict]) -> int:
    """Build (into this process's cache) the closed loop of each distinct structure among ``trials``, up to
    ``CACHE_SIZE``, so that forked workers inherit them; returns how many were built."""
    from idse.campaign.spec import CONTEXT_FIELDS, GAIN_FIELDS, context_prefixes

    plain = context_prefixes(CONTEXT_FIELDS)
    gains = context_prefixes({**CONTEXT_FIELDS, "controller": GAIN_FIELDS})
    seen, built = set(), 0
    for trial in trials:
        skip = gains if "controller.gains_in_context=true" in trial["overrides"] else plain
        key = tuple(o for o in trial["overrides"] if not o.startswith(skip))
        if key in seen:
            continue
        seen.add(key)
        before = STATS["builds"]
        scenario = trial_scenario(trial)
        built_run(scenario, _trial_structure_key(trial, scenario))
        built += STATS["builds"] - before
        if len(_CACHE) >= CACHE_SIZE:
            break
    return built


def run_trial(trial: dict) -> dict:
    """Run one trial; returns its record (JSON-able): the trial, its metrics, times and resolved scenario."""
    from diagrams.run import initialize, run_log, simulate
    from diagrams.scenario import scenario_yaml
    from idse.analysis.metrics import run_metrics
    from idse.analysis.timing import controller_step_times

    start, cpu = time.perf_counter(), time.process_time()
    scenario = trial_scenario(trial)
    builds = STATS["builds"]
    run = built_run(scenario, _trial_structure_key(trial, scenario))
    built = STATS["builds"] > builds
    initialize(run)
    advance_s = simulate(run)
    log = run_log(run)
    timing = controller_step_times(run, log)
    metrics = run_metrics(log, summary={"controller_step_time": timing})
    return {
        **trial,
        "metrics": metrics,
        "controller_step_time": timing,
        "advance_s": advance_s,
        "trial_s": time.perf_counter() - start,
        "cpu_s": time.process_time() - cpu,
        "built": built,
        "scenario_yaml": scenario_yaml(scenario),
    }

