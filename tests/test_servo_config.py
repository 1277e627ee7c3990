"""The servos configured and checked at start-up (issue 19 items 4 and 6) over real ptys: a factory arm is refused
naming the servo and the fix; ``--configure`` programs the EEPROM (torque off first, both angle limits in one
WRITE) so the servos then refuse an out-of-range goal on their own; torque mode is entered goal torque first and
left after torque off; the emulated firmware's partial writes and angle-limit error bit. Expected bytes are built
here from the e-manual's Protocol 1.0 layout and MX control tables (addresses, 0.088 deg per count, error bit 1 =
angle limit, bit 3 = range), not taken from the code under test."""

import math
import time

import numpy as np
import pytest

from hardware_interface import protocol as P
from models.units import deg
from tests.cli_inprocess import call_idse, error_line
from tests.emulated_arm import CASE_STUDY, FAST, GAINS, TOLERANT, WINDOW, PacketLog, read_json
from tests.emulator_fixtures import emulator_factory  # noqa: F401 - a fixture

RUN = [*GAINS, *FAST, *TOLERANT, *WINDOW, "duration_s=0.3"]
COUNTS_PER_DEG = 4096 / 360.0  # e-manual: 0.088 deg per unit, 4096 over a turn; count 2048 at the joint's zero


def _packet(pid: int, inst: int, params: bytes) -> bytes:
    body = bytes([pid, len(params) + 2, inst]) + params
    return b"\xff\xff" + body + bytes([~sum(body) & 0xFF])


def _emulator(*, factory_eeprom: bool = True, return_delay: int = 0, overrides=()):
    from diagrams.scenario import load_scenario
    from emulator import Emulator
    from models.configurations import load_parameters

    scenario = load_scenario(CASE_STUDY, [*GAINS, *overrides])
    emu = Emulator(scenario, load_parameters(scenario.config), usb_latency_ms=None, return_delay=return_delay,
                   configured=not factory_eeprom)
    emu.start()
    return emu


def _run(emu, out, *extra, sets=()):
    args = []
    for item in [*RUN, *sets]:
        args += ["--set", item]
    return call_idse("hardware", "run", CASE_STUDY, "--port", emu.ports.bus, "--imu-port", emu.ports.imu,
                     "--out", str(out), "--quiet", *extra, *args)


def _limits_by_hand(joint) -> tuple[int, int]:
    lo = 2048 + deg(joint.lower_limit) * COUNTS_PER_DEG
    hi = 2048 + deg(joint.upper_limit) * COUNTS_PER_DEG
    return max(0, math.ceil(lo - 1e-9)), min(4095, math.floor(hi + 1e-9))


def test_angle_limits_are_the_joint_limits_in_counts_rounded_inwards():
    from hardware_interface.servo_config import angle_limit_counts

    assert angle_limit_counts(math.radians(-150), math.radians(150)) == (342, 3754)  # 2048 -+ 1706.7
    assert angle_limit_counts(math.radians(-90), math.radians(90)) == (1024, 3072)
    assert angle_limit_counts(math.radians(-200), math.radians(200)) == (0, 4095)


def test_a_factory_arm_is_refused_before_any_write_naming_the_servo_its_limits_and_the_fix(tmp_path):
    emu = _emulator(return_delay=250)
    log = PacketLog(emu)
    try:
        result = _run(emu, tmp_path / "run")
    finally:
        emu.stop()
    line = error_line(result, "servo 1 (joint1)", "angle limits 0..4095", "--configure", "more")
    assert "wheel" not in line
    writes = [(c, p) for _, c, _, p in log.packets if c not in (P.PING, P.READ)]
    assert writes and set(writes) == {(P.WRITE, bytes([24, 0]))}  # read only, then the session's torque off
    assert not (tmp_path / "run").exists()


