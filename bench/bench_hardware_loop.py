"""Benchmark: the hardware station's control loop against the emulator, six servos (spatial6) at 1 Mbps.

Run ``python bench/bench_hardware_loop.py [SECONDS] [--x-series] [--x-steps=MS,...]`` (``--x-series``: part 4 alone;
``--x-steps``: its periods, longest first). The emulator runs in its own process (as the arm would be its own hardware)
with the factory's timing: servo return delay 250 (500 us) and an FTDI USB adapter whose latency timer is 16 ms
(``emulator.usb_adapter``). This process starts the servos as ``idse hardware run --configure`` does
(``hardware_interface.startup_checks``: the adapter's timer set to 1 ms through the emulator's sysfs tree, the servos'
EEPROM configured, the bus cycle measured, the move to start's current budget) and runs the controller diagram and the
hardware station under a Simulator paced at real time, all in one arm session:

1. the 1 ms latency model, a 5 ms bus period (200 Hz), computed torque in torque mode: each period one SYNC_WRITE
   of six goal torques and one BULK_READ of six status blocks, with the current register (35 bytes per servo, the
   torque-mode register read back) and without it (``hardware.read_current=false``: 8 bytes, and 35 for the one
   servo whose torque mode the cycle reads back, in turn, ``read_timing.loop_read_requests``). Figures from
   timing.csv's wall-clock periods: loop rate and p99 period jitter (issue 12 item 7: at least 200 Hz, p99 under
   2 ms; real-time deadlines, so absolute), beside a no-I/O baseline of the same Simulator pacing;
2. the factory 16 ms adapter, on the bare pty (no sysfs to set it through): it must be refused before torque goes
   on, by the measured bus cycle (issue 19 item 2); the figure is 1 when it was refused and every servo's torque
   register then reads 0;
3. the highest bus rate the loop holds with six servos at 1 Mbps and 1 ms latency (without the current register):
   the period is shortened step by step while the loop holds it (mean rate within 2 % of the period's, no invalid
   cycle, no guard tripped); the figure is that period over the wire-plus-latency bound of one SYNC_WRITE and one
   BULK_READ (``hardware_interface.bus_cycle``: 135 bytes at 1 Mbps plus one 1 ms latency period, 2.35 ms, about
   425 Hz), target within 1.3x of the bound (issue 19);
4. the same on six X-series servos (Protocol 2.0: ``scenarios/params/xseries.yaml``, XM540-W270 and XM430-W350, the
   factory's timing, configured as ``--configure`` does), once reading with Sync Read (one status packet per servo)
   and once with Fast Sync Read (one combined status packet, X430/540 firmware 45+): the highest period held over
   the wire-plus-latency bound of one Sync Write of six goal currents and the loop's read (``hardware_interface.
   codec``: about 256 bytes with Sync Read, 222 with Fast Sync Read at 1 Mbps, plus one 1 ms latency period),
   target within 1.3x (issue 21). The periods step 0.25 ms apart (``--x-steps=MS,...`` for others), each from rest;
   each step prints the bus's median write-plus-read time and this process's CPU per cycle, whose sum the sequential
   loop cannot go below (docs/dynamixel.md, "The X-series loop against its bound").

A guard trip or a refusal where a run was expected is that figure's result (a FAIL with the reason), never a
traceback.
"""

import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from figures import Bench, at_least, at_most, below  # noqa: E402
from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder, LeafSystem  # noqa: E402

from hardware_interface.timing import period_jitter  # noqa: E402
from models.errors import IdseError  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SCENARIO = str(REPO / "scenarios" / "concurrent_spatial6.yaml")
PERIOD = 0.005
MOVE = ["hardware.move_to_start_speed_deg_s=30"]
"""The emulated arm folds under gravity before the run: the move to start lifts it back (not timed)."""
TOLERANT = ["hardware.watchdog_periods=5", "hardware.retries=2"]
"""The emulator shares this machine's two cores with the loop (and with other work): a reply it sends late now and
then is not the loop's doing, so the watchdog allows five silent cycles (as the tests' runs do). The wall-clock guard
keeps its defaults: a loop that falls behind is what the figures are about."""
RATE = at_least(0.99 / PERIOD, "Hz", "issue 12 item 7: at least 200 Hz (1 % for the mean of measured periods)")
JITTER = below(2.0, "ms", "issue 12 item 7: p99 period jitter under 2 ms")
REFUSED = at_least(1.0, "", "issue 19 item 2: a stock 16 ms adapter is refused before torque (1 = refused)")
BOUND = at_most(1.3, "x", "issue 19: the highest rate held within 1.3x of the wire-plus-latency bound")
X_BOUND = at_most(1.3, "x", "issue 21: six X-series servos, Sync Read and Fast Sync Read, within 1.3x of the "
                  "wire-plus-latency bound")
