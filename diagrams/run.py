"""One simulation run end to end: plan, tune, build station + controller, simulate, log, write outputs."""

import dataclasses
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder

from diagrams.closed_loop import PortSet, connect_by_name, connect_flat
from diagrams.controller import PID_SCHEMES, ControllerDiagram, add_controller, make_controller_diagram
from diagrams.scenario import Scenario, scenario_yaml
from diagrams.sim_station import SimStation, add_sim_station, make_sim_station
from idse.errors import IdseError
from models.configurations import load_parameters
from models.parameters import ArmParameters

PAPER_OBSERVATIONS = {
    "base_rotation_deg": ("over 45 deg", lambda v: v > 45.0),
    "base_translation_m": ("a few centimetres (paper: about 5 cm)", lambda v: 0.01 <= v <= 0.10),
    "ee_travel_m": ("over 60 cm", lambda v: v > 0.60),
}


@dataclass
class Run:
    """A built closed loop ready to simulate, with everything needed to read its results."""

    scenario: Scenario
    params: ArmParameters
    plan: object
    gains: dict
    tuning: object | None
    station: SimStation
    controller: ControllerDiagram
    diagram: Diagram
    simulator: Simulator | None = None


def plan_for(scenario: Scenario, params: ArmParameters):
    """The GJM plan of the scenario's trajectory; a failed preview is a one-line IdseError with its reason."""
    from idse.planning.planner import plan_trajectory

    plan = plan_trajectory(scenario.trajectory, params)
    preview = plan.preview
    if preview is not None and not preview.feasible:
        failed = [c for c in preview.checks if not c.passed]
        reason = "; ".join(f"{c.name}: {c.detail} (first at t = {c.first_violation_s:.3f} s)" for c in failed)
        raise IdseError(f"trajectory: the feasibility preview rejects it: {reason}")
    return plan


def gains_for(scenario: Scenario, params: ArmParameters, plan) -> tuple[dict, object | None]:
    """Per-joint SI gains: the scenario's, or the tuner's along the plan (PD design + PID tuner, Eq. 5-6)."""
    joints = list(plan.joint_names)
    unknown = [j for j in scenario.tuning.joints if j not in joints]
    if unknown:
        raise IdseError(f"tuning.joints: {', '.join(unknown)} not among the active joints ({', '.join(joints)})")
    if scenario.controller.scheme not in PID_SCHEMES:
        return {}, None  # computed torque and user schemes bring their own gains
    g = scenario.controller.gains
    if g.kp or g.ki or g.kd:
        for name in ("kp", "ki", "kd"):
            values = getattr(g, name)
            if len(values) != len(joints):
                raise IdseError(f"controller.gains.{name}: expected {len(joints)} values (one per active joint "
                                f"{', '.join(joints)}), got {len(values)}")
        return {j: {"Kp": g.kp[i], "Ki": g.ki[i], "Kd": g.kd[i]} for i, j in enumerate(joints)}, None
    from idse.tuning.api import require_criteria_met, samples_along, tune_configuration

    spec = dataclasses.replace(scenario.tuning, configuration=scenario.config, joints=joints,
                               samples=samples_along(plan.q))
    result = tune_configuration(spec, params, verify=False)
    require_criteria_met(result, "relax them, or give controller.gains", field="tuning.criteria")
    return result.gains(), result


def build_run(scenario: Scenario, meshcat=None, flat: bool = True) -> Run:
    """Everything built, nothing simulated yet. ``meshcat``: a Meshcat, a function making one once the plan
    has passed its preview, or None.

    ``flat`` adds station and controller parts straight into one diagram (connected by port name, as
    ``make_closed_loop`` does for stand-alone station and controller diagrams); it is faster in a 1 ms loop.
    """
    params = load_parameters(scenario.config, scenario.params_file or None)
    plan = plan_for(scenario, params)
    gains, tuning = gains_for(scenario, params, plan)
    if callable(meshcat):
        meshcat = meshcat()
    hold = max(0.0, scenario.end_time - plan.duration) + 1.0
    builder = DiagramBuilder()
    if flat:
        cports = PortSet(builder, flat=True)
        controller = add_controller(builder, cports, scenario, params, plan, gains, hold)
        sports = PortSet(builder, flat=True)
        station = add_sim_station(builder, sports, scenario, params, controller.command_mode,
                                  controller.firmware_registers, meshcat)
        connect_flat(builder, sports, cports)
    else:
        controller = make_controller_diagram(scenario, params, plan, gains, hold_s=hold)
        station = make_sim_station(scenario, params, controller.command_mode, controller.firmware_registers,
                                   meshcat)
        builder.AddNamedSystem("station", station.diagram)
        builder.AddNamedSystem("controller", controller.diagram)
        connect_by_name(builder, station.diagram, controller.diagram)
    diagram = builder.Build()
    diagram.set_name(f"idse_{scenario.name}")
    return Run(scenario, params, plan, gains, tuning, station, controller, diagram)


