"""PD design of paper Eq. 5-6: Kd for critical damping, omega and zeta against the poles, the Kp limits, I_eff."""

import math

import numpy as np
import pytest

from models.configurations import named_configuration
from models.errors import IdseError
from models.parameters import servo_catalog
from models.plant import make_plant
from tuning.criteria import TuningSpec
from tuning.pd_design import (
    JointModel,
    damping_ratio,
    derivative_gain,
    design_pd,
    joint_models,
    natural_frequency,
)


def _model(K=1.0, I_eff=4.0, b_eff=2.0, R=2.0, stall=5.0) -> JointModel:
    return JointModel(joint="j", servo="MX-64T", K=K, I_eff=I_eff, b_eff=b_eff, resistance=R, back_emf_gain=1.0,
                      supply_voltage=12.0, stall_current=stall, worst_sample=[0.0], worst_sample_index=0,
                      I_eff_min=I_eff, I_eff_free_base=I_eff)


def test_critical_damping_kd_matches_eq6_solved_by_hand():
    # K = 1, Kp = 9, I = 4, b = 2: zeta = 1 needs b + K Kd = 2 sqrt(K Kp I) = 2 * 6 = 12, so Kd = 10,
    # and the closed loop 4 s^2 + 12 s + 9 = (2 s + 3)^2 has a double pole at -1.5.
    assert derivative_gain(1.0, 9.0, 4.0, 2.0, 1.0) == pytest.approx(10.0)
    assert natural_frequency(1.0, 9.0, 4.0) == pytest.approx(1.5)
    assert damping_ratio(1.0, 9.0, 10.0, 4.0, 2.0) == pytest.approx(1.0)
    np.testing.assert_allclose(np.roots([4.0, 2.0 + 1.0 * 10.0, 1.0 * 9.0]), [-1.5, -1.5], atol=1e-6)


def test_plant_damping_beyond_critical_gives_zero_kd():
    # b = 20 already exceeds 2 sqrt(K Kp I) = 12: no derivative gain can lower the damping.
    assert derivative_gain(1.0, 9.0, 4.0, 20.0) == 0.0


@pytest.mark.parametrize("zeta", [0.4, 0.7])
def test_natural_frequency_and_damping_match_the_closed_loop_poles(zeta):
    params = named_configuration("case_study")
    spec = TuningSpec(zeta=zeta)
    for m in joint_models(params, [], [np.zeros(2)]):
        pd = design_pd(m, spec)
        poles = np.roots([m.I_eff, m.b_eff + m.K * pd.Kd, m.K * pd.Kp])
        assert np.all(np.abs(poles) == pytest.approx(pd.omega_n, rel=1e-9))
        assert -poles[0].real / abs(poles[0]) == pytest.approx(zeta, rel=1e-9)
        assert pd.zeta == pytest.approx(zeta)


def test_kp_is_the_largest_within_the_current_and_resonance_limits():
    spec = TuningSpec(step_rad=0.1, current_fraction=0.5, resonance_hz=10.0, resonance_safety_factor=3.0)
    m = _model(K=0.7, I_eff=0.4, b_eff=1.8, R=2.3, stall=5.2)
    pd = design_pd(m, spec)
    # Current: Kp * step / R <= 0.5 * 5.2 A  ->  Kp <= 2.6 * 2.3 / 0.1 = 59.8 V/rad (and 59.8 * 0.1 < 12 V).
    assert pd.kp_current_limit == pytest.approx(59.8)
    # Resonance: sqrt(K Kp / I) <= 2 pi 10 / 3  ->  Kp <= (20.944)^2 * 0.4 / 0.7 = 250.66 V/rad.
    assert pd.kp_resonance_limit == pytest.approx((2 * math.pi * 10 / 3) ** 2 * 0.4 / 0.7)
    assert pd.Kp == pytest.approx(59.8) and pd.limited_by == "current"
    stiff = design_pd(m, TuningSpec(step_rad=0.1, current_fraction=0.5, resonance_hz=2.0))
    assert stiff.limited_by == "resonance"
    assert stiff.omega_n == pytest.approx(2 * math.pi * 2.0 / 3.0)


def test_supply_voltage_caps_kp_when_the_current_limit_would_allow_more():
    # Current 1.0 x 10 A x 2 ohm = 20 V > 12 V supply: Kp <= 12 / 0.1 = 120 V/rad.
    pd = design_pd(_model(R=2.0, stall=10.0), TuningSpec(current_fraction=1.0, resonance_hz=1e3))
    assert pd.kp_current_limit == pytest.approx(120.0)


def test_motor_constants_follow_the_servo_equations():
    params = named_configuration("case_study")
    m1, m3 = joint_models(params, ["joint1", "joint3"], [np.zeros(2)])
    for m, name in ((m1, "MX-106T"), (m3, "MX-64T")):
        s = servo_catalog()[name]
        # K = eta N Kt / R is the stall torque per supply volt; b_emf = K N Ke is stall torque over no-load speed.
        assert m.K == pytest.approx(s.stall_torque / s.supply_voltage)
        assert m.b_eff == pytest.approx(s.stall_torque / s.no_load_speed)


def test_effective_inertia_is_the_worst_mass_matrix_diagonal_over_the_samples():
    params = named_configuration("case_study")
    samples = [np.array([0.0, 2.0]), np.array([0.3, 0.0]), np.array([0.0, -1.0])]
    (m1,) = joint_models(params, ["joint1"], samples)
    h = make_plant(params)
    ctx = h.plant.CreateDefaultContext()
    diag = []
    for s in samples:
        h.plant.SetPositions(ctx, h.positions(np.zeros(3), s))
        diag.append(h.plant.CalcMassMatrix(ctx)[h.joint_v[0], h.joint_v[0]])
    # The arm stretched out (joint3 = 0) turns the most inertia about joint 1.
    assert m1.worst_sample_index == 1 and m1.worst_sample == [0.3, 0.0]
    assert m1.I_eff == pytest.approx(max(diag)) and m1.I_eff_min == pytest.approx(min(diag))
    # The reflected rotor inertia N^2 Jr of the MX-106T is part of it, and freeing the base lowers it.
    assert m1.I_eff > servo_catalog()["MX-106T"].reflected_inertia
    assert m1.I_eff_free_base < m1.I_eff


def test_locked_joint_is_rejected_naming_it():
    with pytest.raises(IdseError, match="joint 'joint2' is locked"):
        joint_models(named_configuration("case_study"), ["joint2"])


def test_gravity_holding_current_comes_out_of_the_kp_current_budget():
    # K = 0.7 N m/V, R = 2.3 ohm: eta N Kt = K R = 1.61 N m/A, so 1.61 N m of gravity takes 1 A of the
    # 0.5 x 5.2 = 2.6 A budget, leaving 1.6 A: Kp <= 1.6 * 2.3 / 0.1 = 36.8 V/rad.
    m = _model(K=0.7, I_eff=0.4, b_eff=1.8, R=2.3, stall=5.2)
    m.gravity_torque = 1.61
    pd = design_pd(m, TuningSpec(step_rad=0.1, current_fraction=0.5, resonance_hz=100.0))
    assert pd.kp_current_limit == pytest.approx(36.8)
    m.gravity_torque = 5.0
    with pytest.raises(IdseError, match="^current_fraction: j needs 3.11 A to hold its gravity load"):
        design_pd(m, TuningSpec(current_fraction=0.5))
