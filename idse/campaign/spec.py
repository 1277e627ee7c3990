"""The typed campaign file and its expansion into trials.

A campaign file (YAML, loaded with pydrake's ``yaml_load_typed``)::

    name: disturbance_sweep
    scenario: case_study.yaml          # base scenario, relative to this file ('' = the case study)
    overrides: [duration_s=4]          # --set style key=value applied to the base scenario
    factors:
      - path: disturbances.base_force_n
        levels: [0.0, 0.5, 1.0]
    trials_per_level: 4
    seed: 1

Every combination of factor levels (and of ``schemes``, when given) runs ``trials_per_level`` times; trial k has
its own seed (from ``seed`` and k), which drives the disturbance realizations (``disturbances.seed``) and, with
``vary_sensor_noise_seed``, the sensor noise (``seed``: the noise generators restart from it in the context, no
rebuild). A factor on ``controller.kp_scale`` / ``ki_scale`` / ``kd_scale`` turns on
``controller.gains_in_context``: the firmware_pid scheme's P/I/D registers then vary per trial in the context.
"""

import dataclasses
import hashlib
import itertools
import math
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from models.constraints import checked, each, in_range, integer, length, non_empty, text, validate
from models.errors import IdseError

DEFAULT_METRICS = ["tracking_ee_m_rms", "tracking_joint_deg_rms", "power_mean_w", "controller_step_time_median_s"]

METRIC_PREFIXES = ("tracking_", "power_", "energy_", "chattering_power", "controller_step_time_", "log_rate_hz")
"""Names of the metrics a trial records (``idse.analysis.metrics.run_metrics`` and the step time)."""
MAX_TRIALS = 100_000

CONTEXT_FIELDS = {
    "": ("seed",),
    "disturbances": ("base_force_n", "base_torque_nm", "pulse_start_s", "pulse_duration_s", "pulse_interval_s",
                     "joint_torque_noise_nm", "seed"),
    "model_errors": ("mass_scale", "inertia_scale"),
}
"""Scenario fields a built diagram takes through its context: trials differing only in them share one build
(``""``: top-level fields; ``seed`` restarts the sensor-noise generators, ``systems.noise.reseed_noise``)."""
GAIN_FIELDS = ("kp_scale", "ki_scale", "kd_scale")
"""``controller`` fields that are context fields when ``controller.gains_in_context`` holds (firmware_pid)."""


def context_fields(scenario) -> dict[str, tuple]:
    """``CONTEXT_FIELDS`` plus the gain scales when this scenario takes them through the context."""
    from diagrams.run import gains_through_context

    if gains_through_context(scenario):
        return {**CONTEXT_FIELDS, "controller": GAIN_FIELDS}
    return CONTEXT_FIELDS


def context_prefixes(fields: dict[str, tuple]) -> tuple[str, ...]:
    """The ``key=`` override prefixes of ``fields``."""
    return tuple(f"{group}.{name}=" if group else f"{name}=" for group, names in fields.items() for name in names)


@dataclass
class Factor:
    """One factor of the campaign: a numeric scenario field (dotted path) and its levels."""

    path: str = checked("", text(200, allow_empty=False))
    levels: list[float] = checked(non_empty(), each(in_range(-1e12, 1e12)), default_factory=list)


@dataclass
class CampaignSpec:
    name: str = checked("campaign", text(200, allow_empty=False))
    scenario: str = checked("", text(4096))
    """Base scenario file, relative to the campaign file; empty: the case study."""
    overrides: list[str] = checked(each(text(10_000)), length(0, 1000), default_factory=list)
    """``key=value`` overrides of the base scenario (as ``--set``), e.g. ``duration_s=4``."""
    factors: list[Factor] = checked(length(0, 20), default_factory=list)
    schemes: list[str] = checked(each(text(200, allow_empty=False)), length(0, 20), default_factory=list)
    """Control schemes to compare (``controller.scheme`` values); empty: the scenario's own."""
    trials_per_level: int = checked(5, integer(1, 100000))
    seed: int = checked(0, integer(0))
    vary_sensor_noise_seed: bool = False
    """Also give each trial its own sensor-noise seed (set in the context: the build is shared)."""
    metrics: list[str] = checked(each(text(200, allow_empty=False)), length(1, 100),
                                 default_factory=lambda: list(DEFAULT_METRICS))
    """Metrics tabulated, plotted and (with two schemes) compared."""
    alpha: float = checked(0.1, in_range(0.0, 1.0, lo_open=True, hi_open=True))
    """Significance level of confidence bands and scheme comparisons (0.1: 90 % confidence)."""
    tolerances: dict[str, float] = checked(each(in_range(0.0, 1e12)), default_factory=dict)
    """Per metric, the tolerance delta of the scheme comparison (Eq. 7-8); 0 when not given."""


