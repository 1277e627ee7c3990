"""Faults and guards of ``idse hardware run`` against the emulator over real ptys.

(The corrupted-bytes and SIGTERM variants of the dropped-bytes and SIGINT tests carry the ``slow`` marker, to
keep the default suite short: ``pytest -m slow tests/test_hardware_faults.py`` runs them.)

Each fault is injected by the emulator mid-run (its own fault mechanism, at a time the watcher stamps); the
claims: the run ends with exit status 1 (130 for signals) naming what happened, torque goes off within three bus
periods of the fault (torque-enable registers watched on the emulated servos, CLOCK_MONOTONIC in both
processes), and the log holds every bus cycle up to the fault with no gap.
"""

import math
import signal
import time

import numpy as np
import pytest

from emulator.faults import parse_fault
from tests.emulated_arm import INTO_LOOP_S, PERIOD, Watch, emulator_for, finish, powered_ids, read_json, start_run

RUN_S = 2.0
"""s of the loop a fault run is given beyond the moment its fault is injected."""
WITHIN = 3 * PERIOD


def _log(out):
    from idse.report.logs import read_csv

    return read_csv(out / "log.csv")


def _assert_log_intact_up_to(out, trip_t: float) -> None:
    """One row per bus cycle from 0 to the cycle that tripped: times on the period grid, no gap."""
    log = _log(out)
    steps = np.diff(log.t)
    assert log.t[0] == 0.0 and np.allclose(steps, PERIOD, atol=1e-9), steps
    assert abs(log.t[-1] - trip_t) < PERIOD / 2, (log.t[-1], trip_t)
    assert np.all(np.isfinite(log["q_joint1"])) and np.all(np.isfinite(log["q_joint3"]))


def _cycles_after_onset(out, onset: float):
    """(timing rows of the cycles that started after the fault's onset up to the one that tripped, trip time)."""
    from idse.report.logs import read_csv

    faults = read_json(out / "faults.json")
    wall0 = read_json(out / "summary.json")["bus"]["first_cycle_monotonic_s"]
    timing = read_csv(out / "timing.csv")
    trip_t = faults["faults"][0]["t"]
    after = (timing["start_s"] + wall0 > onset) & (timing["t"] <= trip_t + 1e-9)
    return timing, after


def _assert_torque_off_within_three_periods(out, onset: float, watched_off: float | None,
                                            extra_cycles: int = 0) -> None:
    """At most three bus cycles start after the fault's onset up to the one that trips, and torque is seen off on the
    emulated servos before the next cycle would start (the loop's own periods). In wall-clock time, always: torque
    is seen off within three bus periods (plus ``extra_cycles`` of them) of the onset. ``_run_with_fault`` reruns
    a scenario whose loop the machine starved, so the run checked here kept its schedule."""
    faults = read_json(out / "faults.json")
    timing, after = _cycles_after_onset(out, onset)
    assert int(np.sum(after)) <= 3 + extra_cycles, (int(np.sum(after)), timing["t"][after])
    assert watched_off is not None and watched_off - faults["trip_monotonic_s"] <= PERIOD
    wall = watched_off - onset
    periods = timing["period_s"][after]
    periods = periods[np.isfinite(periods)]
    print(f"fault to torque off: {int(np.sum(after))} cycles, {1000 * wall:.1f} ms wall "
          f"(longest period {1000 * float(np.max(periods, initial=0.0)):.1f} ms)")
    assert wall <= (3 + extra_cycles) * PERIOD, (wall, periods)


def _inject_mid_run(emu, watch, action, after_s: float = INTO_LOOP_S) -> float:
    """Wait for torque on plus ``after_s`` (into the loop), apply ``action(emu)``; returns the monotonic time it
    took effect."""
    watch.wait_on()
    time.sleep(after_s)
    action(emu)
    return time.monotonic()


