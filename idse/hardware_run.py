"""A scenario run on the arm's servos (or the emulator), alone or with the simulation beside it (IDSE mode).

Order of a run: open the ports; plan, tune and build (``diagrams.idse_mode``); start the servos (registers
written and read back, start pose checked, torque on: ``hardware_interface.bus_startup``); advance the
simulator at real time, writing ``log.csv`` and ``timing.csv`` row by row into the staging folder; then, however
the run ended, torque off (and signals ignored while it goes off), and write the remaining outputs.

How it ended is the exit status: 0 done, 1 stopped by a guard or a fault (``faults.json`` says which), 130
interrupted (SIGINT or SIGTERM), 2 a user error before anything moved (one line, nothing written).
"""

import json
import math
import signal
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from diagrams.scenario import Scenario, scenario_yaml

EXIT_DONE, EXIT_STOPPED, EXIT_INTERRUPTED = 0, 1, 130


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


def run_hardware(run, bus, first, stage: Path, progress: bool) -> tuple[Outcome, object]:
    """Advance the built run from the start-up read ``first``; torque off however it ends. (outcome, rows)"""
    from diagrams.idse_mode import RowRecorder, hardware_columns, initialize_hardware_run
    from hardware_interface.errors import BusError
    from hardware_interface.timing import CsvRows

    outcome = Outcome()
    rows = CsvRows(stage / "log.csv", hardware_columns(list(run.plan.joint_names)))
    station = run.station
    old = {s: signal.signal(s, _raise_interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    wall0 = time.perf_counter()
    recorder = None
    off = time.monotonic()
    try:
        simulator = initialize_hardware_run(run, first)
        recorder = RowRecorder(run, rows)
        simulator.set_monitor(recorder)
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
            if recorder is not None and run.simulator is not None:
                recorder.record(run.simulator.get_context())  # the last cycle (a terminating one is not monitored)
            rows.close()
        finally:
            for s, handler in old.items():
                signal.signal(s, handler)
    for system in (station.bus_system, station.imu_system):
        if system.trip is not None:
            if outcome.status != EXIT_INTERRUPTED:
                outcome.status = EXIT_STOPPED
            outcome.faults.insert(0, system.trip.as_dict())
    bus_system, imu_system = station.bus_system, station.imu_system
    outcome.torque_off_monotonic_s = off
    if bus_system.trip is not None:
        outcome.trip_monotonic_s, outcome.torque_off_monotonic_s = bus_system.trip_wall, bus_system.torque_off_wall
    elif imu_system.trip is not None:
        outcome.trip_monotonic_s = imu_system.trip_wall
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


def bus_summary(run, timing, bus, port: str, baud: int) -> dict:
    from hardware_interface.timing import period_jitter

    period = run.scenario.instrumentation.bus.period_s
    stats = bus.stats
    out = {"port": port, "baud": baud, "period_s": period,
           "retries": stats.retries, "timeouts": stats.timeouts, "checksum_errors": stats.checksum_errors,
           "servo_errors": stats.servo_errors,
           "cycles": len(timing), "invalid_cycles": int(np.sum(timing.column("valid") == 0)) if len(timing) else 0,
           "first_cycle_monotonic_s": run.station.bus_system.first_cycle_monotonic}
    if len(timing) > 1:
        out.update(period_jitter(timing.column("period_s"), period))
        for name in ("write_s", "read_s"):
            values = timing.column(name)
            values = values[np.isfinite(values)]
            if len(values):
                out[f"{name[:-2]}_median_s"] = float(np.median(values))
                out[f"{name[:-2]}_p99_s"] = float(np.percentile(values, 99))
    return out


def summarize_hardware(run, log, outcome: Outcome, bus_info: dict, registers: dict) -> dict:
    from idse.report.logs import summary_metrics

    joints = list(run.plan.joint_names)
    hw = {k: v for k, v in summary_metrics(log).items() if "joint_tracking" in k or k == "duration_s"}
    summary = {
        "mode": run.mode,
        "scenario": run.scenario.name, "config": run.scenario.config, "scheme": run.scenario.controller.scheme,
        "joints": joints,
        "status": {EXIT_DONE: "done", EXIT_STOPPED: "stopped", EXIT_INTERRUPTED: "interrupted"}[outcome.status],
        "exit_status": outcome.status,
        "stopped_by": outcome.faults[0] if outcome.faults else None,
        "planned_end_s": run.scenario.end_time,
        "wall_time_s": outcome.wall_s,
        "realtime_factor": (hw.get("duration_s", 0.0) / outcome.wall_s) if outcome.wall_s > 0 else None,
        "bus": bus_info,
        "imu": run.station.imu_system.status(run.station.imu_system.GetMyContextFromRoot(run.simulator.get_context()))
        if run.simulator is not None else {},
        "servo_registers": registers,
        "gains": run.gains,
        "torque_off_unacknowledged": outcome.torque_off_failed,
        **hw,
    }
    if run.sim is not None and len(log):
        diff = {}
        for j in joints:
            e = np.degrees(log[f"q_{j}"] - log[f"sim_q_{j}"])
            diff[f"joint_rms_difference_deg_{j}"] = float(np.sqrt(np.mean(e**2)))
        sim_err = [np.degrees(log[f"sim_q_{j}"] - log[f"q_ref_{j}"]) for j in joints]
        summary["simulation"] = {
            "joint_tracking_error_rms_deg": float(np.sqrt(np.mean(np.concatenate(sim_err) ** 2))),
            **diff,
        }
    return summary


def write_hardware_outputs(run, log, summary: dict, outcome: Outcome, stage: Path) -> None:
    """Everything but the row files into the staging folder (summary.json last, by ``staged_output``)."""
    from idse.report.logs import write_csv, write_mat
    from idse.report.plots import write_case_study_plots
    from models.arm_sdf import arm_sdf
    from models.fileio import atomic_write_text
    from models.plant import make_plant

    write_csv(log, stage / "log.csv")  # the full log (with sim_ columns) replaces the row-by-row one
    write_mat(log, stage / "log.mat")
    atomic_write_text(stage / "scenario.yaml", scenario_yaml(run.scenario))
    atomic_write_text(stage / "model.sdf", arm_sdf(run.params))
    handles = make_plant(run.params)
    outputs = run.scenario.outputs
    if outputs.plots and len(log):
        from idse.report.logs import RunLog

        measured = {k: v for k, v in log.columns.items() if k == "t" or not np.all(np.isnan(v))}
        plot_log = RunLog(measured, log.joint_names, log.metadata)
        q0 = handles.positions(run.plan.base[0], run.plan.q[0])
        write_case_study_plots(plot_log, handles, q0, stage, params=run.params)
        if run.sim is not None:
            from idse.hardware_plots import write_hardware_vs_sim

            write_hardware_vs_sim(log, stage / "hardware_vs_simulation.png")
    if outputs.replay and len(log) > 1:
        summary["replay_base"] = write_measured_replay(run, log, handles, stage)
    if outputs.diagram_svg:
        from idse.run import write_block_diagram

        write_block_diagram(run, stage, summary)
    if run.tuning is not None:
        atomic_write_text(stage / "tuning.json", json.dumps(run.tuning.as_dict(), indent=2, default=float))
    if outcome.faults:
        atomic_write_text(stage / "faults.json", json.dumps({
            "exit_status": outcome.status, "faults": outcome.faults,
            "torque_off_unacknowledged": outcome.torque_off_failed, "bus": summary["bus"],
            "trip_monotonic_s": outcome.trip_monotonic_s, "torque_off_monotonic_s": outcome.torque_off_monotonic_s,
            "torque_off_s_after_trip": outcome.torque_off_s_after_trip,
            "last_row_t": float(log.t[-1]) if len(log) else None}, indent=2, default=float))
    atomic_write_text(stage / "summary.json", json.dumps(summary, indent=2, default=float))


def write_measured_replay(run, log, handles, stage: Path) -> str:
    """replay.html of the measured joints; the base pose is the measured one where the camera gives it, else the
    simulated one (IDSE mode), else the plan's. Returns which base pose was used."""
    from idse.report.replay import write_replay_from_states
    from idse.run import make_meshcat

    t = log.t
    joints = np.column_stack([log[f"q_{j}"] for j in log.joint_names])
    base = np.column_stack([log["base_x"], log["base_y"], log["base_yaw"]])
    source = "measured"
    if np.any(np.isnan(base)):
        if run.sim is not None:
            base = np.column_stack([log["sim_base_x"], log["sim_base_y"], log["sim_base_yaw"]])
            source = "simulated"
        else:
            traj = run.plan.base_trajectory()
            base = np.array([traj.value(min(tk, traj.end_time())).ravel()[:3] for tk in t])
            source = "planned"
    q = np.column_stack([handles.positions(base[k], joints[k]) for k in range(len(t))])
    write_replay_from_states(run.params, t, q, make_meshcat(live=False), stage / "replay.html")
    return source


def _startup_fault(run, error, failed: list[int], stage: Path, out: Path) -> tuple[int, dict, list[Path]]:
    """A bus failure during start-up: summary.json and faults.json say so, no log (nothing ran)."""
    from models.fileio import atomic_write_text

    fault = {"kind": "startup", "detail": str(error), "t": 0.0}
    summary = {"mode": run.mode, "scenario": run.scenario.name, "config": run.scenario.config,
               "scheme": run.scenario.controller.scheme, "joints": list(run.plan.joint_names), "status": "stopped",
               "exit_status": EXIT_STOPPED, "stopped_by": fault, "bus": {}, "torque_off_unacknowledged": failed}
    atomic_write_text(stage / "scenario.yaml", scenario_yaml(run.scenario))
    atomic_write_text(stage / "faults.json", json.dumps({"exit_status": EXIT_STOPPED, "faults": [fault],
                                                         "torque_off_unacknowledged": failed}, indent=2))
    atomic_write_text(stage / "summary.json", json.dumps(summary, indent=2, default=float))
    return EXIT_STOPPED, summary, [out / name for name in ("faults.json", "scenario.yaml", "summary.json")]


def execute_hardware_run(scenario: Scenario, out, port: str, baud: int = 1_000_000, imu_port: str | None = None,
                         both: bool = False, progress: bool = True) -> tuple[int, dict, list[Path]]:
    """The whole run into ``out``; (exit status, summary, files written)."""
    from diagrams.idse_mode import build_hardware_run, hardware_log
    from hardware_interface.bus_startup import start_servos
    from hardware_interface.errors import BusError
    from hardware_interface.timing import timing_log
    from models.fileio import check_output_dir, staged_output

    settings = scenario.hardware
    check_output_dir(out)
    bus, imu = open_ports(port, baud, imu_port, settings)
    old_int = signal.getsignal(signal.SIGINT)
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)  # from here on SIGTERM also ends in torque off
    try:
        with staged_output(Path(out)) as stage:
            timing = timing_log(stage / "timing.csv")
            run = build_hardware_run(scenario, bus, imu, both=both, settings=settings, timing=timing)
            try:
                first, registers = start_servos(bus, run.station.layout, run.controller.command_mode,
                                                run.controller.firmware_registers, run.plan.q[0],
                                                settings.start_tolerance_deg)
            except BusError as e:  # the bus failed before anything moved: a fault (exit 1), not a user error
                _release_port(bus)
                failed = bus.torque_off_all(run.station.layout.all_ids)
                return _startup_fault(run, e, failed, stage, Path(out))
            except BaseException:
                _release_port(bus)
                bus.torque_off_all(run.station.layout.all_ids)
                raise
            outcome, rows = run_hardware(run, bus, first, stage, progress)
            # The servos are off and the rows on disk: write the rest to the end (a signal now would drop the
            # staged files), then the handlers come back in the finally below.
            for s in (signal.SIGINT, signal.SIGTERM):
                signal.signal(s, signal.SIG_IGN)
            timing.close()
            log = hardware_log(run, rows)
            summary = summarize_hardware(run, log, outcome, bus_summary(run, timing, bus, port, baud), registers)
            write_hardware_outputs(run, log, summary, outcome, stage)
            files = sorted(p.name for p in stage.iterdir())
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
        bus.close()
        if imu is not None:
            imu.close()
    return outcome.status, summary, [Path(out) / f for f in files]