def _field_type(path: str):
    """The type of the Scenario field at dotted ``path``; an IdseError if there is none."""
    from diagrams.scenario import Scenario

    node = Scenario
    parts = path.split(".")
    for k, part in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(node)} if dataclasses.is_dataclass(node) else {}
        if part not in fields:
            raise IdseError(f"unknown scenario field '{path}'")
        node = typing.get_type_hints(node)[part]
        if k < len(parts) - 1 and not dataclasses.is_dataclass(node):
            raise IdseError(f"unknown scenario field '{path}' ('{part}' has no fields)")
    if node not in (int, float):
        raise IdseError(f"scenario field '{path}' is not a number")
    return node


def load_campaign(path) -> tuple[CampaignSpec, Path]:
    """The campaign file, validated; returns (spec, base scenario path or None)."""
    from models.yamlio import load_typed

    p = Path(path)
    spec = load_typed(p, CampaignSpec, defaults=CampaignSpec())
    validate(spec)
    if not spec.factors and len(spec.schemes) < 2:
        raise IdseError(f"{p}: factors: a campaign needs at least one factor or two schemes")
    for i, f in enumerate(spec.factors):
        try:
            _field_type(f.path)
        except IdseError as e:
            raise IdseError(f"factors[{i}].path: {e}") from None
    if len({f.path for f in spec.factors}) != len(spec.factors):
        raise IdseError("factors: a field appears twice")
    for i, m in enumerate(spec.metrics):
        if not m.startswith(METRIC_PREFIXES):
            raise IdseError(f"metrics[{i}]: unknown metric '{m}' (metrics start with {', '.join(METRIC_PREFIXES)})")
    total = max(1, len(spec.schemes)) * spec.trials_per_level * math.prod(len(f.levels) for f in spec.factors)
    if total > MAX_TRIALS:
        raise IdseError(f"trials_per_level: the campaign has {total} trials, more than {MAX_TRIALS}")
    from diagrams.scenario import _known_schemes

    for s in spec.schemes:
        if s not in _known_schemes():
            raise IdseError(f"schemes: unknown scheme '{s}' (known: {', '.join(_known_schemes())})")
    scenario = (p.parent / spec.scenario).resolve() if spec.scenario else None
    if scenario is not None and not scenario.is_file():
        raise IdseError(f"scenario: no such file '{spec.scenario}' (relative to {p.parent})")
    return spec, scenario


def trial_seed(campaign_seed: int, index: int) -> int:
    """The seed of trial ``index``: deterministic in (campaign seed, index), in [0, 2^31)."""
    return int(np.random.SeedSequence([campaign_seed, index]).generate_state(1)[0] % (2**31 - 1))


def _value(path: str, level: float):
    return int(round(level)) if _field_type(path) is int else float(level)


def expand_trials(spec: CampaignSpec, scenario_path: Path | None) -> list[dict]:
    """Every trial as a plain dict (picklable, JSON-able): id, index, seed, levels, scheme, overrides."""
    grids = [[(f.path, _value(f.path, v)) for v in f.levels] for f in spec.factors]
    schemes = spec.schemes or [""]
    touches_disturbances = any(f.path.startswith("disturbances.") for f in spec.factors)
    touches_gains = any(f.path in {f"controller.{g}" for g in GAIN_FIELDS} for f in spec.factors)
    trials = []
    index = 0
    for scheme in schemes:
        for combo in itertools.product(*grids):
            for rep in range(spec.trials_per_level):
                seed = trial_seed(spec.seed, index)
                overrides = list(spec.overrides) + [f"{path}={value}" for path, value in combo]
                if scheme:
                    overrides.append(f"controller.scheme={scheme}")
                if touches_disturbances:
                    overrides.append("disturbances.enabled=true")
                if touches_gains:
                    overrides.append("controller.gains_in_context=true")
                overrides.append(f"disturbances.seed={seed}")
                if spec.vary_sensor_noise_seed:
                    overrides.append(f"seed={seed}")
                trials.append({
                    "id": f"trial_{index:05d}", "index": index, "seed": seed, "replicate": rep,
                    "levels": dict(combo), "scheme": scheme, "overrides": overrides,
                    "scenario_path": str(scenario_path) if scenario_path else "",
                })
                index += 1
    return trials


def fingerprint(spec: CampaignSpec, scenario_path: Path | None) -> str:
    """A hash of what determines the trials (campaign file contents and base scenario text)."""
    from models.yamlio import dump_typed

    h = hashlib.sha256(dump_typed(spec).encode())
    if scenario_path is not None:
        h.update(scenario_path.read_bytes())
    return h.hexdigest()[:16]
