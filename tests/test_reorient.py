"""Base reorientation by joint cycles (trajectory.mode reorient): planner, preview, replay and closed loop.

Independent answers: Green's theorem with the curl of the reaction-coupling yaw row taken here by finite
differences of ``Gjm.terms``; a trapezoid line integral around the reported loop; the free-floating replay
(plant equations of motion, not momentum conservation); the base rotating about the fixed system CoM; a real
closed-loop simulation of the tuned servos.
"""

import json
import math

import numpy as np
import pytest

from models.configurations import load_parameters
from models.errors import IdseError
from models.plant import make_plant
from planning import TrajectorySpec, plan_trajectory
from planning.replay import replay_free_floating
from planning.spec import ReorientSpec
from systems.gjm import Gjm
from tests.conftest import REPO, assert_one_line_error

START = {"joint1": 0.0, "joint3": math.radians(45.0)}


@pytest.fixture(scope="module")
def params():
    return load_parameters("case_study")


@pytest.fixture(scope="module")
def handles(params):
    return make_plant(params)


def reorient_spec(yaw_deg: float, **kw) -> TrajectorySpec:
    duration = kw.pop("duration_s", 10.0)
    return TrajectorySpec(mode="reorient", start_joints=dict(START), duration_s=duration,
                          reorient=ReorientSpec(yaw=math.radians(yaw_deg), **kw))


def yaw_row(gjm: Gjm, q) -> np.ndarray:
    return gjm.terms(np.zeros(3), np.asarray(q, dtype=float)).base_coupling[2]


def curl_fd(gjm: Gjm, q, h: float = 1e-4) -> float:
    """dC_yaw,3/dq_1 - dC_yaw,1/dq_3 by central differences (joint order joint1, joint3)."""
    q = np.asarray(q, dtype=float)
    e1, e3 = np.array([h, 0.0]), np.array([0.0, h])
    return float((yaw_row(gjm, q + e1)[1] - yaw_row(gjm, q - e1)[1]) / (2 * h)
                 - (yaw_row(gjm, q + e3)[0] - yaw_row(gjm, q - e3)[0]) / (2 * h))


@pytest.mark.parametrize("shape", ["circle", "square"])
def test_small_loop_net_yaw_is_coupling_curl_times_enclosed_signed_area(params, handles, shape):
    plan = plan_trajectory(reorient_spec(0.2, shape=shape), params)
    info = plan.extras["reorient"]
    assert info["loops"] == 1
    size = info["size_rad"]
    assert size < 0.25  # a small loop: Green's theorem with the curl at the loop centre holds to O(size^2)
    # The loop's centre and signed area from the joint samples themselves (shoelace formula).
    q = plan.q
    area = 0.5 * float(np.sum(q[:-1, 0] * q[1:, 1] - q[1:, 0] * q[:-1, 1]))
    centre = 0.5 * (q.min(axis=0) + q.max(axis=0))  # of the loop's bounding box: a circle's or square's centre
    expected_area = math.pi * size**2 if shape == "circle" else size**2
    assert abs(abs(area) - expected_area) < 1e-3 * expected_area
    predicted = curl_fd(Gjm(handles), centre) * area
    assert abs(predicted - math.radians(0.2)) < 0.01 * math.radians(0.2)
    assert abs(plan.base[-1, 2] - math.radians(0.2)) < 1e-4


def test_loop_returns_the_joints_and_the_replay_reaches_the_target_yaw(params, handles):
    plan = plan_trajectory(reorient_spec(25.0), params)
    assert np.max(np.abs(plan.q[-1] - plan.q[0])) < 1e-12
    assert np.max(np.abs(plan.qd[-1])) < 1e-12
    replay = replay_free_floating(handles, plan.joint_trajectory(), plan.base[0], plan.base_v[0], step=5e-3)
    assert abs(replay.base[-1, 2] - math.radians(25.0)) < 2e-4
    assert np.max(np.abs(replay.base[-1] - plan.base[-1])) < 1e-5
    assert plan.preview.feasible
    assert plan.preview.check("reorient_target").passed


def test_base_ends_rotated_about_the_fixed_system_centre_of_mass(params, handles):
    plan = plan_trajectory(reorient_spec(30.0), params)
    gjm = Gjm(handles)
    com = gjm.center_of_mass(plan.base[0], plan.q[0])[:2]
    yaw = plan.base[-1, 2] - plan.base[0, 2]
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    expected = com + rot @ (plan.base[0, :2] - com)
    assert np.max(np.abs(plan.base[-1, :2] - expected)) < 1e-6
    info = plan.preview.summary["reorient"]
    assert abs(info["base_translation_norm_m"] - np.linalg.norm(expected - plan.base[0, :2])) < 1e-6


def test_with_initial_momentum_the_plan_absorbs_the_drift_and_the_replay_meets_the_target(params, handles):
    spec = reorient_spec(20.0)
    spec.initial_momentum = [0.0, 0.0, -0.01]  # kg m^2/s: the base alone would drift by several degrees
    plan = plan_trajectory(spec, params)
    replay = replay_free_floating(handles, plan.joint_trajectory(), plan.base[0], plan.base_v[0], step=5e-3)
    assert abs(replay.base[-1, 2] - math.radians(20.0)) < 3e-4
    assert np.max(np.abs(plan.q[-1] - plan.q[0])) < 1e-12


