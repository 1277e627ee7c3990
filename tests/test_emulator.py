"""The emulator over real ptys, against the MX e-manual and closed forms: a P-only step on a one-joint free-base arm
overshoots and peaks as the second-order loop from the e-manual's gain scaling and stall figures predicts; present
position, speed and current read back in the e-manual's units (4096 counts per turn about 2048, 0.114 rpm and 4.5 mA
per unit, bit 10 the direction); replies take their wire time, locked joints' servos answer, a wrong baud rate gets
silence, and emulated time follows the wall clock. The raw values are worked out by hand here, never through
``models.control_table``."""

import math
import time

import numpy as np
import pytest

from hardware_interface import protocol as P
from hardware_interface.dynamixel_bus import DynamixelBus
from models.configurations import load_parameters
from models.errors import IdseError
from models.parameters import replace
from tests.conftest import REPO
from tests.emulator_fixtures import emulator_factory  # noqa: F401 - a fixture

COUNTS_PER_RAD = 4096 / (2 * math.pi)
"""e-manual: goal and present position 0..4095 over 360 deg; 2048 is the joint's zero (the horn's mounting)."""
RPM_PER_SPEED_UNIT = 0.114
AMPS_PER_CURRENT_UNIT = 0.0045
MX106 = {"stall_torque": 8.4, "stall_current": 5.2, "no_load_rpm": 45.0, "volts": 12.0}
"""MX-106T at 12 V (e-manual), the servo of joint 1."""


def _one_joint_arm():
    """The case-study arm with only joint 1 active (scenarios/params/one_joint.yaml), and its joint's inertia with
    the planar base free: constant in the pose, since joint 1 sits at the centre of the round base."""
    from models.plant import make_plant

    params = load_parameters("case_study", str(REPO / "scenarios" / "params" / "one_joint.yaml"))
    h = make_plant(params, 0.0)
    ctx = h.plant.CreateDefaultContext()
    m = h.plant.CalcMassMatrix(ctx)
    b, j = h.base_v, h.joint_v
    inertia = float((m[np.ix_(j, j)] - m[np.ix_(j, b)] @ np.linalg.solve(m[np.ix_(b, b)], m[np.ix_(b, j)]))[0, 0])
    return params, inertia


def test_a_p_only_step_of_an_emulated_servo_overshoots_as_the_e_manual_loop_predicts(emulator_factory):  # noqa: F811
    # Firmware P = 32: Kp = P/8 PWM per count (e-manual), PWM 1023 = 12 V, so Kp = 4 x 12/1023 V per count. The
    # motor: torque per volt at standstill K = 8.4 N m / 12 V, damping b = 8.4 N m / no-load speed (45 rpm). The
    # loop I q'' + b q' = K Kp (goal - q) has wn^2 = K Kp / I, zeta = b / (2 sqrt(K Kp I)).
    params, inertia = _one_joint_arm()
    p_reg = 32
    kp = p_reg / 8.0 * MX106["volts"] / 1023.0 * COUNTS_PER_RAD
    k = MX106["stall_torque"] / MX106["volts"]
    b = MX106["stall_torque"] / (MX106["no_load_rpm"] * 2 * math.pi / 60.0) + params.joints["joint1"].viscous_friction
    wn = math.sqrt(k * kp / inertia)
    zeta = b / (2.0 * math.sqrt(k * kp * inertia))
    overshoot = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    t_peak = math.pi / (wn * math.sqrt(1.0 - zeta**2))
    emu = emulator_factory(params=params)
    step = 200
    with DynamixelBus(emu.ports.bus, timeout_s=0.5) as bus:
        start = bus.read(1, "present_position")
        bus.write(1, "p_gain", p_reg)
        bus.write(1, "goal_position", start + step)
        bus.set_torque([1], True)
        times, counts = [], []
        t0 = emu.time
        for _ in range(200):
            emu.advance(0.002)
            times.append(emu.time - t0)
            counts.append(bus.read(1, "present_position") - start)
    counts = np.array(counts)
    assert (counts.max() - step) / step == pytest.approx(overshoot, abs=0.015)  # 3 counts of 200
    assert times[int(np.argmax(counts))] == pytest.approx(t_peak, rel=0.05)


