"""The hardware-day-one guards on Protocol 2.0 servos (issue 21 item 3 with issue 19's guards), over real ptys against
the emulated X-series arm (XM540-W270 on joints 1-2, XM430-W350 on 3-6: scenarios/case_study_xseries.yaml): the
operating modes entered safely (torque off to switch, goal current 0 after the switch and before torque on), the
hand-over to current mode and the stop in the e-manual's order, a hardware error mid-run reported by its bits with
torque off, start-up interrupted at its packets, ``idse hardware check`` and ``scan``. Addresses and values are the
e-manual's (XM430-W350 table: Operating Mode 11, Torque Enable 64, Goal Current 102, Goal Position 116; Operating
Mode 0 current, 3 position), typed here."""

import json
import os
import signal
import threading
import time

import pytest

from hardware_interface import protocol2 as P
from tests.cli_inprocess import call_idse
from tests.conftest import REPO
from tests.emulated_arm import FAST, INTO_LOOP_S, TOLERANT, WINDOW

SCENARIO = str(REPO / "scenarios" / "case_study_xseries.yaml")
GAINS = ["controller.gains.kp=[60.0,50.0]", "controller.gains.ki=[4.0,3.0]", "controller.gains.kd=[2.0,1.8]"]
"""Gains given so each run skips the tuner (the values only need to be stable on the X-series arm)."""
RUN = [*GAINS, *FAST, *TOLERANT, *WINDOW, "duration_s=0.3", "trajectory.duration_s=1.5", "trajectory.path.length=0.07"]
OPERATING_MODE, TORQUE_ENABLE, GOAL_CURRENT = 11, 64, 102
CURRENT, POSITION = 0, 3


def _emulator(factory: bool = False, faults=(), tcp: bool = False, overrides=()):
    from diagrams.scenario import load_scenario
    from emulator import FAST as TIMING
    from emulator import Emulator
    from models.configurations import load_parameters

    scenario = load_scenario(SCENARIO, [*GAINS, *overrides])
    params = load_parameters(scenario.config, scenario.params_file)
    timing = {} if factory else {**TIMING, "configured": True}
    emu = Emulator(scenario, params, faults=list(faults), tcp_port=0 if tcp else None, **timing)
    emu.start()
    return emu


def _run(emu, out, *extra, port=None, sets=()):
    args = []
    for item in [*RUN, *sets]:
        args += ["--set", item]
    return call_idse("hardware", "run", SCENARIO, "--port", port or emu.ports.bus, "--imu-port", emu.ports.imu,
                     "--out", str(out), "--quiet", *extra, *args)


def _log(emu) -> list:
    packets = []
    emu.bus_server.request_hook = lambda i, p: packets.append((i, p.code, p.id, bytes(p.params)))
    return packets


def _writes(packets, address: int) -> list[tuple[int, int, int, int]]:
    """(packet index, instruction, servo id, value) of each WRITE or SYNC WRITE starting at ``address``."""
    out = []
    for k, code, pid, params in packets:
        if code == P.WRITE and params[:2] == address.to_bytes(2, "little"):
            out.append((k, code, pid, int.from_bytes(params[2:], "little", signed=True)))
        elif code == P.SYNC_WRITE and params[:2] == address.to_bytes(2, "little"):
            size = params[2] | params[3] << 8
            body = params[4:]
            for j in range(0, len(body), size + 1):
                out.append((k, code, body[j], int.from_bytes(body[j + 1:j + 1 + size], "little", signed=True)))
    return out


def _torque(emu) -> dict[int, int]:
    with emu.bank.lock:
        return {sid: s.get("torque_enable") for sid, s in emu.bank.servos.items()}