RATE_STEPS_MS = (4.0, 3.5, 3.2, 3.0, 2.8, 2.6, 2.45)
SETTLE_AFTER_TRIP_S = 4.0
"""s the unpowered arm takes to fold and come to rest (the emulated arm hangs from joint 2 within about 4 s), so the
next move to start begins from rest, not mid-fall (a move that starts mid-fall near joint 2's limit trips its joint
guard)."""
EMULATOR = """
import signal, sys, time
from diagrams.scenario import load_scenario
from emulator import Emulator
from models.configurations import load_parameters
s = load_scenario(sys.argv[1], sys.argv[2:])
emu = Emulator(s, load_parameters(s.config, s.params_file or None))  # the factory's timing: 250, a 16 ms adapter
ports = emu.start()
print(ports.bus, ports.usb, ports.sysfs_root, flush=True)
signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
try:
    while True:
        time.sleep(1)
finally:
    emu.stop()
"""


class Stopped(Exception):
    """The run ended before its loop was timed: a guard or fault tripped (the bench reports it as a FAIL)."""


class Tick(LeafSystem):
    """No I/O: records the wall-clock start of each periodic update."""

    def __init__(self, period: float) -> None:
        super().__init__()
        self.starts: list[float] = []
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)

    def _tick(self, context, state) -> None:
        self.starts.append(time.monotonic())


def baseline(seconds: float) -> dict:
    builder = DiagramBuilder()
    tick = builder.AddSystem(Tick(PERIOD))
    simulator = Simulator(builder.Build())
    simulator.set_target_realtime_rate(1.0)
    simulator.AdvanceTo(seconds)
    return period_jitter(np.diff(tick.starts), PERIOD)


XSERIES = [f"params_file={REPO / 'scenarios' / 'params' / 'xseries.yaml'}"]
"""The spatial arm on six X-series servos (Protocol 2.0)."""
X_RATE_STEPS_MS = (6.0, 5.5, 5.25, 5.0, 4.75, 4.5, 4.25, 4.0, 3.75, 3.5)
"""ms, part 4's periods, longest first: 0.25 ms apart where the loop's limit lies (about 4-5 ms)."""


def start_emulator(overrides=()) -> tuple[subprocess.Popen, str, str, str]:
    emu = subprocess.Popen([sys.executable, "-c", EMULATOR, SCENARIO, *overrides], stdout=subprocess.PIPE, text=True,
                           cwd=REPO)
    bus, usb, sysfs = emu.stdout.readline().split()
    time.sleep(SETTLE_AFTER_TRIP_S)  # the unpowered arm folds from its start pose: the first start-up finds it at rest
    return emu, bus, usb, sysfs


def scenario_for(period: float, seconds: float, read_current: bool, sysfs: str, extra=()):
    from diagrams.scenario import load_scenario

    return load_scenario(SCENARIO, [f"instrumentation.bus.period_s={period}", f"controller.period_s={period}",
                                    *MOVE, *TOLERANT, f"duration_s={seconds}", f"hardware.read_current={read_current}",
                                    f"hardware.sysfs_root={sysfs}", *extra])


