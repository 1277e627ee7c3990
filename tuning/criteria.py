"""Typed inputs of the joint tuner: the design criteria and the tuning spec (loadable from YAML).

No ``from __future__ import annotations`` here: pydrake's ``yaml_load_typed`` reads the real field types.
"""

import dataclasses
import math
from dataclasses import dataclass, field

from models.errors import IdseError


@dataclass
class TuningCriteria:
    """Step-response design criteria the PID tuner must meet (the Simulink PID Tuner's role in paper 3.4)."""

    rise_time_s: float = 0.35
    """s, largest allowed 10-90 % rise time."""
    overshoot_percent: float = 5.0
    """%, largest allowed overshoot of the step."""
    settling_time_s: float = 0.6
    """s, largest allowed time to stay within ``settling_band`` of the target."""
    settling_band: float = 0.02
    """Settling band as a fraction of the step (0.02 = the usual 2 % band)."""
    steady_state_error: float = 0.01
    """Largest allowed |error| at the end of the horizon, as a fraction of the step."""
    phase_margin_deg: float = 45.0
    """deg, smallest allowed phase margin of the loop (linear model)."""


@dataclass
class JointGains:
    """PID gains of one joint in SI units: V/rad, V/(rad s), V s/rad."""

    Kp: float = 0.0
    Ki: float = 0.0
    Kd: float = 0.0


@dataclass
class TuningSpec:
    """What to tune and under which limits: configuration, joints, step, resonance and current limits."""

    configuration: str = "case_study"
    """Named configuration (models.configurations)."""
    joints: list[str] = field(default_factory=list)
    """Active joints to tune; empty means every active joint of the configuration."""
    step_rad: float = 0.1
    """rad, the design position step: at t = 0 it puts Kp * step volts on the still motor."""
    current_fraction: float = 0.8
    """Fraction of the servo's stall current the step may draw (PD design and peak-current criterion)."""
    resonance_hz: float = 10.0
    """Hz, lowest structural resonance of the joint flexibility. ASSUMED: not measured for the girders."""
    resonance_safety_factor: float = 3.0
    """The closed-loop natural frequency must stay below resonance / this factor."""
    zeta: float = 1.0
    """Damping ratio of the PD design (paper: 1, critical damping)."""
    controller_period_s: float = 0.001
    """s, period of the digital PID (servo rate) in the nonlinear verification."""
    derivative_filter_s: float = 0.002
    """s, time constant of the first-order filter on the derivative term (0 = unfiltered)."""
    horizon_s: float = 1.5
    """s, length of the simulated step responses."""
    plant_time_step_s: float = 0.001
    """s, discrete MultibodyPlant step of the nonlinear verification."""
    samples: list[list[float]] = field(default_factory=list)
    """Active-joint configurations (rad, one list per sample, in active-joint order) along the planned
    trajectory over which the worst-case (largest) effective inertia is taken; empty = a grid over the limits."""
    max_kd: float = 0.0
    """V s/rad, upper bound on the tuned Kd (0: none). The servo firmware differentiates the encoder count once per
    firmware period T, so one count (2 pi / 4096 rad) puts Kd * 2 pi / (4096 T) volts on the motor: a bound
    keeps a firmware_pid loop from chattering (e.g. 0.65 V s/rad for 1 V per count at T = 1 ms)."""
    inertia_model: str = "diagonal"
    """'diagonal': I_eff is the joint's mass-matrix diagonal (base and other joints held; the conservative,
    largest value); 'free_base': the diagonal of the reduced inertia with the floating base free."""
    gains: dict[str, JointGains] = field(default_factory=dict)
    """Gains to analyze and verify as given instead of tuning, by joint name (e.g. the gains on the hardware)."""
    criteria: TuningCriteria = field(default_factory=TuningCriteria)


def _positive(path: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise IdseError(f"{path}: must be a positive number, got {value!r}")


def _non_negative(path: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise IdseError(f"{path}: must be zero or positive, got {value!r}")


def validate_criteria(criteria: TuningCriteria, prefix: str = "criteria") -> None:
    """Raise IdseError naming the first impossible criterion (zero times, negative overshoot, ...)."""
    _positive(f"{prefix}.rise_time_s", criteria.rise_time_s)
    _non_negative(f"{prefix}.overshoot_percent", criteria.overshoot_percent)
    _positive(f"{prefix}.settling_time_s", criteria.settling_time_s)
    _positive(f"{prefix}.settling_band", criteria.settling_band)
    if criteria.settling_band >= 1.0:
        raise IdseError(f"{prefix}.settling_band: must be below 1, got {criteria.settling_band!r}")
    _positive(f"{prefix}.steady_state_error", criteria.steady_state_error)
    _non_negative(f"{prefix}.phase_margin_deg", criteria.phase_margin_deg)
    if criteria.phase_margin_deg >= 90.0:
        raise IdseError(f"{prefix}.phase_margin_deg: a PID loop on this plant cannot reach "
                        f"{criteria.phase_margin_deg!r} deg; must be below 90")
    if criteria.rise_time_s > criteria.settling_time_s:
        raise IdseError(f"{prefix}.rise_time_s: must not exceed settling_time_s ({criteria.settling_time_s}), "
                        f"got {criteria.rise_time_s!r}")


def validate_spec(spec: TuningSpec) -> None:
    """Raise IdseError naming the first bad field of ``spec``."""
    _positive("step_rad", spec.step_rad)
    _positive("current_fraction", spec.current_fraction)
    if spec.current_fraction > 1.0:
        raise IdseError(f"current_fraction: must not exceed 1 (the stall current), got {spec.current_fraction!r}")
    _positive("resonance_hz", spec.resonance_hz)
    _positive("resonance_safety_factor", spec.resonance_safety_factor)
    _positive("zeta", spec.zeta)
    _positive("controller_period_s", spec.controller_period_s)
    _non_negative("derivative_filter_s", spec.derivative_filter_s)
    _positive("horizon_s", spec.horizon_s)
    _positive("plant_time_step_s", spec.plant_time_step_s)
    _non_negative("max_kd", spec.max_kd)
    if spec.inertia_model not in ("diagonal", "free_base"):
        raise IdseError(f"inertia_model: must be 'diagonal' or 'free_base', got {spec.inertia_model!r}")
    for joint, g in spec.gains.items():
        for name in ("Kp", "Ki", "Kd"):
            _non_negative(f"gains.{joint}.{name}", getattr(g, name))
        if g.Kp <= 0:
            raise IdseError(f"gains.{joint}.Kp: must be positive (the loop needs proportional action), got {g.Kp!r}")
    validate_criteria(spec.criteria)
    if spec.horizon_s < spec.criteria.settling_time_s:
        raise IdseError(f"horizon_s: must cover criteria.settling_time_s ({spec.criteria.settling_time_s}), "
                        f"got {spec.horizon_s!r}")


def replace(obj, **changes):
    """``dataclasses.replace`` re-exported for spec edits."""
    return dataclasses.replace(obj, **changes)
