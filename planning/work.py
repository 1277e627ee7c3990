"""Bounded work of a plan and of a line search: estimates from the validated fields, checked against
``models.limits`` before any integration."""

import math

from models.limits import AIR_SUPPLY, GJM_STEPS, PLAN_SAMPLES, SEARCH_STEPS, require_within, steps
from models.parameters import ArmParameters
from planning.spec import JOINT_MODES, SearchSpec, TrajectorySpec


def air_supply_s(spec: TrajectorySpec, params: ArmParameters) -> float:
    """s the base floats: the preview's own value when set, else the parameters' ``base.air_supply_s``."""
    return spec.preview.air_supply_s if spec.preview.air_supply_s > 0 else params.base.air_supply_s


def check_trajectory_work(spec: TrajectorySpec, params: ArmParameters, allow_long: bool,
                          prefix: str = "trajectory") -> None:
    """Refuse (one line naming the field) a plan longer than the air supply, or with too many samples or steps."""
    duration = spec.planned_duration_s()
    field = "segment_durations_s" if spec.mode == "joint" and spec.segment_durations_s else "duration_s"
    require_within(f"{prefix}.{field}", duration, AIR_SUPPLY, allow_long,
                   what=f"a plan of {duration:.4g} s", limit_value=air_supply_s(spec, params))
    require_within(f"{prefix}.sample_period_s", steps(duration, spec.sample_period_s), PLAN_SAMPLES, allow_long)
    if spec.mode not in JOINT_MODES:
        require_within(f"{prefix}.integration_step_s", steps(duration, spec.integration_step_s), GJM_STEPS,
                       allow_long)


def search_steps(search: SearchSpec) -> float:
    """RK4 steps a line search takes: every start x direction x length, each over its duration."""
    starts = math.prod(len(v) for v in search.start_joint_grid.values()) if search.start_joint_grid else 1
    lines = starts * len(search.directions_deg) * len(search.lengths)
    return lines * sum(steps(d, search.step_s) for d in search.durations_s)


def check_search_work(search: SearchSpec, allow_long: bool) -> None:
    require_within("search", search_steps(search), SEARCH_STEPS, allow_long)
