"""The emulator over real ptys: its servos answer as the ``systems.servo`` model does, replies take their wire
time, locked joints' servos answer, a wrong baud rate gets silence, and emulated time follows the wall clock."""

import time

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from hardware_interface import protocol as P
from hardware_interface.dynamixel_bus import DynamixelBus
from models.configurations import load_parameters
from models.control_table import counts_to_rad, rad_to_counts
from models.errors import IdseError
from models.parameters import ServoRegisters, replace
from systems.motor import add_motorized_plant_to_builder
from systems.servo import add_servos
from tests.emulator_fixtures import emulator_factory  # noqa: F401 - a fixture


def _servo_model_step(params, scenario, q0, goal_counts, p_gain, seconds):
    """Joint angles after ``seconds`` of the sim-station plant under ``systems.servo`` position firmware."""
    builder = DiagramBuilder()
    handles, _, servos = add_motorized_plant_to_builder(builder, params, scenario.plant_time_step_s)
    ports = add_servos(builder, handles, servos, registers=ServoRegisters(p_gain=p_gain), goal_units="counts",
                       with_registers=False)
    builder.ExportInput(ports.input("goal_position"), "goal")
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    plant_ctx = handles.plant.GetMyMutableContextFromRoot(ctx)
    handles.plant.SetPositions(plant_ctx, handles.positions(np.zeros(3), q0))
    diagram.GetInputPort("goal").FixValue(ctx, goal_counts)
    sim.AdvanceTo(seconds)
    return handles.plant.GetPositions(plant_ctx)[handles.joint_q]


def test_step_response_of_an_emulated_servo_equals_the_servo_model(emulator_factory):  # noqa: F811
    emu = emulator_factory()
    q0 = emu.physics.joint_state()[0]
    goal = np.rint(rad_to_counts(q0)) + np.array([300.0, -200.0])
    with DynamixelBus(emu.ports.bus, timeout_s=0.5) as bus:
        bus.sync_write("p_gain", {1: 24, 3: 24})
        bus.sync_write("goal_position", {1: int(goal[0]), 3: int(goal[1])})
        bus.set_torque([1, 3], True)
        got = []
        for _ in range(4):
            emu.advance(0.1)
            got.append([bus.read(i, "present_position") for i in (1, 3)])
    expected = [np.rint(rad_to_counts(_servo_model_step(emu.params, emu.scenario, q0, goal, 24, 0.1 * (k + 1))))
                for k in range(4)]
    assert abs(got[0][0] - rad_to_counts(q0[0])) > 50  # it moved
    np.testing.assert_allclose(got, expected, atol=1)


def test_a_reply_takes_its_wire_time_plus_the_return_delay(emulator_factory):  # noqa: F811
    emu = emulator_factory(return_delay=250, tcp_port=None)  # 250 x 2 us = 0.5 ms
    with DynamixelBus(emu.ports.bus, timeout_s=0.5) as bus:
        bus.sync_write("baud_rate", dict.fromkeys(range(1, 7), 34))  # every servo to 57142 bps (no answer)
        time.sleep(0.05)  # let it arrive at 1 Mbps before the port changes speed
    request, reply = P.read_packet(1, 36, 2), P.status(1, 0, b"\0\0")
    bound = P.wire_time_s(len(request) + len(reply), 2_000_000 / 35) + 0.0005
    with DynamixelBus(emu.ports.bus, baud=57600, timeout_s=0.5) as bus:
        times = []
        for _ in range(5):
            start = time.perf_counter()
            bus.read(1, "present_position")
            times.append(time.perf_counter() - start)
    assert min(times) >= bound and np.median(times) < bound + 0.01  # never early; late only by scheduling


def test_a_client_at_another_baud_rate_gets_no_answer(emulator_factory):  # noqa: F811
    emu = emulator_factory()
    with DynamixelBus(emu.ports.bus, baud=57600, timeout_s=0.01) as bus:
        assert bus.ping(1) is None
    with DynamixelBus(emu.ports.bus, baud=1_000_000, timeout_s=0.2) as bus:
        assert bus.ping(1) is not None


