"""Failures of the engine and of user code during a run, turned into one line that says what went wrong.

A Drake failure (``RuntimeError`` from C++: "Detected NaN in the actuation input port", "condition
'AllFinite(q)' failed", a solver that gives up) or a non-finite plant state on input that passed every check is a
``RunDiverged`` (exit 1): the line says what diverged, at which simulated time, and which fields most likely caused
it (the stability-relevant fields that differ from the defaults, or the usual suspects when none do). An exception
raised by user plugin code, in its factory or in a callback during the run, is an ``IdseError`` (exit 2) that
names the plugin file and its line.
"""

import contextlib
import dataclasses
import traceback
from collections.abc import Iterator
from pathlib import Path

from models.constraints import show
from models.errors import IdseError, RunDiverged

STABILITY_FIELDS = (
    "controller.gains", "controller.computed_torque_kp", "controller.computed_torque_kd", "controller.period_s",
    "controller.scheme", "controller.settings", "trajectory.correction_gain", "trajectory.dls_damping",
    "trajectory.integration_step_s", "trajectory.initial_momentum", "plant_time_step_s", "instrumentation.bus",
    "tuning", "model_errors", "disturbances", "params_file",
)
"""Fields whose values decide whether the closed loop stays stable, most likely first."""

USUAL_SUSPECTS = ("controller.gains (or the tuning criteria)", "trajectory.correction_gain", "plant_time_step_s",
                  "instrumentation.bus.period_s")


def _flatten(obj, prefix: str = "") -> dict[str, object]:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out: dict[str, object] = {}
        for f in dataclasses.fields(obj):
            out.update(_flatten(getattr(obj, f.name), f"{prefix}.{f.name}" if prefix else f.name))
        return out
    return {prefix: obj}


def likely_causes(scenario) -> str:
    """The stability-relevant fields of ``scenario`` that differ from the defaults, as ``path=value``; else the
    usual suspects."""
    from diagrams.scenario import Scenario

    mine, default = _flatten(scenario), _flatten(Scenario())
    changed = [(p, v) for p, v in mine.items() if p in default and v != default[p]
               and any(p == s or p.startswith(s + ".") for s in STABILITY_FIELDS)]
    changed.sort(key=lambda pv: next(i for i, s in enumerate(STABILITY_FIELDS)
                                     if pv[0] == s or pv[0].startswith(s + ".")))
    if changed:
        return "most likely " + ", ".join(f"{p}={show(v)}" for p, v in changed[:4])
    return "most likely one of " + ", ".join(USUAL_SUSPECTS)


def _plugin_frame(e: BaseException, plugin: str) -> traceback.FrameSummary | None:
    if not plugin:
        return None
    frames = [f for f in traceback.extract_tb(e.__traceback__) if Path(f.filename) == Path(plugin)]
    return frames[-1] if frames else None


def _first_line(e: BaseException) -> str:
    lines = [line.strip() for line in str(e).splitlines() if line.strip()]
    text = lines[0] if lines else type(e).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def user_code_error(e: BaseException, scenario, stage: str) -> IdseError:
    """An IdseError naming the plugin file for an exception from the user's controller code."""
    plugin = scenario.controller.plugin
    frame = _plugin_frame(e, plugin)
    where = f" at line {frame.lineno}" if frame else ""
    what = f"it called sys.exit({show(e.code)})" if isinstance(e, SystemExit) else \
        f"{type(e).__name__}: {_first_line(e)}"
    return IdseError(f"controller.plugin: {Path(plugin).name}{where} failed during {stage} (scheme "
                     f"'{scenario.controller.scheme}'): {what}")


@contextlib.contextmanager
def engine_guard(scenario, stage: str = "the simulation", simulator=None) -> Iterator[None]:
    """Turn a failure inside the block into one line: user plugin code (exit 2), Drake or divergence (exit 1)."""
    try:
        yield
    except (IdseError, KeyboardInterrupt):
        raise
    except BaseException as e:
        plugin = scenario.controller.plugin
        if plugin and (_plugin_frame(e, plugin) is not None or isinstance(e, SystemExit)):
            raise user_code_error(e, scenario, stage) from None
        if isinstance(e, SystemExit):
            raise
        if isinstance(e, (RuntimeError, ValueError, ArithmeticError)):
            t = ""
            if simulator is not None:
                with contextlib.suppress(Exception):
                    t = f" at t = {simulator.get_context().get_time():.3f} s"
            raise RunDiverged(f"{stage} failed{t} ({_first_line(e)}); {likely_causes(scenario)}") from None
        raise


def require_finite_state(run) -> None:
    """Raise RunDiverged when the plant's state at the end of the run is not finite."""
    import numpy as np

    plant = run.station.plant
    ctx = plant.GetMyContextFromRoot(run.simulator.get_context())
    x = plant.GetPositionsAndVelocities(ctx)
    if not np.all(np.isfinite(x)):
        raise RunDiverged(f"the plant state became non-finite by t = {run.simulator.get_context().get_time():.3f} s;"
                          f" {likely_causes(run.scenario)}")
