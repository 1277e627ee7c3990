"""Run folders read back for identification: the resolved scenario, the log with its commands, the start state.

A run folder is a simulation's (``idse simulate``: ``q_*`` and ``base_*`` are the plant's ground truth) or a run on
hardware or the emulator (``idse hardware run``: ``q_*`` are encoder readings, ``base_*`` the camera's pose where
it saw the marks, NaN elsewhere; with ``--both`` the simulation's series are the ``sim_`` columns, not used here).
Either way ``cmd_<joint>`` holds the command the station received each bus cycle (SI: rad, V or A), which is what
makes a replay through the model possible.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from diagrams.scenario import Scenario
from models.errors import IdseError
from models.parameters import ArmParameters
from models.runlog import RunLog

COMMAND_MODES = {"firmware_pid": "position", "digital_pid": "voltage", "computed_torque": "current"}
"""The command mode of each built-in scheme (``arm.command`` in rad, V or A)."""


@dataclass
class RunData:
    """One run as identification uses it."""

    name: str
    path: str | None
    scenario: Scenario
    params: ArmParameters
    """The arm the run's controller used (its configuration and parameter file): the nominal model."""
    log: RunLog
    summary: dict
    kind: str
    """``simulation`` (ground-truth columns) or ``hardware`` (measured columns; emulator runs included)."""
    joints: list[str]
    command_mode: str
    firmware_registers: np.ndarray | None
    """(n, 3) P, I, D registers of the servos in position mode, as the run reports them."""
    sample_offsets_s: dict = field(default_factory=dict)
    """Hardware: s after each row's time at which each joint was measured (0 where the run did not log it)."""
    t: np.ndarray = field(repr=False, default=None)
    commands: np.ndarray = field(repr=False, default=None)
    """(rows, n) the command each row's bus cycle sent."""

    @property
    def configuration(self) -> tuple:
        """What must agree between runs fitted together: the named configuration and the active joints."""
        return (self.scenario.config, tuple(self.joints))

    def start_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(base pose, joint angles, joint rates) at the first row: logged where the log has them, else the
        scenario's start (a hardware run without a base measurement)."""
        log = self.log
        q0 = np.array([log[f"q_{j}"][0] for j in self.joints])
        qd0 = np.array([log[f"qd_{j}"][0] if log.has(f"qd_{j}") else 0.0 for j in self.joints])
        base = np.array(self.scenario.trajectory.start_base, dtype=float)
        for k, axis in enumerate(("x", "y", "yaw")):
            for name in (f"est_base_{axis}", f"base_{axis}"):
                if log.has(name) and math.isfinite(log[name][0]):
                    base[k] = log[name][0]
                    break
        return base, q0, np.nan_to_num(qd0)


def command_mode_of(scenario: Scenario, n: int) -> str:
    """What ``arm.command`` meant in the run: a built-in scheme's mode, or a user scheme's own (plugin loaded)."""
    scheme = scenario.controller.scheme
    if scheme in COMMAND_MODES:
        return COMMAND_MODES[scheme]
    from diagrams.controller import user_scheme_settings
    from systems.controllers import make_controller

    return make_controller(scheme, **user_scheme_settings(scenario, n)).command_mode


def firmware_registers_of(summary: dict, joints: list[str]) -> np.ndarray | None:
    """(n, 3) P, I, D registers from a simulation's ``firmware_registers`` or a hardware run's ``servo_registers``."""
    sim = summary.get("firmware_registers")
    if isinstance(sim, dict) and all(j in sim for j in joints):
        return np.array([[sim[j]["P"], sim[j]["I"], sim[j]["D"]] for j in joints], dtype=int)
    hw = summary.get("servo_registers")
    if isinstance(hw, dict) and all(j in hw and "p_gain" in hw[j] for j in joints):
        return np.array([[hw[j]["p_gain"], hw[j]["i_gain"], hw[j]["d_gain"]] for j in joints], dtype=int)
    return None