@pytest.mark.parametrize("when_locked, torque", [("hold", 1), ("unpowered", 0)])
def test_locked_joints_servos_answer_with_their_locked_angle(emulator_factory, when_locked, torque):  # noqa: F811
    params = load_parameters("case_study")
    params.locked[0] = replace(params.locked[0], angle=0.25)  # joint2 locked at 0.25 rad
    params.joints[1] = replace(params.joints[1], when_locked=when_locked)
    emu = emulator_factory(params=params)
    emu.advance(0.05)
    with DynamixelBus(emu.ports.bus, timeout_s=0.5) as bus:
        values = bus.bulk_read({2: ["present_position", "present_speed", "torque_enable"]})[2]
    assert counts_to_rad(values["present_position"]) == pytest.approx(0.25, abs=2 * np.pi / 4096)
    assert values["present_speed"] == 0 and values["torque_enable"] == torque


def test_emulated_time_follows_the_wall_clock(emulator_factory):  # noqa: F811
    emu = emulator_factory(realtime=True)
    time.sleep(0.1)
    t0, w0 = emu.time, time.perf_counter()
    time.sleep(0.5)
    assert emu.time - t0 == pytest.approx(time.perf_counter() - w0, abs=0.05)


def test_a_heavier_emulated_arm_lags_the_controllers_model(emulator_factory):  # noqa: F811
    light = emulator_factory()
    params = load_parameters("case_study")
    params.links[1] = replace(params.links[1], mass=4 * params.links[1].mass)  # link 2 is carried by joint 1
    params.links[2] = replace(params.links[2], mass=4 * params.links[2].mass)
    heavy = emulator_factory(params=params)
    moved = []
    for emu in (light, heavy):
        with DynamixelBus(emu.ports.bus, timeout_s=0.5) as bus:
            start = bus.read(1, "present_position")
            bus.write(1, "goal_position", start + 400)
            bus.set_torque([1], True)
            emu.advance(0.15)
            moved.append(bus.read(1, "present_position") - start)
    assert moved[1] < moved[0]


def test_a_bad_fault_spec_is_a_one_line_error():
    from emulator.faults import parse_fault

    for spec, needle in [("drop:2", "0..1"), ("error:1:smoke@1", "unknown error bit"), ("melt", "unknown fault"),
                         ("silent:x@1", "servo ID")]:
        with pytest.raises(IdseError, match=needle):
            parse_fault(spec)


def test_an_unread_pty_loses_bytes_instead_of_stalling_the_emulator():
    from emulator.serial_server import Pty

    pty = Pty()
    try:
        start = time.perf_counter()
        for _ in range(2000):  # 200 kB, far more than a pty buffers
            pty.write(b"x" * 100)
        assert time.perf_counter() - start < 1.0 and pty.overflow > 0
    finally:
        pty.close()


def test_a_pwm_held_at_the_torque_limit_trips_overload_and_the_limit_drops_to_zero(emulator_factory):  # noqa: F811
    from emulator.servo_bank import OVERLOAD_HOLD_S
    from hardware_interface.errors import ServoError

    emu = emulator_factory()
    with DynamixelBus(emu.ports.bus, timeout_s=0.5) as bus:
        start = bus.read(1, "present_position")
        bus.write(1, "torque_limit", 30)  # 3 % of the supply: far too weak to reach the goal soon
        bus.write(1, "goal_position", min(start + 1500, 4095))
        bus.set_torque([1], True)
        emu.advance(0.5 * OVERLOAD_HOLD_S)
        assert bus.read(1, "present_load") in (30, 1024 + 30)  # the PWM sits at the limit
        emu.advance(OVERLOAD_HOLD_S)
        with pytest.raises(ServoError) as info:
            bus.read(1, "torque_limit")
    assert info.value.bits == ["overload"] and info.value.result == 0


def test_torque_mode_drives_the_goal_current_and_switching_modes_keeps_answering(emulator_factory):  # noqa: F811
    from models.control_table import amps_to_goal_torque, current_to_amps

    emu = emulator_factory()
    with DynamixelBus(emu.ports.bus, timeout_s=0.5) as bus:
        bus.set_torque([3], True)
        bus.set_torque_mode(3, True)
        bus.write(3, "goal_torque", amps_to_goal_torque(-0.45))  # 100 units of 4.5 mA, CW
        emu.advance(0.05)
        current = current_to_amps(bus.read(3, "current"))
        bus.set_torque_mode(3, False)
        emu.advance(0.01)
        assert bus.read(3, "torque_control_mode_enable") == 0
    # The firmware's current loop sets V = R i + Ke N w: the motor current is the goal (to the register's 4.5 mA).
    assert current == pytest.approx(-0.45, abs=0.0045)