def _timed(spec: str):
    """An emulator timed fault (``emulator.faults``) due at the emulator's present time."""

    def act(e):
        fault = parse_fault(f"{spec}@{e.time:.4f}")
        e.timed.append(fault)

    return act


STARVED = 3 * PERIOD
"""A bus period this long before the trip means the machine starved the loop or the emulator (another process
hogging both cores), so the run did not test the fault path."""
ATTEMPTS = 4
"""Runs of a fault scenario before the test gives up on a machine that starves the loop in every one."""


ON_SCHEDULE = 1.2 * PERIOD
"""Longest bus period, from the fault's onset to the trip, of a run whose loop kept its schedule."""


def _unfit(out, onset: float | None, injected: float | None) -> str | None:
    """Why the run cannot check the claims (None when it can): it tripped before the fault was injected (a starved
    loop that the watchdog rightly called a fault), the watcher saw the fault more than a period after injecting it
    (the test process was starved), a bus period passed ``STARVED`` before the trip, or one passed ``ON_SCHEDULE``
    from the onset to the trip (the wall-clock claim's window). A run that did not trip is fit (its test fails on
    the exit status)."""
    faults_file = out / "faults.json"
    if not faults_file.exists() or onset is None:
        return None
    faults = read_json(faults_file)
    first = faults["faults"][0]
    trip = faults.get("trip_monotonic_s")
    if injected is not None and trip is not None and trip < injected:
        return f"tripped before the fault was injected ({first['kind']} at t = {first['t']:.2f} s: {first['detail']})"
    if injected is not None and onset - injected > PERIOD:
        return f"the watcher saw the fault {1000 * (onset - injected):.0f} ms after injecting it"
    timing = np.genfromtxt(out / "timing.csv", delimiter=",", names=True)
    # From the loop's second cycle: the first one's period spans the hand-over from the move to start.
    window = (timing["t"] > PERIOD / 2) & (timing["t"] <= first["t"] + PERIOD / 2)
    longest = float(np.max(np.nan_to_num(timing["period_s"][window]), initial=0.0))
    if longest > STARVED:
        return f"a bus period of {1000 * longest:.0f} ms before the trip"
    if not (out / "summary.json").exists():
        return None
    timing, after = _cycles_after_onset(out, onset)
    periods = timing["period_s"][after]
    periods = periods[np.isfinite(periods)]
    if np.any(periods > ON_SCHEDULE):
        return f"a bus period of {1000 * float(np.max(periods)):.1f} ms between the fault and the trip"
    return None


def _run_with_fault(tmp_path, action, mark, *args, overrides=(), faults=(), tolerant=True):
    """One fault scenario, rerun (up to ``ATTEMPTS`` runs) while the machine starves the loop, so that every claim,
    the wall-clock one included, is checked on a run that kept its schedule; fails, saying why, if none did."""
    reasons = []
    for attempt in range(1, ATTEMPTS + 1):
        result = _run_with_fault_once(tmp_path, action, mark, *args, overrides=overrides, faults=faults,
                                      tolerant=tolerant)
        reason = _unfit(tmp_path, result[2], result[3].injected)
        if reason is None:
            return result
        reasons.append(reason)
        print(f"attempt {attempt}: {reason}; rerunning")
        time.sleep(1.0 * attempt)  # let a burst of other work pass
    pytest.fail(f"the loop was starved in all {ATTEMPTS} runs of the scenario ({'; '.join(reasons)}): the machine is "
                "too loaded to check the fault path's timing (rerun this test alone)")


def _run_with_fault_once(tmp_path, action, mark, *args, overrides=(), faults=(), tolerant=True):
    emu = emulator_for(faults=faults)
    watch = Watch(emu, powered_ids(emu))
    if mark is not None:
        watch.when("fault", mark)
    try:
        proc = start_run(emu, tmp_path, *args, duration=RUN_S + 3.0, overrides=overrides, tolerant=tolerant)
        injected = _inject_mid_run(emu, watch, action) if action is not None else None
        code, out, err = finish(proc)
        time.sleep(0.01)
    finally:
        watch.stop()
        emu.stop()
    onset = watch.marks.get("fault", injected)
    watch.injected = injected
    return code, err, onset, watch, emu