def test_current_mode_is_entered_with_torque_off_and_goal_current_0_after_the_switch(tmp_path):
    emu = _emulator()
    for sid in (1, 3):  # the arm held up in position mode when the run starts: torque on
        emu.bank.servos[sid].set("torque_enable", 1)
        emu.bank._sync_firmware(emu.bank.servos[sid])
    packets = _log(emu)
    try:
        result = _run(emu, tmp_path / "run", sets=["controller.scheme=computed_torque",
                                                   "hardware.move_to_start_speed_deg_s=0"])
        modes = {sid: emu.bank.servos[sid].get("operating_mode") for sid in (1, 3)}
    finally:
        emu.stop()
    assert result.returncode == 0, result.stderr
    for sid in (1, 3):
        off = [k for k, c, i, v in _writes(packets, TORQUE_ENABLE) if i == sid and v == 0]
        mode = [k for k, c, i, v in _writes(packets, OPERATING_MODE) if i == sid and v == CURRENT]
        zero = [k for k, c, i, v in _writes(packets, GOAL_CURRENT) if i == sid and v == 0]
        on = [k for k, c, i, v in _writes(packets, TORQUE_ENABLE) if i == sid and v == 1]
        assert off and mode and zero and on, sid
        assert off[0] < mode[0] < zero[0] < on[0], sid  # torque off, mode, goal current 0, torque on
    # Stopping: goal current 0 broadcast, torque off twice by broadcast, then position mode per servo.
    stop = [(c, i, p) for _, c, i, p in packets[on[0]:]]
    g = stop.index((P.WRITE, P.BROADCAST_ID, GOAL_CURRENT.to_bytes(2, "little") + bytes(2)))
    t = [k for k, x in enumerate(stop) if x == (P.WRITE, P.BROADCAST_ID, TORQUE_ENABLE.to_bytes(2, "little") + b"\0")]
    m = [k for k, x in enumerate(stop) if x[0] == P.WRITE and x[2] == OPERATING_MODE.to_bytes(2, "little") + b"\3"]
    assert len(t) >= 2 and g < t[0] < t[1] and m and min(m) > t[1]
    assert modes == {1: POSITION, 3: POSITION}


@pytest.mark.parametrize("mode, code", [("current_based_position", 5), ("extended_position", 4)])
def test_a_position_mode_is_entered_with_torque_off_and_current_based_takes_the_guard_as_goal_current(
        tmp_path, mode, code):
    """hardware.servos.position_mode on the active joints (1 and 3 in the case study; the held ones stay in
    Position Control Mode 3). Current-based Position: Goal Current is the run's current guard, 0.9 of the e-manual's
    stall current in 2.69 mA units (XM540-W270 4.4 A: 1472; XM430-W350 2.3 A: 769)."""
    emu = _emulator()
    for sid in (1, 3):  # the arm held up in position mode when the run starts: torque on
        emu.bank.servos[sid].set("torque_enable", 1)
        emu.bank._sync_firmware(emu.bank.servos[sid])
    packets = _log(emu)
    try:
        result = _run(emu, tmp_path / "run", sets=[f"hardware.servos.position_mode={mode}"])
        with emu.bank.lock:
            modes = {sid: s.get("operating_mode") for sid, s in emu.bank.servos.items()}
            goals = {sid: s.get("goal_current") for sid, s in emu.bank.servos.items()}
    finally:
        emu.stop()
    assert result.returncode == 0, result.stderr
    assert modes == {1: code, 2: POSITION, 3: code, 4: POSITION, 5: POSITION, 6: POSITION}
    if code == 5:
        assert goals[1] == int(0.9 * 4.4 / 2.69e-3) == 1472 and goals[3] == int(0.9 * 2.3 / 2.69e-3) == 769
    for sid in (1, 3):
        off = [k for k, c, i, v in _writes(packets, TORQUE_ENABLE) if i == sid and v == 0]
        switch = [k for k, c, i, v in _writes(packets, OPERATING_MODE) if i == sid and v == code]
        on = [k for k, c, i, v in _writes(packets, TORQUE_ENABLE) if i == sid and v == 1]
        assert off and switch and on and off[0] < switch[0] < on[0], sid