def read_run(path: str | Path, params_file: str | None = None) -> RunData:
    """A run folder for identification; a folder that cannot be replayed is a one-line IdseError naming why.

    ``params_file``: the nominal model to replay with instead of the run's own parameter file."""
    from diagrams.scenario import load_scenario
    from idse.analysis.metrics import read_run_folder
    from models.configurations import load_parameters
    from models.parameters import servoed_joints

    p = Path(path)
    folder = read_run_folder(p)
    if not (p / "scenario.yaml").is_file():
        raise IdseError(f"{p}: no scenario.yaml: a replay needs the run's scenario (instrumentation, start state)")
    scenario = load_scenario(p / "scenario.yaml")
    params = load_parameters(scenario.config, params_file or scenario.params_file or None)
    log = folder.log
    mode = folder.mode
    kind = "simulation" if mode == "simulation" else "hardware"
    joints = list(log.joint_names)
    if not joints:
        raise IdseError(f"{p}: the log names no joint (no q_<joint> columns)")
    missing = [f"cmd_{j}" for j in joints if not log.has(f"cmd_{j}")]
    if missing:
        raise IdseError(f"{p}: no command columns ({', '.join(missing)}): the run was logged without the commands "
                        "its stations received, so it cannot be replayed (run it again with this version)")
    if len(log) < 3:
        raise IdseError(f"{p}: the log has {len(log)} rows; a replay needs at least 3")
    commands = np.column_stack([log[f"cmd_{j}"] for j in joints])
    if not np.all(np.isfinite(commands)):
        row = int(np.argwhere(~np.isfinite(commands))[0][0])
        raise IdseError(f"{p}: cmd_* is not finite at row {row} (t = {log.t[row]:.3f} s): a bus cycle without a "
                        "command cannot be replayed")
    bus = scenario.instrumentation.bus.period_s
    dt = np.diff(log.t)
    if scenario.instrumentation.enabled and (np.any(dt <= 0) or abs(float(np.median(dt)) - bus) > 1e-6 * max(bus, 1)):
        raise IdseError(f"{p}: the log's rows are {float(np.median(dt)):g} s apart but the bus period is {bus:g} s: "
                        "a replay needs the command of every bus cycle (outputs.log_period_s equal to "
                        "instrumentation.bus.period_s)")
    for j in joints:
        if not np.isfinite(log[f"q_{j}"][0]):
            raise IdseError(f"{p}: q_{j} is not finite in the first row: the start state is unknown")
    command_mode = command_mode_of(scenario, len(joints))
    servoed = list(servoed_joints(params, joints))  # the others' commands are torques: no firmware to replay
    registers = firmware_registers_of(folder.summary, servoed) if command_mode == "position" else None
    if command_mode == "position" and registers is None:
        raise IdseError(f"{p}: summary.json gives no firmware registers (firmware_registers or servo_registers) of "
                        f"{', '.join(servoed)}: the servos' PID cannot be replayed")
    offsets = (folder.summary.get("simulation") or {}).get("sample_offsets_s") or {} if kind == "hardware" else {}
    return RunData(name=p.name or str(p), path=str(p), scenario=scenario, params=params, log=log,
                   summary=folder.summary, kind=kind, joints=joints, command_mode=command_mode,
                   firmware_registers=registers, t=log.t.copy(), commands=commands,
                   sample_offsets_s={j: float(v) for j, v in dict(offsets).items() if j in joints})


def read_runs(paths: list[str], params_file: str | None = None, what: str = "RUN") -> list[RunData]:
    """Several runs that are fitted together: one configuration (named configuration and active joints) and,
    unless ``params_file`` replaces them, one nominal parameter set."""
    runs = [read_run(p, params_file) for p in paths]
    if not runs:
        raise IdseError(f"{what}: give at least one run folder")
    first = runs[0]
    for run in runs[1:]:
        if run.configuration != first.configuration:
            raise IdseError(f"{run.path}: configuration {run.scenario.config} with joints {', '.join(run.joints)} "
                            f"differs from {first.path} ({first.scenario.config}, {', '.join(first.joints)}): runs of "
                            "different configurations cannot be fitted together")
        if params_file is None and run.params != first.params:
            raise IdseError(f"{run.path}: its parameter file ({run.scenario.params_file or 'none'}) differs from "
                            f"{first.path}'s ({first.scenario.params_file or 'none'}): give the nominal model "
                            "with --params")
    return runs