def one_loop(bus, scenario, usb, configure: bool) -> dict:
    """Start-up (the run's checks), the move to start and the loop of ``scenario`` on ``bus`` (inside the caller's
    arm session); the loop's timing figures."""
    from diagrams.idse_mode import build_hardware_run, initialize_hardware_run
    from hardware_interface.bus_startup import return_delays_s, start_servos
    from hardware_interface.move_to_start import check_move, move_to_start
    from hardware_interface.startup_checks import StartupChecks
    from hardware_interface.timing import timing_log
    from idse.hardware_run import move_budget_or_refuse

    settings = scenario.hardware
    period = scenario.instrumentation.bus.period_s
    timing = timing_log(None)
    run = build_hardware_run(scenario, bus, None, settings=settings, timing=timing)
    layout = run.station.layout
    checks = StartupChecks(run.params, settings, period, configure, usb)

    def check(b):
        checks.move_budget = move_budget_or_refuse(run, check_move(b, run.params, layout, run.plan.q[0]))

    start_servos(bus, layout, run.controller.command_mode, run.controller.firmware_registers, run.plan.q[0],
                 move=check, checks=checks)
    run.station.bus_system.set_return_delays(return_delays_s(bus, layout))
    # The emulator answers late now and then while it lifts the folded arm (its physics and its serial thread
    # share one interpreter): a patient watchdog and wall clock for the move, which is not what is timed.
    patient = replace(settings, watchdog_periods=20, max_lag_s=10.0, max_overrun_periods=100.0)
    move = move_to_start(bus, run.params, layout, run.plan.q[0], patient, period,
                         run.params.base.air_supply_s, return_delay_s=run.station.bus_system.return_delay_s)
    if move.trip is not None:
        raise Stopped(f"move to start stopped by {move.trip.kind}: {move.trip.detail}")
    if run.controller.command_mode == "current":
        run.station.bus_system.enter_torque_mode_after_first_cycle(layout.ids)
    simulator = initialize_hardware_run(run, move.first)
    bus_cpu = [0.0]
    for name in ("sync_write_many", "bulk_read"):  # this process's CPU inside the bus client's calls, apart
        setattr(bus, name, _cpu_counted(getattr(bus, name), bus_cpu))
    cpu0 = time.process_time()
    try:
        simulator.AdvanceTo(scenario.end_time)
    finally:
        for name in ("sync_write_many", "bulk_read"):
            delattr(bus, name)
    cpu = time.process_time() - cpu0
    trip = run.station.bus_system.trip
    out = period_jitter(timing.column("period_s")[1:], period)
    for name in ("write_s", "read_s"):
        v = timing.column(name)
        v = v[np.isfinite(v)]
        out[f"{name[:-2]}_median_ms"] = 1000 * float(np.median(v)) if len(v) else float("nan")
        out[f"{name[:-2]}_p99_ms"] = 1000 * float(np.percentile(v, 99)) if len(v) else float("nan")
    out["invalid_cycles"] = int(np.sum(timing.column("valid") == 0))
    out["timeouts"] = int(np.sum(timing.column("timeouts")))
    out["cut_short"] = int(np.sum(timing.column("checksum_errors")))
    busy = timing.column("write_s") + timing.column("read_s")
    out["bus_median_ms"] = 1000 * float(np.median(busy[np.isfinite(busy)])) if np.isfinite(busy).any() else float("nan")
    out["cpu_per_cycle_ms"] = 1000 * cpu / max(len(timing), 1)
    out["loop_cpu_per_cycle_ms"] = 1000 * (cpu - bus_cpu[0]) / max(len(timing), 1)
    """ms, this process's CPU per cycle outside the bus client's write and read (the controller, the station)."""
    out["stopped_by"] = None if trip is None else f"{trip.kind}: {trip.detail}"
    out["startup"] = checks.as_dict()
    if trip is not None:  # torque is off (the trip did it): let the arm fold and settle before the next start-up
        bus.torque_off_all(layout.all_ids)
        time.sleep(SETTLE_AFTER_TRIP_S)
    return out


def _cpu_counted(call, total: list[float]):
    """``call``, adding the process CPU time it takes to ``total[0]``."""
    def counted(*args, **kwargs):
        c0 = time.process_time()
        try:
            return call(*args, **kwargs)
        finally:
            total[0] += time.process_time() - c0

    return counted


