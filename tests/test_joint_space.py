"""Joint-space trajectories (trajectory.mode joint): timing, base motion, EE path, commands end to end.

Independent answers: the waypoints and the timing law's closed form written out here; the free-floating replay
(plant equations of motion, not momentum conservation); Drake's spatial momentum of the whole system; the
plant's forward kinematics; the columns of an end-effector plan; real ``idse`` subprocesses.
"""

import json
import math

import numpy as np
import pytest

from diagrams.scenario import load_scenario
from models.configurations import load_parameters
from models.errors import IdseError
from models.plant import make_plant
from planning import TrajectorySpec, default_case_study_trajectory, plan_trajectory
from planning.replay import replay_free_floating
from tests.conftest import assert_one_line_error

ONE_JOINT = "scenarios/joint_waypoints_one_joint.yaml"
START = {"joint1": 0.0, "joint3": math.radians(45.0)}
WAYPOINTS = [{"joint1": 0.6}, {"joint3": 1.5}, {"joint1": -0.2, "joint3": 0.3}]


@pytest.fixture(scope="module")
def params():
    return load_parameters("case_study")


def joint_spec(**kw) -> TrajectorySpec:
    return TrajectorySpec(mode="joint", start_joints=dict(START), joint_waypoints=[dict(w) for w in WAYPOINTS],
                          **{"duration_s": 9.0, **kw})


def visited_points() -> list[np.ndarray]:
    """The waypoints as full joint vectors (unnamed joints keep their previous angle)."""
    points = [np.array([START["joint1"], START["joint3"]])]
    for w in WAYPOINTS:
        q = points[-1].copy()
        q[0] = w.get("joint1", q[0])
        q[1] = w.get("joint3", q[1])
        points.append(q)
    return points


def value_at(plan, t: float) -> np.ndarray:
    k = int(np.argmin(np.abs(plan.t - t)))
    assert abs(plan.t[k] - t) < 1e-9, (plan.t[k], t)
    return plan.q[k]


def test_duration_is_split_in_proportion_to_each_segments_largest_joint_travel(params):
    plan = plan_trajectory(joint_spec(sample_period_s=0.0005), params)
    points = visited_points()
    travel = [float(np.max(np.abs(b - a))) for a, b in zip(points, points[1:])]
    times = np.concatenate([[0.0], np.cumsum(travel) / sum(travel) * 9.0])
    for t, q in zip(times, points):
        # samples every 0.5 ms: compare at the sample nearest each boundary, within what 0.25 ms can move
        k = int(np.argmin(np.abs(plan.t - t)))
        assert np.max(np.abs(plan.q[k] - q)) < 1e-5
        assert np.max(np.abs(plan.qd[k])) < 1e-2
    assert abs(plan.duration - 9.0) < 1e-12


def test_given_segment_durations_place_each_waypoint_and_the_scenario_end(params):
    plan = plan_trajectory(joint_spec(segment_durations_s=[1.0, 2.0, 0.5]), params)
    for t, q in zip([0.0, 1.0, 3.0, 3.5], visited_points()):
        assert np.max(np.abs(value_at(plan, t) - q)) < 1e-12
    assert abs(plan.duration - 3.5) < 1e-12
    scenario = load_scenario(ONE_JOINT, ["trajectory.segment_durations_s=[1.0, 2.0, 0.5]", "settle_s=0.25"])
    assert abs(scenario.end_time - 3.75) < 1e-12


def test_each_segment_follows_the_quintic_timing_law(params):
    plan = plan_trajectory(joint_spec(segment_durations_s=[2.0, 2.0, 2.0]), params)
    a, b = visited_points()[1:3]
    for tau in (0.25, 0.5, 0.8):
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        sd = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / 2.0
        k = int(np.argmin(np.abs(plan.t - (2.0 + 2.0 * tau))))
        assert np.max(np.abs(plan.q[k] - (a + (b - a) * s))) < 1e-9
        assert np.max(np.abs(plan.qd[k] - (b - a) * sd)) < 1e-9


@pytest.mark.parametrize("momentum", [[0.0, 0.0, 0.0], [0.01, -0.02, 0.005]])
def test_predicted_base_motion_matches_the_free_floating_replay(params, momentum):
    plan = plan_trajectory(joint_spec(initial_momentum=momentum), params)
    replay = replay_free_floating(make_plant(params), plan.joint_trajectory(), plan.base[0], plan.base_v[0],
                                  step=5e-3)
    base = np.column_stack([np.interp(replay.t, plan.t, plan.base[:, i]) for i in range(3)])
    assert np.max(np.abs(replay.base - base)) < 2e-5
    assert np.max(np.abs(replay.base[-1] - plan.base[-1])) < 1e-5


def test_plan_conserves_the_whole_systems_spatial_momentum(params):
    """Drake's spatial momentum of every body about the world origin (not the mass-matrix rows the plan uses)."""
    momentum = [0.02, 0.01, -0.004]
    plan = plan_trajectory(joint_spec(initial_momentum=momentum), params)
    handles = make_plant(params)
    plant = handles.plant
    ctx = plant.CreateDefaultContext()
    for k in range(0, plan.t.size, 900):
        plant.SetPositions(ctx, handles.positions(plan.base[k], plan.q[k]))
        plant.SetVelocities(ctx, handles.velocities(plan.base_v[k], plan.qd[k]))
        h = plant.CalcSpatialMomentumInWorldAboutPoint(ctx, np.zeros(3))
        got = [h.translational()[0], h.translational()[1], h.rotational()[2]]
        assert np.max(np.abs(np.array(got) - momentum)) < 1e-6, (plan.t[k], got)