def test_hand_over_from_the_move_to_start_switches_with_torque_off_in_one_cycle(tmp_path):
    emu = _emulator()
    packets = _log(emu)
    try:
        result = _run(emu, tmp_path / "run", sets=["controller.scheme=computed_torque"])
    finally:
        emu.stop()
    assert result.returncode == 0, result.stderr
    syncs = [(k, a) for k, code, _, params in packets if code == P.SYNC_WRITE
             for a in [int.from_bytes(params[:2], "little")]]
    mode = next(k for k, a in syncs if a == OPERATING_MODE)
    before = [a for k, a in syncs if k < mode][-1:]
    after = [a for k, a in syncs if k > mode][:2]
    assert before == [TORQUE_ENABLE] and after == [GOAL_CURRENT, TORQUE_ENABLE]  # off, mode, currents, on
    reads = [code for k, code, _, _ in packets if k == mode + 3]
    assert reads and reads[0] in (P.SYNC_READ, P.FAST_SYNC_READ)  # the mode read back in the same cycle


def test_a_hardware_error_mid_run_stops_it_naming_the_bits_with_torque_off(tmp_path):
    from emulator.faults import Fault

    emu = _emulator()

    def inject():  # an overload of servo 3 half a second into the loop (past the move to start and stationary window)
        end = time.monotonic() + 30
        while time.monotonic() < end and not all(_torque(emu)[s] for s in (1, 3)):
            time.sleep(0.005)
        emu.timed.append(Fault("error", servo_id=3, bit="overload", at_s=emu.time + INTO_LOOP_S))

    thread = threading.Thread(target=inject, daemon=True)
    thread.start()
    try:
        result = _run(emu, tmp_path / "run", sets=["duration_s=2.0"])
        thread.join(5)
        torque = _torque(emu)
        status = emu.bank.servos[3].get("hardware_error_status")
    finally:
        emu.stop()
    assert result.returncode == 1, result.stderr
    faults = json.loads((tmp_path / "run" / "faults.json").read_text())["faults"]
    assert faults[0]["kind"] == "servo_error" and "servo 3: status error alert, overload" in faults[0]["detail"]
    assert not any(torque.values()) and status == 0x20  # e-manual: overload is bit 5 of Hardware Error Status


def test_the_current_guard_reads_x_series_currents_in_their_units_and_stops_the_run(tmp_path):
    """The current guard on Present Current (126, 2.69 mA a unit on the XM430 and XM540): 5 % of the e-manual's
    stall currents (XM540-W270 4.4 A on joint 1, XM430-W350 2.3 A on joint 3), two read cycles in a row above it
    on one joint end the log, and none before."""
    import numpy as np

    from idse.report.logs import read_csv

    fraction = 0.05
    emu = _emulator()
    try:
        result = _run(emu, tmp_path / "run", sets=["duration_s=3.0", "trajectory.duration_s=6",
                                                   "trajectory.path.length=0.7",
                                                   f"hardware.current_limit_fraction={fraction}",
                                                   "hardware.current_limit_periods=2",
                                                   "hardware.imu_timeout_periods=10"])  # the claim is the current guard
        torque = _torque(emu)
    finally:
        emu.stop()
    assert result.returncode == 1, result.stderr
    assert json.loads((tmp_path / "run" / "faults.json").read_text())["faults"][0]["kind"] == "current_limit"
    assert not any(torque.values())
    log = read_csv(tmp_path / "run" / "log.csv")
    timing = read_csv(tmp_path / "run" / "timing.csv")
    period = float(np.median(np.diff(timing["t"][timing["t"] >= 0])))
    valid = {round(t / period) for t, ok in zip(timing["t"], timing["valid"]) if ok and t >= 0}
    read = np.array([round(t / period) in valid for t in log["t"]])
    over = {j: np.abs(log[f"current_{j}"])[read] > fraction * stall for j, stall in (("joint1", 4.4), ("joint3", 2.3))}
    assert any(np.all(o[-2:]) for o in over.values())
    for o in over.values():
        assert np.all(np.convolve(o[:-1].astype(int), np.ones(2, dtype=int), mode="valid") < 2)


