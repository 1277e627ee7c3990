"""Bounded work of a simulation run: simulated time against the air supply, and every periodic part's steps
against ``models.limits``, estimated from the validated scenario before anything is planned or built."""

from diagrams.scenario import Scenario, controller_period
from models.limits import AIR_SUPPLY, LOG_ROWS, SIM_STEPS, require_within, steps
from models.parameters import ArmParameters
from planning.work import air_supply_s, check_trajectory_work
from tuning.work import check_tuning_work


def check_scenario_work(scenario: Scenario, params: ArmParameters, allow_long: bool) -> None:
    """Refuse (one line naming the field) a run longer than the air supply or with too many steps or log rows."""
    end = scenario.end_time
    if scenario.duration_s > 0:
        field = "duration_s"
    elif scenario.settle_s > scenario.trajectory.planned_duration_s():
        field = "settle_s"
    else:
        field = "trajectory.duration_s"
    require_within(field, end, AIR_SUPPLY, allow_long, what=f"a run of {end:.4g} s",
                   limit_value=air_supply_s(scenario.trajectory, params))
    check_trajectory_work(scenario.trajectory, params, allow_long)
    periods = {"plant_time_step_s": scenario.plant_time_step_s,
               "controller.period_s": controller_period(scenario),  # 0 means the bus period
               "instrumentation.bus.period_s": scenario.instrumentation.bus.period_s}
    if scenario.controller.plan_source == "gjm_online":
        periods["controller.planner_period_s"] = scenario.controller.planner_period_s
    if scenario.instrumentation.enabled:
        periods["instrumentation.imu.rate_hz"] = 1.0 / scenario.instrumentation.imu.rate_hz
        periods["instrumentation.camera.rate_hz"] = 1.0 / scenario.instrumentation.camera.rate_hz
    disturbances = getattr(scenario, "disturbances", None)
    if disturbances is not None and disturbances.enabled:
        periods["disturbances.noise_period_s"] = disturbances.noise_period_s
    for field, period in periods.items():
        if period > 0:  # 0: the part runs at another part's period (e.g. controller.period_s 0 = the bus period)
            require_within(field, steps(end, period), SIM_STEPS, allow_long)
    require_within("outputs.log_period_s", steps(end, scenario.outputs.log_period_s), LOG_ROWS, allow_long)
    check_tuning_work(scenario.tuning, allow_long, prefix="tuning")