def initialize(run: Run) -> Simulator:
    """A simulator with the plant at the plan's start state and the servos holding the start pose."""
    simulator = Simulator(run.diagram)
    root = simulator.get_mutable_context()
    plant = run.station.plant
    handles = run.station.handles
    pctx = plant.GetMyMutableContextFromRoot(root)
    plan = run.plan
    q0 = handles.positions(plan.base[0], plan.q[0])
    plant.SetPositions(pctx, q0)
    # The plan's start velocities: zero from rest, the conserved momentum's otherwise.
    plant.SetVelocities(pctx, handles.velocities(plan.base_v[0], plan.qd[0]))
    set_initial_measurements(run, root, plan.q[0])
    simulator.Initialize()
    run.simulator = simulator
    return simulator


def set_initial_measurements(run: Run, root, q0: np.ndarray) -> None:
    """Discrete holds start at the initial pose rather than zero, as a powered-up bus would report it."""
    from systems.comm import initialize_holds, initialize_holds_at_ports

    if not run.scenario.instrumentation.enabled:
        return
    values = {"arm.position_measured": q0}
    if run.controller.command_mode == "position":
        values["arm.command"] = q0
    if run.station.diagram is not None:
        initialize_holds(run.diagram, root, values)
        return
    ports = run.station.ports
    inputs = [(p, values[name]) for name in values if name in ports.inputs for p in ports.inputs[name]]
    outputs = [(ports.outputs[name], values[name]) for name in values if name in ports.outputs]
    initialize_holds_at_ports(run.diagram, root, inputs, outputs)


def simulate(run: Run, progress: bool = True) -> float:
    """Advance to the scenario's end time; returns the wall time in seconds."""
    from idse.report.progress import simulate_with_progress

    simulator = run.simulator or initialize(run)
    end = run.scenario.end_time
    start = time.perf_counter()
    if progress:
        simulate_with_progress(simulator, end, stream=sys.stderr)
    else:
        simulator.AdvanceTo(end)
    return time.perf_counter() - start


def run_log(run: Run):
    """The run's log: truth from the plant, references from the plan, motor voltage and current."""
    from idse.report.logs import RunLog

    root = run.simulator.get_context()
    station = run.station
    handles = station.handles
    plant = station.plant
    truth = station.truth_log.FindLog(root)
    t = truth.sample_times()
    nq = plant.num_positions()
    nx = nq + plant.num_velocities()
    n = len(handles.joint_names)
    x = truth.data()[:nx]
    voltage, current = truth.data()[nx:nx + n], truth.data()[nx + n:]
    ctx = plant.CreateDefaultContext()
    ee = np.zeros((len(t), 3))
    com = np.zeros((len(t), 3))
    for k in range(len(t)):
        plant.SetPositions(ctx, x[:nq, k])
        ee[k] = handles.ee_frame.CalcPoseInWorld(ctx).translation()
        com[k] = plant.CalcCenterOfMassPositionInWorld(ctx)
    plan = run.plan
    ref = plan.joint_trajectory(hold_s=max(0.0, t[-1] - plan.duration) + 1.0)
    q_ref = np.array([ref.value(tk).ravel() for tk in t])
    ee_ref = np.column_stack([np.interp(np.minimum(t, plan.t[-1]), plan.t, plan.ee_ref[:, i]) for i in range(3)])
    cols: dict[str, np.ndarray] = {"t": t}
    cols["base_x"], cols["base_y"], cols["base_yaw"] = (x[handles.base_q[i]] for i in range(3))
    for i, j in enumerate(handles.joint_names):
        cols[f"q_{j}"] = x[handles.joint_q[i]]
        cols[f"q_ref_{j}"] = q_ref[:, i]
        cols[f"qd_{j}"] = x[nq + handles.joint_v[i]]
    cols["ee_x"], cols["ee_y"], cols["ee_z"] = ee.T
    cols["ee_ref_x"], cols["ee_ref_y"], cols["ee_ref_z"] = ee_ref.T
    for i, j in enumerate(handles.joint_names):
        cols[f"voltage_{j}"] = voltage[i]
        cols[f"current_{j}"] = current[i]
    cols["com_x"], cols["com_y"] = com[:, 0], com[:, 1]
    return RunLog(columns=cols, joint_names=list(handles.joint_names),
                  metadata={"scenario": run.scenario.name, "config": run.scenario.config})


def is_case_study(scenario: Scenario) -> bool:
    """Whether the paper's section 5 observations apply: the case_study arm on an end-effector task."""
    return scenario.config == "case_study" and scenario.trajectory.mode == "ee"


def simulated_min_singular_value(run: Run, log, stride: int = 5) -> float:
    """Smallest singular value of the task GJM along the simulated motion (every ``stride``-th log row)."""
    from idse.planning.planner import Planner

    model, _, _ = Planner(run.params).task_model(run.scenario.trajectory)
    joints = np.column_stack([log[f"q_{j}"] for j in log.joint_names])
    base = np.column_stack([log["base_x"], log["base_y"], log["base_yaw"]])
    t = log.t
    sigma = [model.rates(float(t[k]), joints[k], base[k], need_sigma=True)[3] for k in range(0, len(t), stride)]
    return float(np.min(sigma))