def circle_line_integral(gjm: Gjm, centre, radius: float, points: int = 400) -> float:
    """Counter-clockwise loop integral of C_yaw . dq around a circle, by the trapezoid rule."""
    total = 0.0
    for th in np.linspace(0.0, 2 * math.pi, points, endpoint=False):
        q = centre + radius * np.array([math.cos(th), math.sin(th)])
        dq = radius * np.array([-math.sin(th), math.cos(th)]) * (2 * math.pi / points)
        total += float(yaw_row(gjm, q) @ dq)
    return total


def test_planner_uses_the_fewest_loops_that_fit_the_size_limit(params, handles):
    plan = plan_trajectory(reorient_spec(30.0, max_size=0.4, duration_s=30.0), params)
    info = plan.extras["reorient"]
    n = info["loops"]
    assert info["size_rad"] <= 0.4 + 1e-12
    # One loop of the largest size, placed where the planner placed the solved one (same direction from q0).
    q0 = plan.q[0]
    centre = np.array([info["center"]["joint1"], info["center"]["joint3"]])
    direction = (centre - q0) / np.linalg.norm(centre - q0)
    largest = abs(circle_line_integral(Gjm(handles), q0 + 0.4 * direction, 0.4))
    assert (n - 1) * largest < math.radians(30.0) <= n * largest + 1e-9
    assert n >= 2
    assert abs(plan.base[-1, 2] - math.radians(30.0)) < 1e-4


def test_opposite_target_runs_the_same_loop_the_other_way(params):
    a = plan_trajectory(reorient_spec(12.0), params).extras["reorient"]
    b = plan_trajectory(reorient_spec(-12.0), params).extras["reorient"]
    assert a["sense"] != b["sense"]
    assert abs(a["size_rad"] - b["size_rad"]) < 1e-6
    assert abs(b["predicted_yaw_rad"] + math.radians(12.0)) < 1e-4


def test_too_short_duration_is_an_error_naming_the_needed_time(params):
    with pytest.raises(IdseError, match=r"trajectory\.duration_s: .* too short .* at least [0-9.]+ s"):
        plan_trajectory(reorient_spec(30.0, duration_s=1.0), params)


def test_turn_beyond_max_loops_is_an_error_naming_the_yaw(params):
    with pytest.raises(IdseError, match=r"trajectory\.reorient\.yaw: .* more than reorient\.max_loops = 2"):
        plan_trajectory(reorient_spec(170.0, max_loops=2, duration_s=60.0), params)


def test_reorient_on_one_active_joint_is_a_one_line_error(idse, tmp_path):
    plan_file = tmp_path / "ro.yaml"
    plan_file.write_text(f"config: spatial6\nparams_file: {REPO / 'scenarios' / 'params' / 'one_joint.yaml'}\n"
                         "trajectory: {mode: reorient, reorient: {yaw: 0.2}}\n")
    proc = idse("plan", str(plan_file), "--out", str(tmp_path / "out"))
    assert_one_line_error(proc, "trajectory.mode", "two active joints")
    assert not (tmp_path / "out").exists()


def test_idse_plan_preview_reports_loop_count_yaw_and_translation(idse, tmp_path):
    proc = idse("plan", "scenarios/reorient_base.yaml", "--out", str(tmp_path / "p"))
    assert proc.returncode == 0, proc.stderr
    preview = json.loads((tmp_path / "p" / "preview.json").read_text())
    info = preview["summary"]["reorient"]
    assert info["shape"] == "circle" and info["loops"] >= 1
    assert abs(info["predicted_yaw_rad"] - math.radians(30.0)) < 1e-4
    assert info["base_translation_norm_m"] > 0
    assert "reorient_target" in proc.stdout
    header = (tmp_path / "p" / "plan.csv").read_text().splitlines()[0]
    assert header.startswith("t,q_joint1,q_joint3,qd_joint1,qd_joint3,base_x,base_y,base_yaw,ee_ref_x")


def test_closed_loop_simulation_turns_the_base_to_the_target_and_returns_the_joints():
    """The tuned firmware PID on the simulated servos, all instrumentation on, 10 deg in 8 s.

    Stated bound: the base ends within 3 % of the target yaw and the joints within 0.01 rad of their start.
    """
    from diagrams.run import build_run, run_log, simulate
    from diagrams.scenario import load_scenario

    target = 10.0
    scenario = load_scenario("scenarios/reorient_base.yaml", [
        f"trajectory.reorient.yaw={math.radians(target)}", "trajectory.duration_s=8", "settle_s=0.5",
        "outputs.replay=false", "outputs.plots=false", "outputs.diagram_svg=false"])
    run = build_run(scenario)
    simulate(run)
    log = run_log(run)
    achieved = math.degrees(log["base_yaw"][-1] - log["base_yaw"][0])
    assert abs(achieved - target) < 0.03 * target, achieved
    for i, j in enumerate(run.plan.joint_names):
        assert abs(log[f"q_{j}"][-1] - run.plan.q[0, i]) < 0.01
