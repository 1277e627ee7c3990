"""DC motor model: transfer functions against textbook numbers, the block alone, and on a 1 ms discrete plant."""

import math

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, SpatialInertia, UnitInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain

from models.parameters import replace, servo_catalog
from systems.motor import (
    DcMotors,
    apply_back_emf_damping,
    dc_motor_transfer_function,
    effective_damping,
    motor_gain_constant,
    motor_transfer_functions,
    pd_natural_frequency_and_damping_ratio,
)

MX64 = servo_catalog()["MX-64T"]


def one_joint_plant(builder: DiagramBuilder, inertia: float, servo, time_step: float = 1e-3,
                    damping: bool = True) -> MultibodyPlant:
    """A body of inertia ``inertia`` about a vertical revolute joint 'j' to the world, with back-EMF damping."""
    plant = builder.AddSystem(MultibodyPlant(time_step))
    body = plant.AddRigidBody("rotor", SpatialInertia(1.0, np.zeros(3), UnitInertia(inertia, inertia, inertia)))
    joint = plant.AddJoint(RevoluteJoint("j", plant.world_frame(), body.body_frame(), [0.0, 0.0, 1.0]))
    plant.AddJointActuator("j", joint)
    if damping:
        apply_back_emf_damping(plant, ["j"], [servo])
    plant.Finalize()
    return plant


def motor_on_plant(inertia: float, volts: float, servo=MX64, **motor_kwargs):
    """(diagram, plant, motors) for a constant voltage driving ``one_joint_plant`` through ``DcMotors``."""
    builder = DiagramBuilder()
    plant = one_joint_plant(builder, inertia, servo)
    motors = builder.AddSystem(DcMotors([servo], **motor_kwargs))
    w = builder.AddSystem(MatrixGain(np.array([[0.0, 1.0]])))
    builder.Connect(plant.get_state_output_port(), w.get_input_port())
    builder.Connect(w.get_output_port(), motors.GetInputPort("joint_velocity"))
    v = builder.AddSystem(ConstantVectorSource([volts]))
    builder.Connect(v.get_output_port(), motors.GetInputPort("voltage"))
    builder.Connect(motors.GetOutputPort("torque"), plant.get_actuation_input_port())
    return builder.Build(), plant, motors


def speed_samples(diagram, plant, times):
    """Joint speed of the plant at each of ``times``."""
    context = diagram.CreateDefaultContext()
    sim = Simulator(diagram, context)
    out = []
    for t in times:
        sim.AdvanceTo(t)
        out.append(plant.GetVelocities(plant.GetMyContextFromRoot(context))[0])
    return np.array(out)


def test_textbook_motor_transfer_function_has_poles_minus_2_0025_and_minus_9_9975():
    num, den = dc_motor_transfer_function(0.01, 0.1, 0.01, 0.01, 1.0, 0.5)
    poles = np.sort(np.roots(den).real)
    np.testing.assert_allclose(poles, [-9.9975, -2.0025], atol=1e-4)


def test_textbook_motor_dc_gain_is_0_0999_rad_s_per_volt():
    num, den = dc_motor_transfer_function(0.01, 0.1, 0.01, 0.01, 1.0, 0.5)
    assert num[-1] / den[-1] == pytest.approx(0.0999, abs=1e-4)


def test_servo_speed_dc_gain_at_supply_voltage_is_the_no_load_speed():
    tf = motor_transfer_functions(MX64, inertia=0.01, damping=0.0)
    assert tf.speed_num[-1] / tf.speed_den[-1] * MX64.supply_voltage == pytest.approx(MX64.no_load_speed, rel=1e-9)


def test_servo_transfer_function_without_inductance_is_k_over_i_s_plus_b_eff():
    tf = motor_transfer_functions(MX64, inertia=0.02, damping=0.05)
    k = motor_gain_constant(MX64)
    np.testing.assert_allclose(tf.speed_num / tf.speed_den[0], [k / 0.02])
    np.testing.assert_allclose(tf.speed_den / tf.speed_den[0], [1.0, (0.05 + MX64.back_emf_damping) / 0.02])
    assert tf.position_den[-1] == 0.0 and len(tf.position_den) == len(tf.speed_den) + 1
    assert tf.effective_damping == pytest.approx(effective_damping(MX64, 0.05))


def test_gain_constant_k_is_stall_torque_per_supply_volt():
    for servo in servo_catalog().values():
        assert motor_gain_constant(servo) == pytest.approx(servo.stall_torque / servo.supply_voltage, rel=1e-12)


def test_python_control_objects_have_the_same_dc_gain():
    tf = motor_transfer_functions(MX64, inertia=0.01, damping=0.0, inductance=1e-3)
    assert float(np.real(tf.speed().dcgain())) == pytest.approx(MX64.no_load_speed / MX64.supply_voltage, rel=1e-9)
    assert len(tf.speed_den) == 3


def test_eq6_natural_frequency_and_damping_match_the_closed_loop_poles():
    inertia, kp, kd = 0.1, 20.0, 0.2
    omega, zeta = pd_natural_frequency_and_damping_ratio(MX64, inertia, 0.0, kp, kd)
    k, b = motor_gain_constant(MX64), effective_damping(MX64)
    poles = np.roots([inertia, b + k * kd, k * kp])
    assert 0.0 < zeta < 1.0
    assert abs(poles[0]) == pytest.approx(omega, rel=1e-9)
    assert -poles[0].real / abs(poles[0]) == pytest.approx(zeta, rel=1e-9)