@pytest.mark.parametrize("spec, kind, needle", [
    ("silent:3", "watchdog", "servo 3"),
    ("error:1:overload", "servo_error", "overload"),
])
def test_servo_fault_mid_run_turns_torque_off_within_three_bus_periods(tmp_path, spec, kind, needle):
    sid = int(spec.split(":")[1])

    def mark(e):
        s = e.bank.servos[sid]
        return s.silent or s.alarm

    code, err, onset, watch, emu = _run_with_fault(tmp_path, _timed(spec), mark, tolerant=False)
    assert code == 1, err
    faults = read_json(tmp_path / "faults.json")
    first = faults["faults"][0]
    assert first["kind"] == kind and needle in first["detail"], first
    _assert_torque_off_within_three_periods(tmp_path, onset, watch.off_at)
    _assert_log_intact_up_to(tmp_path, first["t"])
    summary = read_json(tmp_path / "summary.json")
    assert summary["status"] == "stopped" and summary["stopped_by"]["kind"] == kind


def test_a_servo_that_reboots_mid_run_in_torque_mode_stops_it_within_three_bus_periods(tmp_path):
    # Without the current register each cycle reads one servo's torque control mode (two servos: each every other
    # cycle); the rebooted servo comes back in position mode with torque off, which the loop must not run on.
    armed = []

    def act(e):  # mid-loop, torque on: armed, then the reboot
        armed.append(True)
        _timed("reboot:3")(e)

    def mark(e):  # the reboot has happened: its torque is off
        return bool(armed) and not e.bank.servos[3].get("torque_enable")

    sets = ["controller.scheme=computed_torque", "hardware.read_current=false"]
    code, err, onset, watch, emu = _run_with_fault(tmp_path, act, mark, overrides=sets, tolerant=False)
    assert code == 1, err
    first = read_json(tmp_path / "faults.json")["faults"][0]
    assert first["kind"] == "torque_mode" and "3" in first["detail"], first
    _assert_torque_off_within_three_periods(tmp_path, onset, watch.off_at)
    _assert_log_intact_up_to(tmp_path, first["t"])


@pytest.mark.parametrize("what", ["drop", pytest.param("corrupt", marks=pytest.mark.slow)])
def test_heavy_byte_loss_mid_run_trips_the_watchdog_within_three_bus_periods(tmp_path, what):
    def act(e):
        setattr(e.fault_state, what, 0.3)  # the emulator's byte fault, switched on mid-run

    code, err, onset, watch, emu = _run_with_fault(tmp_path, act, None, tolerant=False)
    assert code == 1, err
    faults = read_json(tmp_path / "faults.json")
    assert faults["faults"][0]["kind"] == "watchdog"
    _assert_torque_off_within_three_periods(tmp_path, onset, watch.off_at)
    summary = read_json(tmp_path / "summary.json")
    counted = summary["bus"]["timeouts"] + summary["bus"]["checksum_errors"]
    # Retried (at most hardware.retries = 1 per instruction, so fewer retries than failures) and counted.
    assert counted >= 2 and 1 <= summary["bus"]["retries"] < counted
    _assert_log_intact_up_to(tmp_path, faults["faults"][0]["t"])


def test_light_byte_loss_is_retried_counted_and_the_run_completes(tmp_path):
    emu = emulator_for(faults=["drop:0.0005"])
    try:
        code, out, err = finish(start_run(emu, tmp_path, duration=1.5))
        sent = emu.bus_server.replies
    finally:
        emu.stop()
    assert code == 0, err
    bus = read_json(tmp_path / "summary.json")["bus"]
    assert bus["retries"] >= 1 and bus["timeouts"] + bus["checksum_errors"] >= bus["retries"]
    assert sent > 0 and not (tmp_path / "faults.json").exists()