def test_configure_writes_the_eeprom_torque_off_first_and_then_each_servo_refuses_a_goal_beyond_its_limits(tmp_path):
    from models.configurations import load_parameters
    from models.parameters import servo_ids

    emu = _emulator(return_delay=250)
    emu.bank.servos[5].set("cw_angle_limit", 0)  # joint5's servo in wheel mode
    emu.bank.servos[5].set("ccw_angle_limit", 0)
    log = PacketLog(emu)
    try:
        result = _run(emu, tmp_path / "run", "--configure")
        assert result.returncode == 0, result.stderr
        params = load_parameters("case_study")
        ids = servo_ids(params)
        for name, joint in params.joints.items():
            sid = ids[name]
            table = emu.bank.servos[sid].table
            cw, ccw = _limits_by_hand(joint)
            assert bytes(table[6:10]) == bytes([cw & 0xFF, cw >> 8, ccw & 0xFF, ccw >> 8]), name
            assert (table[5], table[16], table[22]) == (0, 2, 1), name  # return delay, status return, divider
            # Limits that differed from the factory's 0..4095 are written in one WRITE: address 6, the four bytes.
            if (cw, ccw) != (0, 4095) or sid == 5:
                assert (P.WRITE, sid, bytes([6, cw & 0xFF, cw >> 8, ccw & 0xFF, ccw >> 8])) in [
                    (c, i, p) for _, c, i, p in log.packets], name
        # Servo 2 holds its locked joint (torque on at power-up in the emulator): torque off before its EEPROM.
        order = [(c, p[:2]) for _, c, i, p in log.packets if i == 2 and c == P.WRITE]
        assert order.index((P.WRITE, bytes([24, 0]))) < order.index((P.WRITE, bytes([5, 0])))
        assert read_json(tmp_path / "run/summary.json")["startup"]["configuration"]["torque_switched_off"] == [2, 4,
                                                                                                              5, 6]
        # The PC gone: servo 3 (joint3, limits 342..3754) told to go to count 100 with torque on.
        with open(emu.ports.bus, "r+b", buffering=0) as port:
            import tty

            tty.setraw(port.fileno())
            port.write(_packet(3, P.WRITE, bytes([24, 1])))
            time.sleep(0.02)
            port.read(6)
            port.write(_packet(3, P.WRITE, bytes([30, 100, 0])))
            time.sleep(0.02)
            status = port.read(6)
            time.sleep(0.6)
            port.write(_packet(3, P.READ, bytes([36, 2])))
            time.sleep(0.02)
            present = port.read(8)
            port.write(_packet(3, P.WRITE, bytes([24, 0])))
            time.sleep(0.02)
    finally:
        emu.stop()
    assert status == _packet(3, 0x02, b"")  # error bit 1, angle limit (Protocol 1.0 status packet)
    position = present[5] | present[6] << 8
    assert position >= 342 - 5, position  # it stopped at its CW limit, not at 100


def test_a_servo_that_does_not_acknowledge_writes_gets_status_return_level_2_and_is_read_back(tmp_path):
    emu = _emulator()
    emu.bank.servos[3].set("status_return_level", 1)  # answers READ and PING only
    log = PacketLog(emu)
    try:
        result = _run(emu, tmp_path / "run", "--configure")
        level = emu.bank.servos[3].get("status_return_level")
    finally:
        emu.stop()
    assert result.returncode == 0, result.stderr
    assert level == 2
    sent = [(c, p) for _, c, i, p in log.packets if i == 3]
    k = sent.index((P.WRITE, bytes([16, 2])))
    assert (P.READ, bytes([16, 1])) in sent[k + 1:]


def test_torque_mode_is_entered_goal_torque_first_confirmed_each_cycle_and_left_after_torque_off(tmp_path):
    emu = _emulator(factory_eeprom=False, overrides=["controller.scheme=computed_torque"])
    log = PacketLog(emu)
    try:
        result = _run(emu, tmp_path / "run", sets=["controller.scheme=computed_torque"])
        modes = {sid: emu.bank.servos[sid].get("torque_control_mode_enable") for sid in (1, 3)}
    finally:
        emu.stop()
    assert result.returncode == 0, result.stderr
    writes = [(k, c, i, p) for k, (_, c, i, p) in enumerate(log.packets) if c in (P.WRITE, P.SYNC_WRITE)]

    def first(pred):
        return next(k for k, c, i, p in writes if pred(c, i, p))

    for sid in (1, 3):
        goal0 = first(lambda c, i, p, s=sid: c == P.WRITE and i == s and p == bytes([71, 0, 0]))
        sync_on = first(lambda c, i, p, s=sid: c == P.SYNC_WRITE and p[:2] == bytes([70, 1])
                        and bytes([s, 1]) in p[2:])
        assert goal0 < sync_on  # goal torque 0 written before torque mode is switched on
    # Each cycle's BULK_READ covers address 70 for both servos: blocks (length, id, 36) of 35 bytes.
    bulks = [p for _, c, _, p in log.packets if c == P.BULK_READ]
    assert bulks and bytes([35, 1, 36]) in bulks[-1] and bytes([35, 3, 36]) in bulks[-1]
    # Stopping: goal torque 0 broadcast, then torque off twice by broadcast, then torque mode off per servo.
    stop = [(c, i, p) for _, c, i, p in log.packets[sync_on:]]
    g = stop.index((P.WRITE, P.BROADCAST_ID, bytes([71, 0, 0])))
    t = [k for k, x in enumerate(stop) if x == (P.WRITE, P.BROADCAST_ID, bytes([24, 0]))]
    m = [k for k, x in enumerate(stop) if x[0] == P.WRITE and x[2] == bytes([70, 0])]
    assert len(t) >= 2 and g < t[0] < t[1] and m and min(m) > t[1]
    assert modes == {1: 0, 3: 0}


