"""MX-T firmware model: register scaling, limits, modes, registers, and closed loops on a plant."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from models.configurations import named_configuration
from models.control_table import firmware_gain_to_si, gains_from_registers
from models.errors import IdseError
from models.parameters import ServoRegisters, servo_catalog
from systems.motor import add_motorized_plant_to_builder, motor_gain_constant
from systems.servo import ServoFirmware, ServoRegisterReader, Servos, add_servos
from tests.test_motor import one_joint_plant

CAT = servo_catalog()
MX64, MX28 = CAT["MX-64T"], CAT["MX-28T"]
VOLT_PER_PWM = MX64.supply_voltage / 1023.0


def firmware_voltages(regs: ServoRegisters, goal_counts: float, q: float = 0.0, ticks: int = 1) -> list[float]:
    """Voltage after each of ``ticks`` firmware updates for a fixed goal (counts) and joint angle (rad)."""
    fw = ServoFirmware([MX64], regs, goal_units="counts")
    ctx = fw.CreateDefaultContext()
    fw.GetInputPort("goal_position").FixValue(ctx, [goal_counts])
    fw.GetInputPort("joint_state").FixValue(ctx, [q, 0.0])
    out = []
    for _ in range(ticks):
        xd = fw.EvalUniquePeriodicDiscreteUpdate(ctx)
        ctx.SetDiscreteState(xd.get_vector().get_value())
        out.append(fw.GetOutputPort("voltage").Eval(ctx)[0])
    return out


def test_register_gains_follow_the_e_manual_scaling():
    assert gains_from_registers(32, 254, 250) == (4.0, 254 * 1000 / 2048, 1.0)


def test_p_register_32_gives_4_pwm_per_count_of_error():
    assert firmware_voltages(ServoRegisters(p_gain=32), 2058)[0] == pytest.approx(4 * 10 * VOLT_PER_PWM)


def test_i_register_accumulates_count_seconds_at_the_firmware_period():
    ki = 254 * 1000 / 2048
    v = firmware_voltages(ServoRegisters(p_gain=0, i_gain=254), 2058, ticks=2)
    np.testing.assert_allclose(v, [ki * 10 * 0.001 * VOLT_PER_PWM, ki * 20 * 0.001 * VOLT_PER_PWM])


def test_d_register_acts_on_the_count_error_rate():
    v = firmware_voltages(ServoRegisters(p_gain=0, d_gain=1), 2058, ticks=2)
    np.testing.assert_allclose(v, [0.004 * 10 / 0.001 * VOLT_PER_PWM, 0.0], atol=1e-12)


def test_torque_limit_register_caps_the_pwm():
    v = firmware_voltages(ServoRegisters(p_gain=254, torque_limit=512), 3048)[0]
    assert v == pytest.approx(512 * VOLT_PER_PWM)


def test_firmware_reads_a_12_bit_encoder():
    half_count = 2 * math.pi / 4096 / 2
    assert firmware_voltages(ServoRegisters(p_gain=32), 2048, q=0.8 * half_count)[0] == 0.0
    assert firmware_voltages(ServoRegisters(p_gain=32), 2048, q=1.2 * half_count)[0] == pytest.approx(
        -4 * VOLT_PER_PWM)


def test_goal_in_radians_is_rounded_to_whole_counts():
    fw = ServoFirmware([MX64], ServoRegisters(p_gain=32))
    ctx = fw.CreateDefaultContext()
    fw.GetInputPort("goal_position").FixValue(ctx, [10.4 * 2 * math.pi / 4096])
    fw.GetInputPort("joint_state").FixValue(ctx, [0.0, 0.0])
    ctx.SetDiscreteState(fw.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector().get_value())
    assert fw.GetOutputPort("voltage").Eval(ctx)[0] == pytest.approx(40 * VOLT_PER_PWM)


def test_torque_mode_on_an_mx28_is_a_one_line_error():
    with pytest.raises(IdseError) as err:
        ServoFirmware([MX64, MX28], modes=["position", "torque"])
    assert "MX-28" in str(err.value) and "\n" not in str(err.value)


def test_bad_register_value_is_a_one_line_error_naming_the_field():
    with pytest.raises(IdseError, match=r"registers\[0\]\.p_gain"):
        ServoFirmware([MX64], ServoRegisters(p_gain=300))


def test_torque_mode_drives_the_goal_current_in_4_5_ma_units():
    sv = Servos([MX64], modes="torque")
    ctx = sv.CreateDefaultContext()
    sv.GetInputPort("goal_current").FixValue(ctx, [1.0])
    sv.GetInputPort("joint_state").FixValue(ctx, [0.0, 0.7])
    ctx.SetDiscreteState(sv.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector().get_value())
    i_goal = round(1.0 / 0.0045) * 0.0045
    assert sv.GetOutputPort("current").Eval(ctx)[0] == pytest.approx(i_goal, rel=1e-9)
    tau = sv.GetOutputPort("torque").Eval(ctx)[0] - MX64.back_emf_damping * 0.7
    assert tau == pytest.approx(motor_gain_constant(MX64) * MX64.resistance * i_goal, rel=1e-9)
    assert not sv.HasInputPort("goal_position")


def test_register_reader_reports_raw_and_si_values():
    reader = ServoRegisterReader([MX64, MX64])
    ctx = reader.CreateDefaultContext()
    reader.GetInputPort("joint_state").FixValue(ctx, [math.pi / 2, -0.1, 1.0, -1.0])
    reader.GetInputPort("voltage").FixValue(ctx, [6.0 + MX64.back_emf_constant * MX64.gear_ratio, -6.0])
    raw = {name: reader.GetOutputPort(name).Eval(ctx) for name in (
        "present_position_raw", "present_speed_raw", "present_load_raw", "present_current_raw",
        "present_voltage_raw")}
    speed_unit = 0.114 * 2 * math.pi / 60
    np.testing.assert_array_equal(raw["present_position_raw"], [3072, round(2048 - 0.1 * 4096 / (2 * math.pi))])
    np.testing.assert_array_equal(raw["present_speed_raw"], [round(1 / speed_unit), 1024 + round(1 / speed_unit)])
    np.testing.assert_array_equal(raw["present_voltage_raw"], [120, 120])
    i0 = 6.0 / MX64.resistance
    i1 = (-6.0 + MX64.back_emf_constant * MX64.gear_ratio) / MX64.resistance  # w = -1 rad/s
    np.testing.assert_array_equal(raw["present_current_raw"], [2048 + round(i0 / 0.0045), 2048 + round(i1 / 0.0045)])
    np.testing.assert_allclose(reader.GetOutputPort("present_current").Eval(ctx),
                               [round(i0 / 0.0045) * 0.0045, round(i1 / 0.0045) * 0.0045])
    assert raw["present_load_raw"][1] == 1024 + 512
    np.testing.assert_allclose(reader.GetOutputPort("present_position").Eval(ctx)[0], math.pi / 2)


def step_response(p_gain: int, goal: float, inertia: float, duration: float):
    """(times, angles) of one MX-64 with P-only firmware driving ``inertia`` to ``goal`` rad."""
    builder = DiagramBuilder()
    plant = one_joint_plant(builder, inertia, MX64)
    sv = builder.AddSystem(Servos([MX64], ServoRegisters(p_gain=p_gain)))
    builder.Connect(plant.get_state_output_port(), sv.GetInputPort("joint_state"))
    builder.Connect(sv.GetOutputPort("torque"), plant.get_actuation_input_port())
    g = builder.AddSystem(ConstantVectorSource([goal]))
    builder.Connect(g.get_output_port(), sv.GetInputPort("goal_position"))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    sim = Simulator(diagram, ctx)
    times = np.arange(0.0, duration, 0.002)
    q = []
    for t in times:
        sim.AdvanceTo(t)
        q.append(plant.GetPositions(plant.GetMyContextFromRoot(ctx))[0])
    return times, np.array(q)


def test_firmware_p_step_overshoot_and_peak_time_match_eq6():
    inertia, goal, p_gain = 0.05, 0.2, 32
    kp_si = firmware_gain_to_si(gains_from_registers(p_gain, 0, 0)[0], MX64.supply_voltage)
    k, b = motor_gain_constant(MX64), MX64.back_emf_damping
    omega = math.sqrt(k * kp_si / inertia)
    zeta = b * omega / (2 * k * kp_si)  # Eq. 6 with Kd = 0
    overshoot = math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    t_peak = math.pi / (omega * math.sqrt(1 - zeta**2))
    times, q = step_response(p_gain, goal, inertia, 1.0)
    assert (q.max() - goal) / goal == pytest.approx(overshoot, abs=0.03)
    assert times[np.argmax(q)] == pytest.approx(t_peak, rel=0.1)


def test_position_mode_settles_within_one_count_of_the_goal():
    times, q = step_response(32, 0.5, 0.05, 2.0)
    assert abs(q[-1] - 0.5) <= 1.5 * 2 * math.pi / 4096


def test_servos_on_the_case_study_arm_reach_their_goal_counts():
    params = named_configuration("case_study")
    builder = DiagramBuilder()
    handles, _, servos = add_motorized_plant_to_builder(builder, params)
    ports = add_servos(builder, handles, servos, registers=ServoRegisters(p_gain=32))
    goal = np.array([0.5, -0.3])
    g = builder.AddSystem(ConstantVectorSource(goal))
    builder.Connect(g.get_output_port(), ports.input("goal_position"))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    Simulator(diagram, ctx).AdvanceTo(3.0)
    counts = ports.output("present_position_raw").Eval(ports.output("present_position_raw").get_system()
                                                         .GetMyContextFromRoot(ctx))
    np.testing.assert_allclose(counts, np.rint(2048 + goal * 4096 / (2 * math.pi)), atol=1)


def test_fused_servos_equal_firmware_followed_by_the_motor_block():
    from systems.motor import DcMotors

    regs = ServoRegisters(p_gain=40, i_gain=10, d_gain=20)
    fused = Servos([MX64], regs)
    fw, motors = ServoFirmware([MX64], regs), DcMotors([MX64])
    cf, cs, cm = fused.CreateDefaultContext(), fw.CreateDefaultContext(), motors.CreateDefaultContext()
    for ctx, sys_ in ((cf, fused), (cs, fw)):
        sys_.GetInputPort("goal_position").FixValue(ctx, [0.3])
    for q, w in [(0.0, 0.0), (0.01, 0.5), (0.03, 1.2), (0.05, 1.0)]:
        for ctx, sys_ in ((cf, fused), (cs, fw)):
            sys_.GetInputPort("joint_state").FixValue(ctx, [q, w])
            ctx.SetDiscreteState(sys_.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector().get_value())
        motors.GetInputPort("voltage").FixValue(cm, fw.GetOutputPort("voltage").Eval(cs))
        motors.GetInputPort("joint_velocity").FixValue(cm, [w])
        for port in ("torque", "current"):
            assert fused.GetOutputPort(port).Eval(cf)[0] == pytest.approx(motors.GetOutputPort(port).Eval(cm)[0])
