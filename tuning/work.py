"""Bounded work of a tuning: step responses of ``horizon_s`` at the plant and controller steps, checked against
``models.limits`` before any simulation."""

from models.limits import TUNING_STEPS, require_within, steps
from tuning.criteria import TuningSpec


def check_tuning_work(spec: TuningSpec, allow_long: bool, prefix: str = "") -> None:
    """Refuse (one line naming the field) a step response with too many plant or controller steps."""
    where = f"{prefix}." if prefix else ""
    steps_of = {"plant_time_step_s": spec.plant_time_step_s, "controller_period_s": spec.controller_period_s}
    for name, step in steps_of.items():
        # Blame the step when it is far below the 1 ms the defaults use, else the horizon.
        field = name if step < 1e-4 else "horizon_s"
        require_within(f"{where}{field}", steps(spec.horizon_s, step), TUNING_STEPS, allow_long)