def test_check_is_no_go_on_a_factory_arm_and_go_once_configured(tmp_path):
    emu = _emulator(factory=True)
    try:
        sets = [x for item in GAINS for x in ("--set", item)]
        before = {sid: bytes(s.table[:64]) for sid, s in emu.bank.servos.items()}
        result = call_idse("hardware", "check", SCENARIO, "--port", emu.ports.usb, "--set",
                           f"hardware.sysfs_root={emu.ports.sysfs_root}", *sets)
        after = {sid: bytes(s.table[:64]) for sid, s in emu.bank.servos.items()}
        torque = {sid: s.get("torque_enable") for sid, s in emu.bank.servos.items() if not s.locked}
    finally:
        emu.stop()
    lines = result.stdout.splitlines()
    assert result.returncode == 1 and lines[-1].startswith("no-go")
    assert any(line.startswith("NO-GO  usb latency") for line in lines)
    assert any(line.startswith("NO-GO  config 1") and "position limits 0..4095" in line for line in lines)
    assert any(line.startswith("NO-GO  config 3") and "return delay 250" in line for line in lines)
    assert after == before and not any(torque.values())  # nothing written, torque never on
    emu = _emulator()
    try:
        result = call_idse("hardware", "check", SCENARIO, "--port", emu.ports.bus, "--imu-port", emu.ports.imu,
                           *sets)
    finally:
        emu.stop()
    assert result.returncode == 0 and result.stdout.splitlines()[-1] == "go", result.stdout
    assert "XM540-W270" in result.stdout and "shutdown on overheating" in result.stdout


def test_configure_programs_a_factory_arm_and_a_stock_adapter_is_caught_before_torque(tmp_path):
    emu = _emulator(factory=True)
    try:
        refused = _run(emu, tmp_path / "refused", port=emu.ports.bus)  # 16 ms chip on the bare pty, factory EEPROM
        configured = _run(emu, tmp_path / "run", "--configure", port=emu.ports.usb,
                          sets=[f"hardware.sysfs_root={emu.ports.sysfs_root}"])
        limits = {sid: (s.get("min_position_limit"), s.get("max_position_limit")) for sid, s in emu.bank.servos.items()}
        delays = {s.get("return_delay_time") for s in emu.bank.servos.values()}
        torque = _torque(emu)  # after the run: torque off on every servo, the held ones included
    finally:
        emu.stop()
    assert refused.returncode == 2 and "position limits" in refused.stderr
    assert configured.returncode == 0, configured.stderr
    assert limits[1] == (114, 3982) and limits[2] == (1024, 3072)  # 2048 -+ 170 deg and 90 deg at 4096/360 per deg
    assert delays == {0} and not any(torque.values())
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["startup"]["usb_latency"]["found_ms"] == 16 and summary["startup"]["usb_latency"]["ms"] == 1
    emu = _emulator(factory=True, overrides=["hardware.servos.return_delay_time=0"])
    for servo in emu.bank.servos.values():  # configured EEPROM, but the stock adapter and its 16 ms on a bare pty
        servo.set("return_delay_time", 0)
    try:
        result = _run(emu, tmp_path / "slow", "--configure", port=emu.ports.bus)
        torque = {sid: s.get("torque_enable") for sid, s in emu.bank.servos.items() if not s.locked}
    finally:
        emu.stop()
    assert result.returncode == 2 and "bus cycle" in result.stderr and "latency timer" in result.stderr
    assert not any(torque.values())


def test_scan_reports_the_protocol_each_servo_speaks_and_reads_with_fast_sync_read():
    emu = _emulator()
    try:
        result = call_idse("hardware", "scan", "--port", emu.ports.bus, "--ids", "1-7", "--json")
    finally:
        emu.stop()
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    assert [(s["id"], s["protocol"], s["model"], s["firmware"]) for s in got["servos"]] == [
        (1, 2, "XM540-W270", 46), (2, 2, "XM540-W270", 46), *[(i, 2, "XM430-W350", 46) for i in range(3, 7)]]
    assert got["read"] == "Fast Sync Read" and got["bus_cycle"]["median_s"] >= got["bus_cycle"]["wire_bound_s"]


ATTEMPTS = 3
"""Runs of one probe or one interruption before a loaded machine's starving of the emulator (a PING unanswered, a
bus cycle measured too slow, the watchdog; never the interruption's doing) counts against the claim."""