def test_block_alone_outputs_voltage_driven_torque_and_ohmic_current():
    motors = DcMotors([MX64])
    ctx = motors.CreateDefaultContext()
    motors.GetInputPort("voltage").FixValue(ctx, [6.0])
    motors.GetInputPort("joint_velocity").FixValue(ctx, [1.5])
    k = motor_gain_constant(MX64)
    assert motors.GetOutputPort("torque").Eval(ctx)[0] == pytest.approx(k * 6.0, rel=1e-12)
    ke_n = MX64.back_emf_constant * MX64.gear_ratio
    assert motors.GetOutputPort("current").Eval(ctx)[0] == pytest.approx((6.0 - ke_n * 1.5) / MX64.resistance)


def test_block_clamps_voltage_at_the_supply():
    motors = DcMotors([MX64])
    ctx = motors.CreateDefaultContext()
    motors.GetInputPort("voltage").FixValue(ctx, [40.0])
    motors.GetInputPort("joint_velocity").FixValue(ctx, [0.0])
    assert motors.GetOutputPort("voltage_applied").Eval(ctx)[0] == 12.0
    assert motors.GetOutputPort("current").Eval(ctx)[0] == pytest.approx(MX64.stall_current)
    assert motors.GetOutputPort("torque").Eval(ctx)[0] == pytest.approx(MX64.stall_torque)


def test_block_clamped_current_makes_net_joint_torque_eta_n_kt_i_limit():
    motors = DcMotors([MX64])
    ctx = motors.CreateDefaultContext()
    w = -MX64.no_load_speed  # back-driven at no-load speed: V/R + Ke N w/R = 2 I_stall, clamped to I_stall
    motors.GetInputPort("voltage").FixValue(ctx, [12.0])
    motors.GetInputPort("joint_velocity").FixValue(ctx, [w])
    assert motors.GetOutputPort("current").Eval(ctx)[0] == pytest.approx(MX64.stall_current)
    net = motors.GetOutputPort("torque").Eval(ctx)[0] - MX64.back_emf_damping * w
    assert net == pytest.approx(MX64.stall_torque, rel=1e-12)


def test_back_emf_damping_is_added_to_the_joint_before_finalize():
    builder = DiagramBuilder()
    plant = one_joint_plant(builder, 0.01, MX64)
    assert plant.GetJointByName("j").default_damping() == pytest.approx(MX64.back_emf_damping)
    with pytest.raises(RuntimeError):
        apply_back_emf_damping(plant, ["j"], [MX64])


def test_motor_on_1ms_plant_reproduces_the_closed_form_step_response():
    inertia, volts = 0.05, 6.0
    diagram, plant, _ = motor_on_plant(inertia, volts)
    b, k = MX64.back_emf_damping, motor_gain_constant(MX64)
    w_inf, tau = k * volts / b, inertia / b
    times = np.array([0.01, 0.03, 0.06, 0.1, 0.2, 0.5])
    expected = w_inf * (1.0 - np.exp(-times / tau))
    np.testing.assert_allclose(speed_samples(diagram, plant, times), expected, atol=0.01 * w_inf)


def test_motor_with_a_light_link_is_stable_and_reaches_the_voltage_speed():
    # b h / J = 0.91e-3 / 1e-4 = 9: explicit back-EMF feedback would diverge (|1 - b h / J| > 1).
    diagram, plant, _ = motor_on_plant(1e-4, 12.0)
    w = speed_samples(diagram, plant, [0.05, 0.5, 1.0])
    assert np.all(np.isfinite(w))
    np.testing.assert_allclose(w, MX64.no_load_speed, rtol=1e-6)


def test_current_limit_gives_a_constant_torque_ramp_within_b_h_over_j_then_the_voltage_speed():
    inertia, limit = 0.05, 1.0
    diagram, plant, _ = motor_on_plant(inertia, 12.0, current_limits=[limit])
    ke_n = MX64.back_emf_constant * MX64.gear_ratio
    w_corner = (12.0 - MX64.resistance * limit) / ke_n  # speed where (V - Ke N w)/R falls below the limit
    slope = MX64.gearbox_efficiency * MX64.gear_ratio * MX64.torque_constant * limit / inertia
    t_ramp = np.array([0.02, 0.05, 0.1])
    assert slope * t_ramp[-1] < w_corner
    measured = speed_samples(diagram, plant, t_ramp)
    # Explicit +b w[k] against the implicit -b w[k+1]: the discrete ramp is tau / (J + b h), an O(h) error.
    rel = MX64.back_emf_damping * 1e-3 / inertia
    np.testing.assert_allclose(measured, slope * t_ramp / (1.0 + rel), rtol=1e-3)
    np.testing.assert_allclose(measured, slope * t_ramp, rtol=1.05 * rel)
    assert speed_samples(diagram, plant, [3.0])[0] == pytest.approx(MX64.no_load_speed, rel=1e-3)


def test_inductance_lag_delays_the_current_by_l_over_r():
    servo = replace(MX64, inductance=MX64.resistance * 0.005)  # L/R = 5 ms
    motors = DcMotors([servo], time_step=1e-3)
    builder = DiagramBuilder()
    m = builder.AddSystem(motors)
    v = builder.AddSystem(ConstantVectorSource([6.0]))
    w = builder.AddSystem(ConstantVectorSource([0.0]))
    builder.Connect(v.get_output_port(), m.GetInputPort("voltage"))
    builder.Connect(w.get_output_port(), m.GetInputPort("joint_velocity"))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    sim = Simulator(diagram, ctx)
    sim.AdvanceTo(0.0095)  # updates at 0..9 ms have run: the output is the state after the 10th
    i = m.GetOutputPort("current").Eval(m.GetMyContextFromRoot(ctx))[0]
    assert i == pytest.approx(6.0 / servo.resistance * (1.0 - math.exp(-0.011 / 0.005)), rel=1e-9)