def report(title: str, hw: dict, base: dict, bench: Bench, label: str) -> None:
    print(title)
    if "rate_hz" not in hw:  # fewer than two cycles: stopped at once
        reason = f"the loop ran {hw.get('cycles', 0)} cycles" + (f", stopped by {hw['stopped_by']}"
                                                                 if hw["stopped_by"] else "")
        print(f"  {reason}")
        bench.unmeasured(f"loop rate, {label}", RATE, reason)
        bench.unmeasured(f"p99 period jitter, {label}", JITTER, reason)
        return
    cycle = hw["startup"]["bus_cycle"]
    print(f"  start-up         latency timer {hw['startup']['usb_latency']['ms']} ms, measured cycle "
          f"{cycle['median_s'] * 1000:.2f} ms median (wire and return delays {cycle['wire_bound_s'] * 1000:.2f} ms)")
    print(f"  loop rate        {hw['rate_hz']:8.1f} Hz   (no-I/O baseline {base['rate_hz']:.1f} Hz, "
          f"ratio {hw['rate_hz'] / base['rate_hz']:.3f})")
    print(f"  p99 jitter       {hw['jitter_p99_s'] * 1000:8.3f} ms   (baseline {base['jitter_p99_s'] * 1000:.3f} ms, "
          f"ratio {hw['jitter_p99_s'] / max(base['jitter_p99_s'], 1e-9):.2f})")
    print(f"  max jitter       {hw['jitter_max_s'] * 1000:8.3f} ms   (baseline {base['jitter_max_s'] * 1000:.3f} ms)")
    print(f"  SYNC_WRITE       {hw['write_median_ms']:8.3f} ms median, {hw['write_p99_ms']:.3f} ms p99")
    print(f"  BULK_READ        {hw['read_median_ms']:8.3f} ms median, {hw['read_p99_ms']:.3f} ms p99")
    print(f"  CPU per cycle    {hw['cpu_per_cycle_ms']:8.3f} ms   (this process: controller, station, bus client; "
          f"of a {PERIOD * 1000:.0f} ms period)")
    print(f"  invalid cycles   {hw['invalid_cycles']:8d} of {hw['cycles']}"
          + (f"; stopped by {hw['stopped_by']}" if hw["stopped_by"] else ""))
    if hw["stopped_by"] or "rate_hz" not in hw:
        reason = f"the loop was stopped by {hw['stopped_by']}"
        bench.unmeasured(f"loop rate, {label}", RATE, reason)
        bench.unmeasured(f"p99 period jitter, {label}", JITTER, reason)
        return
    bench.figure(f"loop rate, {label}", hw["rate_hz"], RATE)
    bench.figure(f"p99 period jitter, {label}", hw["jitter_p99_s"] * 1000, JITTER)


def holds(hw: dict, period: float) -> bool:
    return (hw["stopped_by"] is None and hw["invalid_cycles"] == 0 and hw.get("cycles", 0) > 10
            and hw.get("rate_hz", 0.0) >= 0.98 / period)


def session_figures(seconds: float, base: dict, bench: Bench) -> None:
    """Parts 1 and 3, in one arm session on one emulator (set up once: the timer, the EEPROM)."""
    from hardware_interface import bus_cycle
    from hardware_interface.dynamixel_bus import DynamixelBus
    from hardware_interface.session import ArmSession
    from hardware_interface.startup_checks import usb_latency_or_refuse

    head = f"hardware loop, spatial6 (6 servos, torque mode), 1 Mbps, 1 ms latency model, {seconds:.0f} s"
    emu, _, usb_port, sysfs = start_emulator()
    try:
        first = scenario_for(PERIOD, seconds, True, sysfs)
        usb = usb_latency_or_refuse(usb_port, first.hardware)  # 16 ms found, set to 1 ms as a run does
        print(f"USB adapter: latency timer found at {usb.found_ms} ms, {usb.action} to {usb.ms} ms")
        settings = first.hardware
        with DynamixelBus(usb_port, 1_000_000, timeout_s=settings.bus_timeout_s, retries=settings.retries) as bus:
            with ArmSession(bus, range(1, 7)):  # torque off on every servo however the bench ends
                for read_current, label, title in (
                        (True, "1 ms latency, with current register", "with the current register (default)"),
                        (False, "1 ms latency, without current register", "without it (hardware.read_current=false)")):
                    try:
                        hw = one_loop(bus, scenario_for(PERIOD, seconds, read_current, sysfs), usb, configure=True)
                    except (Stopped, IdseError) as e:  # a trip or a refusal: the result, not a traceback
                        print(f"{head}, BULK_READ {title}: {e}")
                        bench.unmeasured(f"loop rate, {label}", RATE, str(e))
                        bench.unmeasured(f"p99 period jitter, {label}", JITTER, str(e))
                        continue
                    report(f"{head}, BULK_READ {title}", hw, base, bench, label)
                held, reason = None, "no period held"
                for ms in RATE_STEPS_MS:
                    period = ms / 1000.0
                    try:
                        hw = one_loop(bus, scenario_for(period, 2.0, False, sysfs), usb, configure=False)
                    except (Stopped, IdseError) as e:
                        reason = f"{ms} ms: {e}"
                        print(f"  bus rate at {ms} ms: refused or stopped: {e}")
                        break
                    ok = holds(hw, period)
                    print(f"  bus rate at {ms:.2f} ms ({1 / period:.0f} Hz): loop {hw.get('rate_hz', 0.0):.1f} Hz, "
                          f"{hw['invalid_cycles']} invalid cycles, p99 jitter "
                          f"{hw.get('jitter_p99_s', float('nan')) * 1000:.2f} ms"
                          + (f", stopped by {hw['stopped_by']}" if hw["stopped_by"] else "")
                          + ("" if ok else ": not held"))
                    if not ok:
                        reason = f"{ms} ms not held"
                        break
                    held = period
        goals = list(range(1, 7))
        request = {sid: ["present_position", "present_speed", "present_load", "present_voltage",
                         "present_temperature"] for sid in goals}
        bound = bus_cycle.wire_plus_latency_bound_s(goals, request, 1e6, 0.0, 1.0)
        print(f"highest bus rate held: {'none' if held is None else f'{1 / held:.0f} Hz ({held * 1000:.2f} ms)'}, "
              f"against the wire-plus-latency bound {bound * 1000:.2f} ms ({1 / bound:.0f} Hz) of one SYNC_WRITE "
              f"and one BULK_READ of six 8-byte blocks at 1 Mbps with a 1 ms latency timer")
        if held is None:
            bench.unmeasured("highest period held / wire-plus-latency bound", BOUND, reason)
        else:
            bench.figure("highest period held / wire-plus-latency bound", held / bound, BOUND,
                         note=f"{1 / held:.0f} Hz held, bound {1 / bound:.0f} Hz; next step: {reason}")
    finally:
        emu.terminate()
        emu.wait()