def _probe_p2(tmp_path, sets) -> list:
    """Every instruction packet of a whole short run (a run a loaded machine starved into a stop is run again)."""
    for attempt in range(ATTEMPTS):
        emu = _emulator()
        packets = _log(emu)
        try:
            result = _run(emu, tmp_path / f"probe_{attempt}", sets=sets)
        finally:
            emu.stop()
        if result.returncode == 0:
            return packets
    raise AssertionError(f"the probe run did not complete in {ATTEMPTS} runs: {result.stderr}")


def _interrupted_once(tmp_path, sets, kind: str, target, nth: int, name: str) -> bool:
    """Interrupt a run at the ``nth`` packet whose (code, id, params) is ``target``; the claims checked, True, or
    False when the run stopped before it (torque off checked, or named unacknowledged by the run when a starved
    emulator never served the torque-off)."""
    emu = _emulator()
    fired, seen = [], [0]

    def hook(index, packet):
        if (packet.code, packet.id, bytes(packet.params)) != target or fired:
            return
        seen[0] += 1
        if seen[0] == nth:
            fired.append(index)
            os.kill(os.getpid(), getattr(signal, kind))
            time.sleep(0.005)

    emu.bus_server.request_hook = hook
    try:
        result = _run(emu, tmp_path / name, sets=sets)
        time.sleep(0.02)
        torque = _torque(emu)
    finally:
        emu.stop()
    on = sorted(sid for sid, t in torque.items() if t)
    if not fired:
        assert result.returncode in (1, 2), (name, result.returncode, result.stderr)  # stopped or refused before
        if on:  # a starved emulator that never answered the torque-off: the run must have said so
            summary = json.loads((tmp_path / name / "summary.json").read_text())
            assert set(on) <= set(summary["torque_off_unacknowledged"]), (name, on, summary, result.stderr)
        return False
    assert result.returncode == 130 and not on, (name, result.returncode, on, result.stderr)
    return True


@pytest.mark.parametrize("kind", ["SIGINT", "SIGTERM"])
def test_start_up_interrupted_at_its_mode_and_torque_packets_ends_with_torque_off(tmp_path, kind):
    """The arm session on Protocol 2.0: a probe run finds start-up's packets; then the run is interrupted at each
    Operating Mode write, each Goal Current write and each torque-on write (half of them by each signal). A packet
    is found again by its bytes and their occurrence, not its index: the stationary window before the loop (a fixed
    time, not a fixed number of reads) moves the packets after it."""
    sets = ["controller.scheme=computed_torque", "hardware.move_to_start_speed_deg_s=0"]
    packets = _probe_p2(tmp_path, sets)
    points = sorted({k for address in (OPERATING_MODE, GOAL_CURRENT) for k, c, _, v in _writes(packets, address)
                     if c == P.WRITE} | {k for k, c, _, v in _writes(packets, TORQUE_ENABLE) if c == P.WRITE and v})
    points = points[::2] if kind == "SIGTERM" else points[1::2]
    assert points
    keys = {k: (code, pid, params) for k, code, pid, params in packets}
    for n in points:
        nth = sum(1 for k, *rest in packets if k <= n and tuple(rest) == keys[n])
        if not any(_interrupted_once(tmp_path, sets, kind, keys[n], nth, f"run_{n}_{attempt}")
                   for attempt in range(ATTEMPTS)):
            raise AssertionError(f"packet {n}: every run stopped before it ({ATTEMPTS} runs)")


def test_the_both_simulation_of_an_x_series_arm_starts_its_servos_holding_where_the_hardware_rests():
    """``hold_sim_firmware`` on the X-series firmware model (``systems.servo_x.holding_state``): a joint resting two
    pulses (joint 1) and one pulse (joint 3) off its goal stays within half a pulse for 0.1 s, as a holding servo
    does; from a zero firmware state (and a profile restarting from the present position) it moves."""
    import numpy as np

    from tests.test_idse_mode import rest_then_move

    def moved(hold: bool) -> np.ndarray:
        return rest_then_move(hold, SCENARIO, GAINS)

    held = moved(True)
    assert np.all(held < 0.5), held
    assert moved(False)[0] > 1.0