def test_present_speed_and_current_read_in_e_manual_units(emulator_factory):  # noqa: F811
    # Mid-step, one BULK_READ snapshot: speed = 0.114 rpm per unit of the true joint speed, bit 10 set when turning
    # clockwise (negative); current = 2048 + i / 4.5 mA, with the motor current i = (V - V w / w_no_load) / R
    # from the PWM the servo applies (present load, in 1/1023 of the supply) and R = 12 V / stall current.
    params, _ = _one_joint_arm()
    emu = emulator_factory(params=params)
    with DynamixelBus(emu.ports.bus, timeout_s=0.5) as bus:
        start = bus.read(1, "present_position")
        bus.write(1, "p_gain", 32)
        bus.write(1, "goal_position", start - 300)  # clockwise
        bus.set_torque([1], True)
        emu.advance(0.08)
        raw = bus.bulk_read({1: ["present_speed", "present_load", "current"]})[1]
    w = emu.physics.joint_state()[1][0]
    assert w < -0.5
    assert raw["present_speed"] & 1024  # the direction bit: clockwise
    assert (raw["present_speed"] & 1023) == pytest.approx(abs(w) * 60 / (2 * math.pi) / RPM_PER_SPEED_UNIT, abs=1.0)
    pwm = (raw["present_load"] & 1023) * (-1 if raw["present_load"] & 1024 else 1)
    volts = pwm / 1023.0 * MX106["volts"]
    w_no_load = MX106["no_load_rpm"] * 2 * math.pi / 60.0
    amps = (volts - MX106["volts"] * w / w_no_load) / (MX106["volts"] / MX106["stall_current"])
    assert raw["current"] - 2048 == pytest.approx(amps / AMPS_PER_CURRENT_UNIT, abs=2.0)
    assert abs(raw["current"] - 2048) > 50  # a real current, not the idle 2048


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
    params.joints["joint2"] = replace(params.joints["joint2"], when_locked=when_locked)
    emu = emulator_factory(params=params)
    emu.advance(0.05)
    with DynamixelBus(emu.ports.bus, timeout_s=0.5) as bus:
        values = bus.bulk_read({2: ["present_position", "present_speed", "torque_enable"]})[2]
    assert values["present_position"] == round(2048 + 0.25 * COUNTS_PER_RAD)  # 2211 (e-manual: 4096 per turn)
    assert values["present_speed"] == 0 and values["torque_enable"] == torque


def test_emulated_time_follows_the_wall_clock(emulator_factory):  # noqa: F811
    emu = emulator_factory(realtime=True)
    time.sleep(0.5)  # past its first steps, which can run tens of ms behind (63 ms once, in a full suite)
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
    emu = emulator_factory()
    with DynamixelBus(emu.ports.bus, timeout_s=0.5) as bus:
        bus.set_torque([3], True)
        bus.set_torque_mode(3, True)
        bus.write(3, "goal_torque", 1024 + 100)  # 100 units of 4.5 mA with bit 10 set: 0.45 A clockwise
        emu.advance(0.05)
        current = (bus.read(3, "current") - 2048) * AMPS_PER_CURRENT_UNIT
        bus.set_torque_mode(3, False)
        emu.advance(0.01)
        assert bus.read(3, "torque_control_mode_enable") == 0
    # The firmware's current loop sets V = R i + Ke N w: the motor current is the goal (to the register's 4.5 mA).
    assert current == pytest.approx(-0.45, abs=0.0045)


def test_a_rebooted_servo_keeps_its_eeprom_and_comes_back_limp_in_position_mode(emulator_factory):  # noqa: F811
    emu = emulator_factory(faults=["reboot:3@0.1"])
    with DynamixelBus(emu.ports.bus, timeout_s=0.5) as bus:
        bus.write(3, "max_torque", 800)  # EEPROM (14)
        bus.write(3, "torque_limit", 300)  # RAM (34)
        bus.set_torque([3], True)
        bus.set_torque_mode(3, True)
        bus.write(3, "goal_torque", 100)
        emu.advance(0.05)
        before = bus.read(3, "torque_enable"), bus.read(3, "torque_control_mode_enable")
        emu.advance(0.1)
        after = {name: bus.read(3, name) for name in ("torque_enable", "torque_control_mode_enable", "goal_torque",
                                                      "max_torque", "torque_limit")}
    assert before == (1, 1)
    # e-manual: RAM at power-up: torque off, position mode, goal torque 0, Torque Limit = Max Torque (EEPROM kept).
    assert after == {"torque_enable": 0, "torque_control_mode_enable": 0, "goal_torque": 0, "max_torque": 800,
                     "torque_limit": 800}
