"""A simulation run end to end for the ``idse`` command: build and simulate (``diagrams.run``), then summarize
and write every output file."""

import json
import math
import shutil
import sys
from pathlib import Path

import numpy as np

from diagrams.run import Run, build_run, initialize, run_log, simulate
from diagrams.scenario import Scenario, scenario_yaml

PAPER_OBSERVATIONS = {
    "base_rotation_deg": ("over 45 deg", lambda v: v > 45.0),
    "base_translation_m": ("a few centimetres (paper: about 5 cm)", lambda v: 0.01 <= v <= 0.10),
    "ee_travel_m": ("over 60 cm", lambda v: v > 0.60),
}


def is_case_study(scenario: Scenario) -> bool:
    """Whether the paper's section 5 observations apply: the case_study arm on an end-effector task."""
    return scenario.config == "case_study" and scenario.trajectory.mode == "ee"


def simulated_min_singular_value(run: Run, log, stride: int = 5) -> float:
    """Smallest singular value of the task GJM along the simulated motion (every ``stride``-th log row)."""
    from planning.planner import Planner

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
    from idse.report.diagram_svg import write_diagram_svg
    from idse.report.logs import write_csv, write_mat
    from idse.report.plots import write_case_study_plots
    from idse.report.replay import write_replay_html
    from models.arm_sdf import arm_sdf
    from models.fileio import atomic_write_text, staged_output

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
    if progress:
        from idse.report.progress import simulate_with_progress

        wall = simulate(run, lambda simulator, end: simulate_with_progress(simulator, end, stream=sys.stderr))
    else:
        wall = simulate(run)
    log = run_log(run)
    summary = summarize(run, log, wall)
    files = write_outputs(run, log, summary, Path(out))
    return summary, files