def test_port_vanishing_mid_run_ends_it_within_three_bus_periods(tmp_path):
    def mark(e):
        return e.closed_by_fault

    code, err, onset, watch, emu = _run_with_fault(tmp_path, _timed("close"), mark)
    assert code == 1, err
    faults = read_json(tmp_path / "faults.json")
    assert faults["faults"][0]["kind"] == "port_gone"
    # The servos cannot hear a torque-off over a vanished port: the run tried at once and says none was heard.
    _assert_torque_off_within_three_periods(tmp_path, onset, faults["torque_off_monotonic_s"])
    assert sorted(faults["torque_off_unacknowledged"]) == sorted(emu.bank.servos)
    _assert_log_intact_up_to(tmp_path, faults["faults"][0]["t"])


def test_imu_frames_lost_mid_run_trip_the_imu_watchdog(tmp_path):
    timeout = 3 / 100.0  # the default: three frame periods at the scenario's 100 Hz IMU rate

    def act(e):
        e.fault_state.imu_loss = 1.0

    code, err, onset, watch, emu = _run_with_fault(tmp_path, act, None)
    assert code == 1, err
    faults = read_json(tmp_path / "faults.json")
    assert faults["faults"][0]["kind"] == "imu_watchdog"
    # Silence is noticed after the IMU timeout; torque is then off within three bus periods (at once, in the cycle
    # that notices it).
    _assert_torque_off_within_three_periods(tmp_path, onset, watch.off_at, extra_cycles=round(timeout / PERIOD))
    _assert_log_intact_up_to(tmp_path, faults["faults"][0]["t"])


def test_lossy_imu_link_counts_dropped_frames_and_keeps_running(tmp_path):
    emu = emulator_for(faults=["imu-loss:0.2"])
    try:
        # A link that loses a fifth of its frames needs a longer IMU watchdog than the default three periods.
        code, out, err = finish(start_run(emu, tmp_path, duration=1.5, overrides=["hardware.imu_timeout_periods=12"]))
    finally:
        emu.stop()
    assert code == 0, err
    imu = read_json(tmp_path / "summary.json")["imu"]
    received = imu["imu_base_frames"] + imu["imu_ee_frames"]
    share = imu["dropped"] / (imu["dropped"] + received)
    assert 0.1 < share < 0.3, imu  # binomial, p = 0.2 over several hundred frames


@pytest.mark.parametrize("sig", [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)])
def test_signal_mid_run_leaves_torque_off_and_exits_130(tmp_path, sig):
    emu = emulator_for()
    ids = powered_ids(emu)
    watch = Watch(emu, ids)
    try:
        proc = start_run(emu, tmp_path, duration=RUN_S + 3.0)
        watch.wait_on()
        time.sleep(INTO_LOOP_S + 0.5)  # a second into the loop
        proc.send_signal(sig)
        sent = time.monotonic()
        code, out, err = finish(proc)
    finally:
        watch.stop()
        emu.stop()
    assert code == 130, err
    assert watch.off_at is not None and watch.off_at - sent <= WITHIN
    assert all(emu.bank.servos[i].get("torque_enable") == 0 for i in ids)
    faults = read_json(tmp_path / "faults.json")
    assert faults["faults"][0]["kind"] == "interrupted" and sig.name in faults["faults"][0]["detail"]
    log = _log(tmp_path)
    assert len(log) > 40 and np.allclose(np.diff(log.t), PERIOD, atol=1e-9)


