"""Controller schemes: fixed ports, the digital PID against hand arithmetic, anti-windup, registers, computed torque."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, MatrixGain, Multiplexer, Sine

from models.configurations import active_joint_names, named_configuration
from models.control_table import firmware_gain_to_si, gains_from_registers, registers_from_gains, si_gain_to_firmware
from models.errors import IdseError
from models.plant import add_arm, arm_handles
from systems.controllers import (
    COMMAND_MODES,
    CONTROLLER_SCHEMES,
    INPUT_NAMES,
    OUTPUT_NAME,
    ComputedTorque,
    DigitalPid,
    FirmwarePid,
    check_controller_ports,
    firmware_registers_from_si,
    make_controller,
)
from systems.motor import servos_for_joints


def _fixed(system, values: dict):
    """A context of ``system`` with each named input fixed."""
    ctx = system.CreateDefaultContext()
    for name, value in values.items():
        system.GetInputPort(name).FixValue(ctx, np.atleast_1d(np.asarray(value, dtype=float)))
    return ctx


@pytest.mark.parametrize("name", sorted(CONTROLLER_SCHEMES))
def test_every_scheme_has_the_standard_ports_and_a_command_mode(name):
    params = named_configuration("case_study")
    settings = {
        "digital_pid": dict(kp=[90.0, 90.0], ki=[1.0, 1.0], kd=[5.0, 5.0]),
        "firmware_pid": dict(kp=[90.0, 90.0], ki=[1.0, 1.0], kd=[5.0, 5.0]),
        "computed_torque": dict(params=params, kp=100.0, kd=20.0),
    }[name]
    system = make_controller(name, **settings)
    check_controller_ports(system, 2)
    assert system.command_mode in COMMAND_MODES
    assert {system.get_input_port(i).get_name() for i in range(system.num_input_ports())} >= set(INPUT_NAMES)
    assert system.GetOutputPort(OUTPUT_NAME).size() == 2


def test_port_names_are_the_ones_the_stations_and_controller_diagram_use():
    from diagrams.ports import CONTROLLER_INPUTS, CONTROLLER_OUTPUT

    assert tuple(INPUT_NAMES) == tuple(CONTROLLER_INPUTS) and OUTPUT_NAME == CONTROLLER_OUTPUT


def test_digital_pid_reproduces_a_hand_computed_discrete_sequence():
    # Kp 2, Ki 10, Kd 0.5, T 0.1 s, Tf 0.1 s (a = 0.5); e = 1 - 0.2 = 0.8, v = 0.4, by hand:
    # k=0: d = 0.2,  I = 0.8, u = 1.6 + 0.8 - 0.1   = 2.3
    # k=1: d = 0.3,  I = 1.6, u = 1.6 + 1.6 - 0.15  = 3.05
    # k=2: d = 0.35, I = 2.4, u = 1.6 + 2.4 - 0.175 = 3.825
    pid = DigitalPid([2.0], [10.0], [0.5], period=0.1, derivative_filter_s=0.1)
    ctx = _fixed(pid, {"q_ref": 1.0, "qd_ref": 0.0, "arm.position_measured": 0.2, "arm.velocity_estimated": 0.4})
    sim = Simulator(pid, ctx)
    got = []
    for k in range(3):
        sim.AdvanceTo(0.1 * k + 0.05)
        got.append(pid.GetOutputPort(OUTPUT_NAME).Eval(ctx)[0])
    np.testing.assert_allclose(got, [2.3, 3.05, 3.825], rtol=1e-12)


def test_digital_pid_derivative_acts_on_measurement_not_on_reference_steps():
    pid = DigitalPid([1.0], [0.0], [3.0], period=0.01)
    ctx = _fixed(pid, {"q_ref": 0.5, "qd_ref": 100.0, "arm.position_measured": 0.0, "arm.velocity_estimated": 0.0})
    Simulator(pid, ctx).AdvanceTo(0.005)
    assert pid.GetOutputPort(OUTPUT_NAME).Eval(ctx)[0] == pytest.approx(0.5)


@pytest.mark.parametrize("anti_windup", ["clamping", "back_calculation"])
def test_anti_windup_keeps_the_integral_bounded_while_saturated(anti_windup):
    # e = 10 rad with Kp = 2 asks for 20 V against a 12 V supply for 5 s.
    kp, ki, tt, e = 2.0, 50.0, 0.05, 10.0
    pid = DigitalPid([kp], [ki], [0.0], period=1e-3, supply_voltage=12.0, anti_windup=anti_windup,
                     back_calculation_time_s=tt)
    ctx = _fixed(pid, {"q_ref": e, "qd_ref": 0.0, "arm.position_measured": 0.0, "arm.velocity_estimated": 0.0})
    Simulator(pid, ctx).AdvanceTo(5.0)
    assert pid.GetOutputPort(OUTPUT_NAME).Eval(ctx)[0] == pytest.approx(12.0)
    integral = pid.integral_term(ctx)[0]
    if anti_windup == "clamping":
        assert integral == 0.0
    else:
        # Fixed point of x' = x + T Ki e, x += T Ki e + T (u_sat - kp e - x') / Tt: x = Ki e (Tt - T) + u_sat - kp e.
        assert integral == pytest.approx(ki * e * (tt - 1e-3) + 12.0 - kp * e, rel=1e-6)
    windup = DigitalPid([kp], [ki], [0.0], period=1e-3, supply_voltage=12.0, anti_windup="none")
    ctx2 = _fixed(windup, {"q_ref": e, "qd_ref": 0.0, "arm.position_measured": 0.0, "arm.velocity_estimated": 0.0})
    Simulator(windup, ctx2).AdvanceTo(5.0)
    assert windup.integral_term(ctx2)[0] > 100 * max(1.0, abs(integral))


def test_negative_gain_is_rejected_naming_the_setting():
    with pytest.raises(IdseError, match=r"^kd\[1\]: must be zero or positive"):
        make_controller("digital_pid", kp=[1.0, 1.0], ki=[0.0, 0.0], kd=[1.0, -2.0])


def test_unknown_scheme_and_unknown_setting_are_rejected():
    with pytest.raises(IdseError, match="unknown scheme 'lqr'"):
        make_controller("lqr")
    with pytest.raises(IdseError, match=r"controller\.gain: unknown setting"):
        make_controller("digital_pid", kp=[1.0], ki=[0.0], kd=[0.0], gain=3)


def test_register_conversion_both_ways():
    # SI -> registers: the registers P=40, I=8, D=100 correspond to Kp = 5, Ki = 3.90625, Kd = 0.4 firmware units.
    volts = 12.0
    si = [firmware_gain_to_si(g, volts) for g in gains_from_registers(40, 8, 100)]
    regs, realized, err = firmware_registers_from_si(*si, supply_voltage=volts)
    assert regs.tolist() == [[40, 8, 100]]
    np.testing.assert_allclose(err, 0.0, atol=1e-12)
    # Registers -> SI -> registers is the identity on the unit conversions.
    np.testing.assert_allclose(registers_from_gains(*[si_gain_to_firmware(g, volts) for g in si]), [40, 8, 100])
    # Rounding is reported: a gain half a register off comes out within half a register, error stated.
    kp_half = firmware_gain_to_si(gains_from_registers(40.4, 0, 0)[0], volts)
    regs, realized, err = firmware_registers_from_si(kp_half, 0.0, 0.0, volts)
    assert regs[0, 0] == 40
    assert err[0, 0] == pytest.approx(40 / 40.4 - 1.0)
    # Clipping at 254 is reported as a large error.
    regs, _, err = firmware_registers_from_si(1e4, 0.0, 0.0, volts)
    assert regs[0, 0] == 254 and err[0, 0] < -0.5


def test_firmware_pid_outputs_the_goal_position_and_holds_registers():
    fw = FirmwarePid(kp=[90.0, 60.0], ki=[0.0, 5.0], kd=[4.0, 4.0])
    assert fw.command_mode == "position"
    assert fw.firmware_registers.shape == (2, 3) and fw.firmware_registers.dtype.kind == "i"
    assert np.all((fw.firmware_registers >= 0) & (fw.firmware_registers <= 254))
    ctx = _fixed(fw, {"q_ref": [0.3, -0.2], "qd_ref": [1.0, 1.0], "arm.position_measured": [0.0, 0.0],
                      "arm.velocity_estimated": [0.0, 0.0]})
    np.testing.assert_allclose(fw.GetOutputPort(OUTPUT_NAME).Eval(ctx), [0.3, -0.2])
    from_regs = FirmwarePid(registers=fw.firmware_registers)
    np.testing.assert_allclose(from_regs.firmware_gains_si, fw.firmware_gains_si)
    with pytest.raises(IdseError, match=r"registers\[0\]\[1\]"):
        FirmwarePid(registers=[[10, 300, 0]])


def _torque_mode_loop(base: str, use_base_state: bool = False):
    """Case-study plant in torque mode (current -> eta N Kt i, no back-EMF on the joints) under ComputedTorque."""
    params = named_configuration("case_study")
    plant = MultibodyPlant(1e-3)
    add_arm(plant, params)
    plant.Finalize()
    h = arm_handles(plant, params)
    servos = servos_for_joints(params, active_joint_names(params))
    kt = np.array([s.gearbox_efficiency * s.gear_ratio * s.torque_constant for s in servos])
    builder = DiagramBuilder()
    builder.AddSystem(plant)
    ct = builder.AddSystem(ComputedTorque(params, kp=400.0, kd=40.0, period=1e-3, base=base,
                                          use_base_state=use_base_state))
    n, nq, nv = 2, plant.num_positions(), plant.num_velocities()
    sel = np.zeros((2 * n, nq + nv))
    sel[np.arange(n), h.joint_q] = 1.0
    sel[n + np.arange(n), nq + h.joint_v] = 1.0
    qsel = builder.AddSystem(MatrixGain(sel[:n]))
    vsel = builder.AddSystem(MatrixGain(sel[n:]))
    for s in (qsel, vsel):
        builder.Connect(plant.get_state_output_port(), s.get_input_port())
    builder.Connect(qsel.get_output_port(), ct.GetInputPort("arm.position_measured"))
    builder.Connect(vsel.get_output_port(), ct.GetInputPort("arm.velocity_estimated"))
    if use_base_state:
        bsel = np.zeros((6, nq + nv))
        bsel[np.arange(3), h.base_q] = 1.0
        bsel[3 + np.arange(3), nq + h.base_v] = 1.0
        base_state = builder.AddSystem(MatrixGain(bsel))
        builder.Connect(plant.get_state_output_port(), base_state.get_input_port())
        builder.Connect(base_state.get_output_port(), ct.GetInputPort("base.state_estimated"))
    torque = builder.AddSystem(MatrixGain(np.diag(kt)))
    builder.Connect(ct.GetOutputPort(OUTPUT_NAME), torque.get_input_port())
    builder.Connect(torque.get_output_port(), plant.get_actuation_input_port())
    # q_ref = A sin(w t): large, fast joint motions that swing the free base.
    amp, w = np.array([0.6, 0.8]), np.array([3.0, 4.0])
    sine = builder.AddSystem(Sine(amp, w, np.zeros(2)))
    builder.Connect(sine.get_output_port(0), ct.GetInputPort("q_ref"))
    builder.Connect(sine.get_output_port(1), ct.GetInputPort("qd_ref"))
    builder.Connect(sine.get_output_port(2), ct.GetInputPort("qdd_ref"))
    err = builder.AddSystem(Multiplexer([n, n]))
    builder.Connect(qsel.get_output_port(), err.get_input_port(0))
    builder.Connect(sine.get_output_port(0), err.get_input_port(1))
    log = LogVectorOutput(err.get_output_port(), builder, 1e-3)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    # Start with the reference's joint rates and zero momentum (the base reacting), as from rest on the table.
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    M = plant.CalcMassMatrix(pctx)
    vb = -np.linalg.solve(M[np.ix_(h.base_v, h.base_v)], M[np.ix_(h.base_v, h.joint_v)] @ (amp * w))
    plant.SetVelocities(pctx, h.velocities(vb, amp * w))
    sim.AdvanceTo(2.0)
    data = log.FindLog(ctx).data()
    return np.max(np.abs(data[:n] - data[n:]))


def test_computed_torque_tracks_a_fast_trajectory_on_the_free_base_plant():
    # Reference: 0.6 and 0.8 rad sinusoids at 3 and 4 rad/s, the base swinging freely under the arm.
    free = _torque_mode_loop("free")
    measured = _torque_mode_loop("free", use_base_state=True)
    fixed = _torque_mode_loop("fixed")
    assert free < 5e-3
    # Zero-momentum base velocity is as good as measuring the base state.
    assert free == pytest.approx(measured, rel=0.05)
    # Taking the free base into account is what makes it track: the fixed-base model does markedly worse.
    assert fixed > 3 * free


def test_digital_pid_with_an_offset_gives_the_same_sequence_later():
    # The hand-computed sequence above (2.3, 3.05, 3.825 at k T), now sampled from t = offset = 0.07 s.
    pid = DigitalPid([2.0], [10.0], [0.5], period=0.1, derivative_filter_s=0.1, offset=0.07)
    ctx = _fixed(pid, {"q_ref": 1.0, "qd_ref": 0.0, "arm.position_measured": 0.2, "arm.velocity_estimated": 0.4})
    sim = Simulator(pid, ctx)
    sim.AdvanceTo(0.06)
    assert pid.GetOutputPort(OUTPUT_NAME).Eval(ctx)[0] == 0.0
    got = []
    for k in range(3):
        sim.AdvanceTo(0.07 + 0.1 * k + 0.05)
        got.append(pid.GetOutputPort(OUTPUT_NAME).Eval(ctx)[0])
    np.testing.assert_allclose(got, [2.3, 3.05, 3.825], rtol=1e-12)