def test_end_effector_columns_are_the_forward_kinematics_of_the_plan(params):
    plan = plan_trajectory(joint_spec(), params)
    handles = make_plant(params)
    ctx = handles.plant.CreateDefaultContext()
    for k in range(0, plan.t.size, 700):
        handles.plant.SetPositions(ctx, handles.positions(plan.base[k], plan.q[k]))
        ee = handles.ee_frame.CalcPoseInWorld(ctx).translation()
        assert np.max(np.abs(plan.ee_ref[k] - ee)) < 1e-5


def test_plan_csv_has_the_columns_of_an_end_effector_plan(params):
    joint = plan_trajectory(joint_spec(), params).csv_text().splitlines()[0]
    ee_spec = default_case_study_trajectory()
    ee_spec.sample_period_s = 0.05
    ee = plan_trajectory(ee_spec, params).csv_text().splitlines()[0]
    assert joint == ee


@pytest.mark.parametrize("waypoints, needle", [
    ([{"joint2": 0.3}], "trajectory.joint_waypoints[0].joint2: joint is locked"),
    ([{"joint1": 0.3}, {"joint3": 9.0}], "trajectory.joint_waypoints[1].joint3: 9.0 rad is outside"),
    ([{"joint1": 0.3}, {"joint1": 0.3}], "trajectory.joint_waypoints[1]: repeats the previous point"),
    ([], "trajectory.joint_waypoints: mode 'joint' needs at least one waypoint"),
])
def test_bad_waypoints_are_errors_naming_the_field(params, waypoints, needle):
    with pytest.raises(IdseError) as err:
        plan_trajectory(TrajectorySpec(mode="joint", start_joints=dict(START), joint_waypoints=waypoints), params)
    assert needle in str(err.value)


def test_segment_duration_count_must_match_the_waypoints(params):
    with pytest.raises(IdseError, match=r"trajectory\.segment_durations_s: expected 3 durations"):
        plan_trajectory(joint_spec(segment_durations_s=[1.0, 2.0]), params)


def test_online_planner_rejects_a_joint_mode_in_one_line(idse, tmp_path):
    proc = idse("simulate", ONE_JOINT, "--out", str(tmp_path / "o"), "--quiet",
                "--set", "controller.plan_source=gjm_online")
    assert_one_line_error(proc, "trajectory.mode", "plan_source")
    assert not (tmp_path / "o").exists()


def test_idse_simulate_drives_a_one_joint_arm_along_joint_waypoints(idse, tmp_path):
    """End to end: parameter file locking joints 2-6, tuning of the one joint, closed loop, outputs."""
    out = tmp_path / "one"
    proc = idse("simulate", ONE_JOINT, "--out", str(out), "--quiet", "--json",
                "--set", "outputs.replay=false", "--set", "outputs.plots=false")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["joints"] == ["joint1"]
    assert set(summary["gains"]) == {"joint1"}
    assert summary["joint_tracking_error_rms_deg"] < 3.0
    log = np.genfromtxt(out / "log.csv", delimiter=",", names=True)
    # The joint visits the waypoints and comes back; the base turned the other way while it was out.
    assert abs(log["q_joint1"].max() - 0.8) < 0.05 and abs(log["q_joint1"].min() + 0.4) < 0.05
    assert abs(log["q_joint1"][-1]) < 0.01
    plan = idse("plan", ONE_JOINT, "--out", str(tmp_path / "plan"))
    assert plan.returncode == 0, plan.stderr
    planned = np.genfromtxt(tmp_path / "plan" / "plan.csv", delimiter=",", names=True)
    assert abs(log["base_yaw"].min() - planned["base_yaw"].min()) < 0.05 * abs(planned["base_yaw"].min())
    preview = json.loads((tmp_path / "plan" / "preview.json").read_text())
    assert preview["joint_waypoints"] == [{"joint1": 0.8}, {"joint1": -0.4}, {"joint1": 0.0}]


def test_idse_tune_of_a_one_joint_scenario_tunes_that_joint_only(idse):
    proc = idse("tune", ONE_JOINT, "--no-verify", "--json")
    assert proc.returncode == 0, proc.stderr
    assert list(json.loads(proc.stdout)["joints"]) == ["joint1"]


def test_case_study_accepts_a_joint_mode_override(idse, tmp_path):
    out = tmp_path / "cs"
    proc = idse("case-study", "--out", str(out), "--quiet", "--json",
                "--set", "trajectory.mode=joint", "--set", "trajectory.joint_waypoints=[{joint3: 1.2}]",
                "--set", "trajectory.duration_s=3", "--set", "settle_s=0.5",
                "--set", "controller.gains.kp=[70, 70]", "--set", "controller.gains.ki=[5, 5]",
                "--set", "controller.gains.kd=[3, 3]",
                "--set", "outputs.replay=false", "--set", "outputs.plots=false")
    assert proc.returncode == 0, proc.stderr
    log = np.genfromtxt(out / "log.csv", delimiter=",", names=True)
    assert abs(log["q_joint3"][-1] - 1.2) < 0.01
    assert "paper_observations" not in json.loads((out / "summary.json").read_text())


def test_line_search_of_a_joint_mode_plan_is_a_one_line_error(idse, tmp_path):
    proc = idse("plan", ONE_JOINT, "--search", "--out", str(tmp_path / "s"))
    assert_one_line_error(proc, "--search", "prescribes the joints")
    assert not (tmp_path / "s").exists()
