"""A scenario run on the arm's servos (or the emulator), alone or with the simulation beside it (IDSE mode).

Order of a run: open the camera (``--camera``) and its calibration, then the ports; plan, tune and build
(``diagrams.idse_mode``); start the servos (registers written and read back, the move to start checked against
the joint limits, or the start pose against ``start_tolerance_deg``, torque on: ``hardware_interface.bus_startup``);
the move to start (``hardware_interface.move_to_start``, its cycles in ``timing.csv`` only); start the camera's
tracker and advance the simulator at real time, writing ``log.csv`` and ``timing.csv`` row by row into the staging
folder; then, however the run ended, torque off (and signals ignored while it goes off), and write the remaining
outputs.

How it ended is the exit status: 0 done, 1 stopped by a guard or a fault (``faults.json`` says which), 130
interrupted (SIGINT or SIGTERM), 2 a user error before anything moved (one line, nothing written).
"""

import math
import signal
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from diagrams.scenario import Scenario
from idse.hardware_outputs import (
    EXIT_DONE,
    EXIT_INTERRUPTED,
    EXIT_STOPPED,
    _startup_fault,
    bus_summary,
    camera_summary,
    summarize_hardware,
    write_hardware_outputs,
)


class RunInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM during a hardware run."""

    def __init__(self, signame: str) -> None:
        super().__init__(signame)
        self.signame = signame


@dataclass
class Outcome:
    status: int = EXIT_DONE
    faults: list[dict] = field(default_factory=list)
    wall_s: float = 0.0
    torque_off_failed: list[int] = field(default_factory=list)
    torque_off_s_after_trip: float | None = None
    trip_monotonic_s: float | None = None
    """time.monotonic() (CLOCK_MONOTONIC, the same in every process of the machine) when a guard or fault tripped."""
    torque_off_monotonic_s: float | None = None
    """time.monotonic() when the torque-off packets had been sent (acknowledged or not)."""
    move: dict | None = None
    """The move to start (``MoveResult.as_dict``), or None without one."""


def _raise_interrupt(signum, frame):
    raise RunInterrupted(signal.Signals(signum).name)


def _release_port(bus) -> None:
    """An exception inside a transaction (e.g. a signal) can leave dynamixel-sdk's port marked busy, which would
    make the torque-off packets that follow return COMM_PORT_BUSY unsent: clear the flag and the input buffer."""
    port = getattr(bus, "port", None)
    if port is None:
        return
    try:
        port.is_using = False
        port.clearPort()
    except Exception:  # noqa: BLE001 - best effort before torque off
        pass


def advance(simulator, end_time: float, stream, min_wall_s: float = 2.0, chunk_s: float = 0.25):
    """Advance to ``end_time`` in chunks with a progress line (as a simulation run shows); stops early when a
    system ends the run (a guard or fault). Returns the last ``SimulatorStatus``."""
    from pydrake.systems.analysis import SimulatorStatus

    from idse.report.progress import progress_line

    wall0 = time.perf_counter()
    tty = bool(getattr(stream, "isatty", lambda: False)())
    shown = False
    status = None
    t = simulator.get_context().get_time()
    while t < end_time - 1e-12:
        status = simulator.AdvanceTo(min(t + chunk_s, end_time))
        t = simulator.get_context().get_time()
        wall = time.perf_counter() - wall0
        if tty or shown or wall > min_wall_s:
            stream.write("\r" + progress_line(t / end_time, t, end_time, t / wall if wall > 0 else math.inf))
            stream.flush()
            shown = True
        if status.reason() == SimulatorStatus.ReturnReason.kReachedTerminationCondition:
            break
    if shown:
        stream.write("\n")
        stream.flush()
    return status


def open_ports(port: str, baud: int, imu_port: str | None, settings):
    """The bus client and the IMU link (or None); a port that cannot be opened is a one-line IdseError."""
    from hardware_interface.dynamixel_bus import DynamixelBus

    bus = DynamixelBus(port, baud, timeout_s=settings.bus_timeout_s, retries=settings.retries)
    imu = None
    if imu_port:
        from hardware_interface.imu_link import ImuLink

        try:
            imu = ImuLink(imu_port, timeout_s=settings.bus_timeout_s)
        except BaseException:
            bus.close()
            raise
    return bus, imu


def run_hardware(run, bus, first, stage: Path, progress: bool, vision=None) -> tuple[Outcome, object]:
    """The move to start (``hardware.move_to_start_speed_deg_s`` > 0), then the built run from its last read (or
    from the start-up read ``first``); torque off however it ends. (outcome, rows)"""
    from diagrams.idse_mode import RowRecorder, hardware_columns, initialize_hardware_run
    from hardware_interface.errors import BusError
    from hardware_interface.timing import CsvRows

    outcome = Outcome()
    rows = CsvRows(stage / "log.csv", hardware_columns(list(run.plan.joint_names)))
    station = run.station
    old = {s: signal.signal(s, _raise_interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    wall0 = time.perf_counter()
    recorder = None
    move = None
    off = time.monotonic()
    try:
        settings = run.scenario.hardware
        if settings.move_to_start_speed_deg_s > 0:
            from hardware_interface.move_to_start import move_to_start

            move = move_to_start(bus, run.params, station.layout, run.plan.q[0], settings,
                                 run.scenario.instrumentation.bus.period_s, run.params.base.air_supply_s,
                                 station.bus_system.timing, station.bus_system.return_delay_s,
                                 station.imu_system.link, run.scenario.instrumentation.imu)
            outcome.move = move.as_dict()
            first = move.first
            station.bus_system.continue_from(move.bus_system)
            if move.imu_system is not None:
                station.imu_system.continue_from(move.imu_system, move.imu_system.final_context)
            if run.controller.command_mode == "current":
                station.bus_system.torque_mode_ids = list(station.layout.ids)
        if move is None or move.trip is None:
            simulator = initialize_hardware_run(run, first)
            recorder = RowRecorder(run, rows)
            simulator.set_monitor(recorder)
            if vision is not None:
                vision.start()
            advance(simulator, run.scenario.end_time, sys.stderr if progress else _Null())
    except RunInterrupted as e:
        outcome.status = EXIT_INTERRUPTED
        outcome.faults.append({"kind": "interrupted", "detail": f"{e.signame} received", "t": _now(run)})
    except BusError as e:  # a bus failure outside the guarded cycle (e.g. a write refused)
        outcome.status = EXIT_STOPPED
        outcome.faults.append({"kind": "bus_error", "detail": str(e), "t": _now(run)})
    except Exception as e:  # noqa: BLE001 - any failure: torque off, keep the log, say what happened
        outcome.status = EXIT_STOPPED
        outcome.faults.append({"kind": "exception", "detail": f"{type(e).__name__}: {e}", "t": _now(run),
                               "traceback": traceback.format_exc()})
    finally:
        for s in old:
            signal.signal(s, signal.SIG_IGN)  # nothing may cut the torque-off short
        try:
            _release_port(bus)
            outcome.torque_off_failed = bus.torque_off_all(station.layout.all_ids)
            off = time.monotonic()
            outcome.wall_s = time.perf_counter() - wall0
            if vision is not None:
                vision.close()
            if recorder is not None and run.simulator is not None:
                recorder.record(run.simulator.get_context())  # the last cycle (a terminating one is not monitored)
            rows.close()
        finally:
            for s, handler in old.items():
                signal.signal(s, handler)
    moved = () if move is None else tuple(s for s in (move.bus_system, move.imu_system) if s is not None)
    for system in (station.bus_system, station.imu_system, *moved):
        if system.trip is not None:
            if outcome.status != EXIT_INTERRUPTED:
                outcome.status = EXIT_STOPPED
            fault = system.trip.as_dict()
            if system in moved:  # on timing.csv's clock: negative, before the plan's start
                fault.update(phase="move_to_start", t=fault["t"] + move.bus_system.t_offset)
            outcome.faults.insert(0, fault)
    bus_system, imu_system = station.bus_system, station.imu_system
    outcome.torque_off_monotonic_s = off
    if bus_system.trip is not None:
        outcome.trip_monotonic_s, outcome.torque_off_monotonic_s = bus_system.trip_wall, bus_system.torque_off_wall
    elif imu_system.trip is not None:
        outcome.trip_monotonic_s = imu_system.trip_wall
        if imu_system.torque_off_wall is not None:
            outcome.torque_off_monotonic_s = imu_system.torque_off_wall
    elif move is not None and move.trip is not None:
        tripped = move.bus_system if move.bus_system.trip is not None else move.imu_system
        outcome.trip_monotonic_s = tripped.trip_wall
        outcome.torque_off_monotonic_s = move.bus_system.torque_off_wall
    if outcome.trip_monotonic_s is not None:
        outcome.torque_off_s_after_trip = outcome.torque_off_monotonic_s - outcome.trip_monotonic_s
    return outcome, rows


class _Null:
    def write(self, _text: str) -> None:
        pass

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def _now(run) -> float:
    return float(run.simulator.get_context().get_time()) if run.simulator is not None else 0.0


def camera_for(scenario: Scenario, camera: str | None = None, calibration: str | None = None):
    """The base tracker of ``camera`` (else ``hardware.camera``) with ``calibration`` (else
    ``hardware.camera_calibration``, else ``instrumentation.camera.calibration_file``), or None without a camera;
    a one-line IdseError when either cannot be used."""
    from hardware_interface.camera_system import open_camera
    from models.configurations import load_parameters

    spec = camera or scenario.hardware.camera
    if not spec:
        if calibration:
            from models.errors import IdseError

            raise IdseError("--calibration: given without a camera (--camera SOURCE)")
        return None
    calib = calibration or scenario.hardware.camera_calibration or scenario.instrumentation.camera.calibration_file
    params = load_parameters(scenario.config, scenario.params_file or None)
    return open_camera(spec, calib, params, scenario.instrumentation.camera)


def execute_hardware_run(scenario: Scenario, out, port: str, baud: int = 1_000_000, imu_port: str | None = None,
                         both: bool = False, progress: bool = True, camera: str | None = None,
                         calibration: str | None = None) -> tuple[int, dict, list[Path]]:
    """The whole run into ``out``; (exit status, summary, files written). ``camera``/``calibration`` override the
    scenario's ``hardware.camera``/``hardware.camera_calibration``."""
    from diagrams.idse_mode import build_hardware_run, hardware_log
    from hardware_interface.bus_startup import return_delay_s, start_servos
    from hardware_interface.errors import BusError
    from hardware_interface.timing import timing_log
    from models.fileio import check_output_dir, staged_output

    settings = scenario.hardware
    check_output_dir(out)
    vision = camera_for(scenario, camera, calibration)  # a bad source or calibration: before any port opens
    try:
        bus, imu = open_ports(port, baud, imu_port, settings)
    except BaseException:
        if vision is not None:
            vision.source.close()
        raise
    old_int = signal.getsignal(signal.SIGINT)
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)  # from here on SIGTERM also ends in torque off
    try:
        with staged_output(Path(out)) as stage:
            timing = timing_log(stage / "timing.csv")
            run = build_hardware_run(scenario, bus, imu, both=both, settings=settings, timing=timing,
                                     vision=vision)
            check = None
            if settings.move_to_start_speed_deg_s > 0:
                from hardware_interface.move_to_start import check_move

                def check(b, run=run):
                    check_move(b, run.params, run.station.layout, run.plan.q[0])
            try:
                first, registers = start_servos(bus, run.station.layout, run.controller.command_mode,
                                                run.controller.firmware_registers, run.plan.q[0],
                                                settings.start_tolerance_deg, move=check)
            except BusError as e:  # the bus failed before anything moved: a fault (exit 1), not a user error
                _release_port(bus)
                failed = bus.torque_off_all(run.station.layout.all_ids)
                return _startup_fault(run, e, failed, stage, Path(out))
            except BaseException:
                _release_port(bus)
                bus.torque_off_all(run.station.layout.all_ids)
                raise
            try:
                run.station.bus_system.return_delay_s = return_delay_s(bus, run.station.layout)
            except BusError as e:
                _release_port(bus)
                return _startup_fault(run, e, bus.torque_off_all(run.station.layout.all_ids), stage, Path(out))
            outcome, rows = run_hardware(run, bus, first, stage, progress, vision)
            # The servos are off and the rows on disk: write the rest to the end (a signal now would drop the
            # staged files), then the handlers come back in the finally below.
            for s in (signal.SIGINT, signal.SIGTERM):
                signal.signal(s, signal.SIG_IGN)
            timing.close()
            log = hardware_log(run, rows)
            summary = summarize_hardware(run, log, outcome, bus_summary(run, timing, bus, port, baud), registers)
            summary["move_to_start"] = outcome.move
            summary["camera"] = camera_summary(vision, log)
            write_hardware_outputs(run, log, summary, outcome, stage)
            files = sorted(p.name for p in stage.iterdir())
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
        bus.close()
        if imu is not None:
            imu.close()
        if vision is not None:
            vision.source.close()
    return outcome.status, summary, [Path(out) / f for f in files]