def refused_figure(bench: Bench) -> None:
    """Part 2: the factory 16 ms adapter on the bare pty: refused before torque, every torque register 0."""
    from diagrams.idse_mode import build_hardware_run
    from hardware_interface.dynamixel_bus import DynamixelBus
    from hardware_interface.session import ArmSession
    from hardware_interface.timing import timing_log

    emu, bus_port, _, sysfs = start_emulator()
    try:
        scenario = scenario_for(PERIOD, 1.0, True, sysfs)
        settings = scenario.hardware
        refusal = None
        with DynamixelBus(bus_port, 1_000_000, timeout_s=settings.bus_timeout_s, retries=settings.retries) as bus:
            try:
                with ArmSession(bus, range(1, 7)):
                    run = build_hardware_run(scenario, bus, None, settings=settings, timing=timing_log(None))
                    one_loop(bus, scenario, None, configure=True)
            except (Stopped, IdseError) as e:
                refusal = str(e)
            with bus.patience(0.05, 2):
                torque = [bus.read(sid, "torque_enable") for sid in run.station.layout.all_ids]
    finally:
        emu.terminate()
        emu.wait()
    print(f"factory 16 ms adapter on the bare pty: {'refused: ' + refusal if refusal else 'NOT refused'}; torque "
          f"registers after: {torque}")
    ok = refusal is not None and "bus cycle" in refusal and not any(torque)
    bench.figure("factory 16 ms adapter refused before torque", 1.0 if ok else 0.0, REFUSED,
                 note=refusal or "it ran")


def x_series_bound_s(fast: bool) -> float:
    """s, one Sync Write of six 2-byte goal currents and the loop's read of six X-series servos (Sync Read or Fast
    Sync Read of addresses 124..146) at 1 Mbps, plus one 1 ms latency period (``hardware_interface.codec``)."""
    from hardware_interface.codec import codec_for
    from hardware_interface.read_timing import read_blocks
    from models.servo_tables import table_for

    codec = codec_for(2)
    ids = list(range(1, 7))
    tables = {sid: table_for(1120 if sid <= 2 else 1020) for sid in ids}
    write = len(codec.sync_write_packet(102, 2, {sid: bytes(2) for sid in ids}))
    instruction, status = codec.group_read(read_blocks({sid: tables[sid].loop_names(False) for sid in ids}, tables),
                                           fast)
    return codec.wire_time_s(write + len(instruction) + sum(status), 1e6) + 1e-3


def x_step(bus, ms: float, fast: bool, sysfs: str, usb, configure: bool) -> dict:
    """One period of part 4, then torque off and the arm left to settle: an X-series servo changes operating mode
    (current mode in the loop, position mode for the move to start) only with torque off, so a start-up right after
    a loop would let the arm fall mid-start-up; every step starts from rest instead, as a first run does."""
    bus.fast_ids = set()  # start-up decides it again from the setting
    try:
        return one_loop(bus, scenario_for(ms / 1000.0, 2.0, False, sysfs,
                                          [*XSERIES, f"hardware.fast_sync_read={fast}"]), usb, configure)
    finally:
        bus.torque_off_all(range(1, 7))
        time.sleep(SETTLE_AFTER_TRIP_S)