def test_joint_limit_guard_stops_before_the_guarded_range_is_left(tmp_path):
    # joint3 climbs from 45 deg past 50 deg within 3 s; a 100 deg margin on its 150 deg limit guards 50 deg.
    from models.configurations import load_parameters

    upper = math.degrees(load_parameters("case_study").joints["joint3"].upper_limit) - 100.0
    emu = emulator_for()
    try:
        code, out, err = finish(start_run(emu, tmp_path, duration=4.0, overrides=["hardware.joint_margin_deg=100"]))
    finally:
        emu.stop()
    assert code == 1, err
    first = read_json(tmp_path / "faults.json")["faults"][0]
    assert first["kind"] == "joint_limit" and "joint3" in first["detail"]
    q3 = np.degrees(_log(tmp_path)["q_joint3"])
    assert q3.max() < upper and q3.max() > 46.0  # it moved, and stopped short of the guarded angle


def test_current_guard_stops_the_run_when_a_current_passes_its_share_of_stall(tmp_path):
    fraction = 0.05
    emu = emulator_for()
    try:
        code, _, err = finish(start_run(emu, tmp_path, duration=3.0,
                                        overrides=[f"hardware.current_limit_fraction={fraction}",
                                                   "hardware.current_limit_periods=2",
                                                   # the line in 6 s, not 15: currents well above 5 % of stall
                                                   "trajectory.duration_s=6"]))
    finally:
        emu.stop()
    assert code == 1, err
    first = read_json(tmp_path / "faults.json")["faults"][0]
    assert first["kind"] == "current_limit"
    log = _log(tmp_path)
    stall = {"joint1": 5.2, "joint3": 4.1}  # MX-106T, MX-64T at 12 V (e-manual)
    assert len(log) > 5
    # Two cycles in a row above the limit (hardware.current_limit_periods), on one joint, end the log.
    # The guard counts the cycles whose status arrived; a cycle without one logs the held values and counts nothing.
    timing = np.genfromtxt(tmp_path / "timing.csv", delimiter=",", names=True)
    valid = {round(t / PERIOD) for t, ok in zip(timing["t"], timing["valid"]) if ok and t >= 0}
    read = np.array([round(t / PERIOD) in valid for t in log.t])
    over = {j: np.abs(log[f"current_{j}"])[read] > fraction * i_stall for j, i_stall in stall.items()}
    assert any(np.all(o[-2:]) for o in over.values())
    for o in over.values():
        runs = np.convolve(o[:-1].astype(int), np.ones(2, dtype=int), mode="valid")
        assert np.all(runs < 2)  # never two in a row before the last row


def test_air_supply_guard_stops_the_run_its_reserve_before_the_tank_runs_out(tmp_path):
    emu = emulator_for()
    try:
        code, _, err = finish(start_run(emu, tmp_path, duration=3.0, overrides=["hardware.air_supply_reserve_s=119"]))
    finally:
        emu.stop()
    assert code == 1, err
    first = read_json(tmp_path / "faults.json")["faults"][0]
    assert first["kind"] == "air_supply" and abs(first["t"] - 1.0) < PERIOD / 2  # 120 s tank - 119 s reserve
    _assert_log_intact_up_to(tmp_path, first["t"])


def test_a_killed_run_keeps_its_rows_on_disk(tmp_path):
    # SIGKILL cannot be caught: nothing is cleaned up, and the rows written so far must already be on disk.
    from idse.report.logs import read_csv

    emu = emulator_for()
    watch = Watch(emu, powered_ids(emu))
    try:
        proc = start_run(emu, tmp_path / "run", duration=RUN_S + 3.0)
        watch.wait_on()
        time.sleep(INTO_LOOP_S + 0.5)  # a second into the loop
        proc.send_signal(signal.SIGKILL)
        finish(proc)
    finally:
        watch.stop()
        emu.stop()
    # The staging folder (models.fileio.staged_output) holds them, beside or inside the output folder.
    (stage,) = [p for p in tmp_path.rglob("*staging*") if p.is_dir()]
    log = read_csv(stage / "log.csv")
    timing = read_csv(stage / "timing.csv")
    assert len(log) >= 50 and np.allclose(np.diff(log.t), PERIOD, atol=1e-9)  # about 1 s of 10 ms rows
    assert len(timing) >= len(log) - 1