def summarize(run: Run, log, wall_s: float) -> dict:
    """summary.json: the paper's observations and tracking metrics of the run."""
    from idse.report.logs import summary_metrics

    m = summary_metrics(log)
    duration = float(log.t[-1])
    summary = {
        "scenario": run.scenario.name,
        "config": run.scenario.config,
        "scheme": run.scenario.controller.scheme,
        "joints": list(run.plan.joint_names),
        "base_rotation_deg": m["base_rotation_deg"],
        "base_translation_m": m["base_translation_m"],
        "ee_travel_m": m["ee_travel_m"],
        "ee_path_length_m": m.get("ee_path_length_m"),
        "ee_tracking_error_rms_m": m["ee_tracking_error_rms_m"],
        "ee_tracking_error_max_m": m["ee_tracking_error_max_m"],
        "joint_tracking_error_rms_deg": m["joint_tracking_error_rms_deg"],
        "joint_tracking_error_max_deg": m.get("joint_tracking_error_max_deg"),
        "com_drift_m": m.get("com_drift_m"),
        "min_gjm_singular_value": simulated_min_singular_value(run, log),
        "min_gjm_singular_value_planned": float(np.min(run.plan.node_sigma_min)),
        "duration_s": duration,
        "sim_wall_time_s": wall_s,
        "realtime_factor": duration / wall_s if wall_s > 0 else math.inf,
        "gains": run.gains,
    }
    if run.controller.firmware_registers is not None:
        summary["firmware_registers"] = {
            j: dict(zip("PID", map(int, r))) for j, r in zip(run.plan.joint_names, run.controller.firmware_registers)
        }
    if is_case_study(run.scenario):
        summary["paper_observations"] = {
            key: {"paper": text, "value": summary[key], "holds": bool(check(summary[key]))}
            for key, (text, check) in PAPER_OBSERVATIONS.items()
        }
    return summary


def write_outputs(run: Run, log, summary: dict, out: Path) -> list[Path]:
    """All run files into ``out``, staged so an interrupted run leaves no complete-looking half."""
    from idse.fileio import atomic_write_text, staged_output
    from idse.report.diagram_svg import write_diagram_svg
    from idse.report.logs import write_csv, write_mat
    from idse.report.plots import write_case_study_plots
    from idse.report.replay import write_replay_html
    from models.arm_sdf import arm_sdf

    written = []
    with staged_output(out) as stage:
        write_csv(log, stage / "log.csv")
        write_mat(log, stage / "log.mat")
        atomic_write_text(stage / "scenario.yaml", scenario_yaml(run.scenario))
        atomic_write_text(stage / "model.sdf", arm_sdf(run.params))
        outputs = run.scenario.outputs
        if outputs.plots:
            q0 = run.station.handles.positions(run.plan.base[0], run.plan.q[0])
            write_case_study_plots(log, run.station.handles, q0, stage, params=run.params)
        if outputs.replay and run.station.visualizer is not None:
            write_replay_html(run.station.visualizer, run.station.meshcat, stage / "replay.html")
        if outputs.diagram_svg:
            if shutil.which("dot"):
                write_diagram_svg(run.diagram, stage / "diagram.svg")
            else:
                atomic_write_text(stage / "diagram.dot", run.diagram.GetGraphvizString(max_depth=2))
                print("warning: Graphviz 'dot' not found (apt-get install graphviz): wrote diagram.dot, not "
                      "diagram.svg", file=sys.stderr)
        if run.tuning is not None:
            atomic_write_text(stage / "tuning.json", json.dumps(run.tuning.as_dict(), indent=2, default=float))
        # summary.json last: its presence marks a complete run.
        atomic_write_text(stage / "summary.json", json.dumps(summary, indent=2, default=float))
        written = sorted(p.name for p in stage.iterdir())
    return [out / name for name in written]


def execute_scenario(scenario: Scenario, out, live_meshcat: bool = False, progress: bool = True,
                     realtime_rate: float = 0.0):
    """Plan, tune, build, simulate and write every output of ``scenario`` into ``out``; (summary, files)."""
    meshcat = None
    if live_meshcat or scenario.outputs.replay:

        def meshcat():
            from idse.report.replay import make_local_meshcat

            instance, url = make_local_meshcat()
            # Look down at the table from a corner, as the lab's overhead view would.
            instance.SetCameraPose(np.array([1.6, -1.6, 1.5]), np.array([0.0, 0.0, 0.2]))
            if live_meshcat:
                print(f"meshcat: {url}", flush=True)
            return instance

    run = build_run(scenario, meshcat)
    initialize(run)
    run.simulator.set_target_realtime_rate(realtime_rate)
    if run.station.visualizer is not None:
        from idse.report.replay import start_recording

        start_recording(run.station.visualizer)
    wall = simulate(run, progress=progress)
    log = run_log(run)
    summary = summarize(run, log, wall)
    files = write_outputs(run, log, summary, Path(out))
    return summary, files