def x_series_figures(bench: Bench, steps_ms=X_RATE_STEPS_MS) -> None:
    """Part 4: six X-series servos, Sync Read and Fast Sync Read: the highest period the loop holds, and what one
    cycle costs beside the bound (the bus's write and read, this process's CPU)."""
    from hardware_interface.dynamixel_bus import DynamixelBus
    from hardware_interface.session import ArmSession
    from hardware_interface.startup_checks import usb_latency_or_refuse

    emu, _, usb_port, sysfs = start_emulator(XSERIES)
    try:
        first = scenario_for(PERIOD, 2.0, False, sysfs, XSERIES)
        usb = usb_latency_or_refuse(usb_port, first.hardware)
        settings = first.hardware
        with DynamixelBus(usb_port, 1_000_000, timeout_s=settings.bus_timeout_s, retries=settings.retries,
                          protocol=2) as bus:
            with ArmSession(bus, range(1, 7)):
                configure = True
                for fast, name in ((False, "Sync Read"), (True, "Fast Sync Read")):
                    bound = x_series_bound_s(fast)
                    held, last, reason = None, None, "no period held"
                    for ms in steps_ms:
                        period = ms / 1000.0
                        try:
                            hw = x_step(bus, ms, fast, sysfs, usb, configure)
                        except (Stopped, IdseError) as e:
                            reason = f"{ms} ms: {e}"
                            print(f"  X series, {name}, at {ms} ms: refused or stopped: {e}")
                            break
                        configure = False
                        ok = holds(hw, period)
                        print(f"  X series, {name}, bus rate at {ms:.2f} ms ({1 / period:.0f} Hz): loop "
                              f"{hw.get('rate_hz', 0.0):.1f} Hz, {hw['invalid_cycles']} invalid cycles "
                              f"({hw['timeouts']} timeouts, {hw['cut_short']} cut short); bus "
                              f"{hw['bus_median_ms']:.2f} ms median (read {hw.get('read_median_ms', float('nan')):.2f},"
                              f" p99 {hw.get('read_p99_ms', float('nan')):.2f}), CPU {hw['cpu_per_cycle_ms']:.2f} "
                              f"ms per cycle ({hw['loop_cpu_per_cycle_ms']:.2f} outside the bus client)"
                              + (f", stopped by {hw['stopped_by']}" if hw["stopped_by"] else "")
                              + ("" if ok else ": not held"))
                        last = hw
                        if not ok:
                            reason = f"{ms} ms not held"
                            break
                        held = period
                    print(f"X series ({name}): highest bus rate held "
                          f"{'none' if held is None else f'{1 / held:.0f} Hz ({held * 1000:.2f} ms)'}, against the "
                          f"wire-plus-latency bound {bound * 1000:.2f} ms ({1 / bound:.0f} Hz) of one Sync Write of "
                          f"six goal currents and the {name} of six 23-byte blocks at 1 Mbps, 1 ms latency")
                    if last is not None:
                        floor = last["bus_median_ms"] + last["loop_cpu_per_cycle_ms"]
                        print(f"  one cycle of the last step: the bus's write and read {last['bus_median_ms']:.2f} ms "
                              f"median + this process's CPU outside them {last['loop_cpu_per_cycle_ms']:.2f} ms = "
                              f"{floor:.2f} ms, {floor / (bound * 1000):.2f}x the bound (the loop is sequential; the "
                              "bound counts the wire and one latency period only)")
                    label = f"X series, {name}: highest period held / wire-plus-latency bound"
                    if held is None:
                        bench.unmeasured(label, X_BOUND, reason)
                    else:
                        bench.figure(label, held / bound, X_BOUND,
                                     note=f"{1 / held:.0f} Hz held, bound {1 / bound:.0f} Hz; next step: {reason}")
    finally:
        emu.terminate()
        emu.wait()


def main() -> int:
    import os

    numbers = [a for a in sys.argv[1:] if not a.startswith("--")]
    seconds = float(numbers[0]) if numbers else 5.0
    bench = Bench(__file__)
    print(f"machine load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    only_x = "--x-series" in sys.argv
    if not only_x:
        session_figures(seconds, baseline(seconds), bench)
        refused_figure(bench)
    steps = [a.split("=", 1)[1] for a in sys.argv[1:] if a.startswith("--x-steps=")]
    x_series_figures(bench, tuple(float(v) for v in steps[0].split(",")) if steps else X_RATE_STEPS_MS)
    return bench.finish()


if __name__ == "__main__":
    sys.exit(main())