def test_without_the_current_register_the_loop_reads_both_torque_modes_first_then_one_servos_a_cycle(tmp_path):
    sets = ["controller.scheme=computed_torque", "hardware.read_current=false"]
    emu = _emulator(factory_eeprom=False, overrides=sets)
    log = PacketLog(emu)
    try:
        result = _run(emu, tmp_path / "run", sets=sets)
    finally:
        emu.stop()
    assert result.returncode == 0, result.stderr
    on = next(k for k, (_, c, _, p) in enumerate(log.packets) if c == P.SYNC_WRITE and p[:2] == bytes([70, 1]))
    loop = [p for _, c, _, p in log.packets[on:] if c == P.BULK_READ]
    # Blocks (length, id, address): from 36, 35 bytes reach torque control mode (70), 8 end at present temperature.
    assert bytes([35, 1, 36]) in loop[0] and bytes([35, 3, 36]) in loop[0]  # the hand-over's cycle: both modes
    # Then one servo's mode a cycle, in turn: consecutive cycles differ (a retried read repeats its cycle's request).
    turns = [p for k, p in enumerate(loop[1:]) if p != loop[k]]
    assert len(turns) > 10
    for k, p in enumerate(turns):
        checked = [sid for sid in (1, 3) if bytes([35, sid, 36]) in p]
        unchecked = [sid for sid in (1, 3) if bytes([8, sid, 36]) in p]
        assert len(checked) == 1 and unchecked == [4 - checked[0]], (k, p.hex())


def test_a_write_of_the_low_byte_alone_changes_that_byte_and_keeps_the_high_one(emulator_factory):  # noqa: F811
    from hardware_interface.dynamixel_bus import DynamixelBus

    emu = emulator_factory()
    emu.bank.servos[3].set("goal_position", 0x0801)
    with DynamixelBus(emu.ports.bus, 1_000_000, timeout_s=0.05) as bus:
        _, error = bus.ph.writeTxRx(bus.port, 3, 30, 1, [0x10])  # the low byte of goal position (30, 31) only
        assert error == 0 and bus.read_block(3, 30, 2) == bytes([0x10, 0x08])
        _, error = bus.ph.writeTxRx(bus.port, 3, 31, 1, [0x10])  # high byte 0x10: 0x1010 = 4112 > 4095
        assert error == 0x08 and bus.read_block(3, 30, 2) == bytes([0x10, 0x08])  # range bit, nothing written


def test_the_current_guard_of_a_servo_without_a_current_register_works_from_its_present_load():
    from hardware_interface.bus_system import Measurement, guard_current, servo_layout
    from hardware_interface.read_timing import read_request
    from hardware_interface.safety import Guards, HardwareSettings
    from models.configurations import load_parameters

    params = load_parameters("case_study")
    params.joints["joint3"].servo = "MX-28T"  # joint3 on an MX-28 (e-manual: no current register, stall current 1.4 A)
    layout = servo_layout(params, ["joint1", "joint3"])
    assert "current" not in read_request(layout)[3] and "current" in read_request(layout)[1]
    m = Measurement(*(np.full(2, v) for v in (0.0, 0.0, math.nan, 12.0, 30.0, 0.95)))
    m.current[0] = 0.1
    amps = guard_current(layout, m)
    assert amps == pytest.approx([0.1, 0.95 * 1.4])  # the load's share of the stall current, not 0
    guards = Guards(layout.joint_names, layout.lower, layout.upper, layout.stall_current, HardwareSettings(), 0.01,
                    120.0)
    trips = [guards.check(0.01 * k, m.q, m.qd, amps) for k in range(3)]
    assert trips[:2] == [None, None] and trips[2].kind == "current_limit" and "joint3" in trips[2].detail


