"""GJM planner against independent physics: plans replayed open-loop on the free-floating plant's equations of
motion (joints prescribed, base free), the GjmPlanner LeafSystem against the offline plan, the case-study
search, references and specs."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource

from models.configurations import named_configuration
from models.errors import IdseError
from models.yamlio import dump_typed, loads_typed
from planning import (
    BaseReferenceSpec,
    PathSpec,
    Planner,
    PreviewSpec,
    SearchSpec,
    TrajectorySpec,
    default_case_study_search,
    default_case_study_trajectory,
    plan_trajectory,
    search_lines,
)
from planning.gjm_planner import GjmPlanner
from planning.references import path_reference, timing_law
from planning.replay import replay_free_floating


@pytest.fixture(scope="module")
def case_study():
    params = named_configuration("case_study")
    planner = Planner(params)
    plan = plan_trajectory(default_case_study_trajectory(), params, planner)
    return params, planner, plan


def _line_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    u = (b - a) / np.linalg.norm(b - a)
    d = points - a
    return np.linalg.norm(d - np.outer(d @ u, u), axis=1)


def test_case_study_plan_shows_the_paper_observations(case_study):
    params, _, plan = case_study
    rep = plan.preview
    assert rep.feasible, rep.text()
    s = rep.summary
    assert plan.joint_names == ["joint1", "joint3"]
    assert abs(math.degrees(s["base_rotation_rad"])) > 45
    assert 0.02 < s["base_translation_max_m"] < 0.075
    assert s["ee_travel_m"] > 0.6
    assert s["min_singular_value"] > 2 * rep.check("singularity").limit
    assert max(s["peak_joint_speed_rad_s"].values()) < 0.5 * 4.71


def test_case_study_line_replayed_on_the_free_floating_plant_stays_on_the_line(case_study):
    _, planner, plan = case_study
    replay = replay_free_floating(planner.handles, plan.joint_trajectory(), np.zeros(3), step=2e-3)
    a, b = plan.ee_ref[0], plan.ee_ref[-1]
    assert _line_distance(replay.ee, a, b).max() < 1e-3
    assert np.linalg.norm(replay.ee[-1] - b) < 1e-3
    # The replay (equations of motion) and the planner (momentum conservation) agree on the base motion.
    base_pred = np.array([np.interp(replay.t, plan.t, plan.base[:, k]) for k in range(3)]).T
    assert np.abs(replay.base - base_pred).max() < 1e-5
    assert abs(math.degrees(replay.base[-1, 2])) > 45


def test_zero_disturbance_keeps_base_yaw_still_planar3():
    params = named_configuration("planar3")
    planner = Planner(params)
    spec = TrajectorySpec(mode="zero_disturbance", path=PathSpec(direction=[1.0, 0.5, 0.0], length=0.15),
                          duration_s=10.0, start_joints={"joint1": -0.44, "joint3": -1.46, "joint5": 1.29})
    plan = plan_trajectory(spec, params, planner)
    assert plan.preview.feasible, plan.preview.text()
    assert np.abs(plan.base[:, 2]).max() < 1e-9
    replay = replay_free_floating(planner.handles, plan.joint_trajectory(), np.zeros(3), step=2e-3)
    assert np.abs(replay.base[:, 2]).max() < 1e-6
    assert _line_distance(replay.ee, plan.ee_ref[0], plan.ee_ref[-1]).max() < 1e-3
    # The base still translates (only its yaw is held): the CoM stays put while the arm moves.
    assert np.linalg.norm(replay.base[-1, :2]) > 1e-3


def test_zero_disturbance_redundant_spatial6_and_ee_pose_mode():
    params = named_configuration("spatial6")
    planner = Planner(params)
    q0 = dict(zip(planner.joint_names, [-0.02, 0.52, -0.39, -1.36, 1.39, 0.07]))
    path = PathSpec(direction=[-1.0, 0.3, 0.2], length=0.1)
    zd = plan_trajectory(TrajectorySpec(mode="zero_disturbance", path=path, duration_s=10.0, start_joints=q0),
                         params, planner)
    assert zd.ee_task == "xyz" and zd.preview.feasible
    replay = replay_free_floating(planner.handles, zd.joint_trajectory(), np.zeros(3), step=5e-3)
    assert np.abs(replay.base[:, 2]).max() < 1e-6
    ee = plan_trajectory(TrajectorySpec(mode="ee", path=path, duration_s=10.0, start_joints=q0), params, planner)
    assert ee.ee_task == "pose" and ee.preview.feasible
    assert abs(ee.base[-1, 2]) > 0.05  # the uncontrolled base turns


def test_concurrent_mode_tracks_the_base_reference_spatial6():
    params = named_configuration("spatial6")
    planner = Planner(params)
    q0 = dict(zip(planner.joint_names, [-0.85, 0.42, 0.92, 1.39, -1.05, -0.05]))
    spec = TrajectorySpec(mode="concurrent", path=PathSpec(direction=[-1.0, 0.2, 0.0], length=0.05),
                          duration_s=10.0, start_joints=q0,
                          base=BaseReferenceSpec(displacement=[0.003, 0.0], rotation=0.05),
                          preview=PreviewSpec(singular_threshold=0.003))
    plan = plan_trajectory(spec, params, planner)
    assert plan.preview.feasible, plan.preview.text()
    replay = replay_free_floating(planner.handles, plan.joint_trajectory(), np.zeros(3), step=5e-3)
    np.testing.assert_allclose(replay.base[-1], [0.003, 0.0, 0.05], atol=2e-5)
    assert _line_distance(replay.ee[:, :2], plan.ee_ref[0, :2], plan.ee_ref[-1, :2]).max() < 1e-3


def test_eq4_with_the_ee_point_is_structurally_singular_for_this_arm():
    """The EE point lies on joint 6's roll axis: Eq. 4 (EE xyz + base x, y, yaw) loses rank."""
    params = named_configuration("spatial6")
    planner = Planner(params)
    q0 = dict(zip(planner.joint_names, [-0.85, 0.42, 0.92, 1.39, -1.05, -0.05]))
    spec = TrajectorySpec(mode="concurrent", ee_task="xyz", path=PathSpec(direction=[-1.0, 0.0, 0.0], length=0.01),
                          start_joints=q0)
    model, base0, q = planner.task_model(spec)
    _, _, terms, sigma, _, _ = model.rates(0.0, q, base0, need_sigma=True)
    assert sigma < 1e-3
    stacked = np.vstack([terms.ee_point, terms.base_coupling])
    col = np.linalg.norm(stacked, axis=0)
    assert col[5] < 1e-3 * col[:5].max()  # joint 6 barely moves the EE point or the base (only its spin inertia)
    assert model.ee_task == "xyz" and planner.task_model(TrajectorySpec(
        mode="concurrent", path=spec.path, start_joints=q0))[0].ee_task == "xy"


def test_nonzero_initial_momentum_plan_replays_on_the_line():
    params = named_configuration("case_study")
    planner = Planner(params)
    spec = default_case_study_trajectory()
    spec.path = PathSpec(direction=spec.path.direction, length=0.3)
    spec.initial_momentum = [0.01, -0.005, 0.01]
    spec.start_base = [0.1, -0.05, 0.2]
    plan = plan_trajectory(spec, params, planner)
    replay = replay_free_floating(planner.handles, plan.joint_trajectory(), np.array(spec.start_base),
                                  plan.base_v[0], step=2e-3)
    assert _line_distance(replay.ee, plan.ee_ref[0], plan.ee_ref[-1]).max() < 1e-3
    base_pred = np.array([np.interp(replay.t, plan.t, plan.base[:, k]) for k in range(3)]).T
    assert np.abs(replay.base - base_pred).max() < 1e-5


def test_gjm_planner_leaf_system_reproduces_the_offline_plan(case_study):
    params, planner, _ = case_study
    spec = default_case_study_trajectory()
    offline = planner.integrate(spec)
    builder = DiagramBuilder()
    system = builder.AddSystem(GjmPlanner(params, spec, period=spec.integration_step_s, planner=planner))
    logs = {name: LogVectorOutput(system.GetOutputPort(name), builder, spec.integration_step_s)
            for name in ("q_ref", "qd_ref", "base_predicted", "ee_ref")}
    source = builder.AddSystem(TrajectorySource(offline.joint_trajectory(hold_s=1.0), output_derivative_order=1))
    source_log = LogVectorOutput(source.get_output_port(), builder, 0.5)
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(spec.duration_s + 0.5)
    ctx = simulator.get_context()
    q_log = logs["q_ref"].FindLog(ctx)
    k = len(offline.node_t)
    np.testing.assert_allclose(q_log.sample_times()[:k], offline.node_t, atol=1e-9)
    np.testing.assert_allclose(q_log.data().T[:k], offline.extras["node_q"], atol=1e-9)
    np.testing.assert_allclose(logs["base_predicted"].FindLog(ctx).data().T[:k], offline.extras["node_base"],
                               atol=1e-9)
    qd_traj = offline.joint_trajectory().derivative(1)
    qd_nodes = np.array([qd_traj.value(t).ravel() for t in offline.node_t[:-1]])
    np.testing.assert_allclose(logs["qd_ref"].FindLog(ctx).data().T[:k - 1], qd_nodes, atol=1e-9)
    np.testing.assert_allclose(logs["ee_ref"].FindLog(ctx).data().T[:k], offline.extras["node_ee_ref"], atol=1e-12)
    # After the end the planner holds the final pose with zero rates.
    assert np.allclose(logs["qd_ref"].FindLog(ctx).data()[:, -1], 0.0)
    np.testing.assert_allclose(q_log.data()[:, -1], offline.q[-1], atol=1e-9)
    # The TrajectorySource of the plan gives q then qd; with the hold segment it stays at the end pose.
    np.testing.assert_allclose(source_log.FindLog(ctx).data()[:2, -1], offline.q[-1], atol=1e-12)


def test_joint_trajectory_passes_through_the_samples(case_study):
    _, _, plan = case_study
    traj = plan.joint_trajectory()
    for i in (0, 1234, len(plan.t) - 1):
        np.testing.assert_allclose(traj.value(plan.t[i]).ravel(), plan.q[i], atol=1e-12)
        np.testing.assert_allclose(traj.derivative(1).value(plan.t[i]).ravel(), plan.qd[i], atol=1e-9)


def test_default_case_study_line_ranks_first_in_its_search_neighbourhood():
    """The default line is the top of default_case_study_search (a 648-line scan, about 17 s); this re-runs the
    scan over the default's neighbourhood and its mirror images and checks it still ranks first."""
    params = named_configuration("case_study")
    spec = default_case_study_trajectory()
    full = default_case_study_search()
    j3 = spec.start_joints["joint3"]
    search = SearchSpec(start_joint_grid={"joint1": [0.0], "joint3": [j3 - math.radians(15), j3,
                                                                        j3 + math.radians(15)]},
                        directions_deg=[135.0, 150.0, 165.0, 270.0, 285.0], lengths=full.lengths,
                        durations_s=full.durations_s)
    ranked = search_lines(spec, search, params)
    best = ranked[0]
    assert best.feasible
    assert best.start_joints == spec.start_joints
    assert best.direction_deg == 150.0 and best.length == spec.path.length
    assert best.spec(spec).path.direction == spec.path.direction


def test_dls_runs_through_a_singularity_and_is_reported():
    params = named_configuration("case_study")
    planner = Planner(params)
    spec = default_case_study_trajectory()
    spec.path = PathSpec(direction=[-0.6662102448, -0.3592102448, 0.0], length=0.9)  # through the base centre
    spec.dls_damping = 0.05
    plan = plan_trajectory(spec, params, planner)
    assert plan.node_dls.any() and plan.preview.summary["dls_used"]
    assert any("damped least squares" in n for n in plan.preview.notes)
    assert not plan.preview.check("singularity").passed
    spec.dls_damping = 0.0
    plain = plan_trajectory(spec, params, planner)
    assert not plain.node_dls.any()
    sing = plain.preview.check("singularity")
    assert not sing.passed and sing.first_violation_s == pytest.approx(plan.preview.check("singularity")
                                                                       .first_violation_s, abs=0.5)


def test_preview_flags_table_speed_and_air_supply():
    params = named_configuration("case_study")
    planner = Planner(params)
    spec = default_case_study_trajectory()
    spec.start_base = [0.85, 0.0, 0.0]
    spec.duration_s = 0.8
    plan = plan_trajectory(spec, params, planner)
    rep = plan.preview
    assert not rep.check("base_on_table").passed and rep.check("base_on_table").first_violation_s == 0.0
    assert not rep.check("joint_speed").passed
    assert rep.check("joint_speed").first_violation_s > 0
    assert any("beyond the table" in n for n in rep.notes)
    spec = default_case_study_trajectory()
    spec.duration_s = 130.0
    spec.integration_step_s = 0.1
    spec.sample_period_s = 0.1
    rep = plan_trajectory(spec, params, planner).preview
    assert not rep.check("air_supply").passed and rep.check("air_supply").first_violation_s == 120.0
    assert rep.to_dict()["checks"][0]["name"] == "singularity"


def test_references_timing_circle_and_waypoints():
    s, ds = timing_law(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(ds, [0.0, 1.875, 0.0])
    start = np.array([0.5, 0.0, 0.3])
    circle = path_reference(PathSpec(kind="circle", center=[0.2, 0.0], sweep=math.pi / 2), start, 4.0, "quintic")
    pts = circle.positions(np.linspace(0, 4, 41))
    np.testing.assert_allclose(np.hypot(pts[:, 0] - 0.2, pts[:, 1]), 0.3, atol=1e-12)
    np.testing.assert_allclose(pts[-1], [0.2, 0.3, 0.3], atol=1e-12)
    p, v = circle.evaluate(2.0)
    eps = 1e-6
    np.testing.assert_allclose(v, (circle.evaluate(2 + eps)[0] - circle.evaluate(2 - eps)[0]) / (2 * eps), atol=1e-6)
    way = path_reference(PathSpec(kind="waypoints", waypoints=[[0.6, 0.0], [0.6, 0.2]]), start, 3.0, "quintic")
    assert way.segments[0].duration == pytest.approx(1.0)
    np.testing.assert_allclose(way.evaluate(1.0)[0], [0.6, 0.0, 0.3], atol=1e-12)
    np.testing.assert_allclose(way.evaluate(1.0)[1], 0.0, atol=1e-12)
    np.testing.assert_allclose(way.positions(np.array([0.5, 1.0, 2.5])),
                               [way.evaluate(t)[0] for t in (0.5, 1.0, 2.5)], atol=1e-12)


def test_trajectory_spec_loads_from_yaml_with_nested_fields():
    text = """
mode: ee
path: {kind: waypoints, waypoints: [[0.5, 0.1], [0.4, 0.3, 0.358]]}
duration_s: 12
start_joints: {joint1: 0.1, joint3: 0.9}
base: {displacement: [0.01, 0.0], rotation: 0.1}
preview: {singular_threshold: 0.03}
"""
    spec = loads_typed(text, TrajectorySpec)
    assert spec.path.waypoints == [[0.5, 0.1], [0.4, 0.3, 0.358]]
    assert spec.start_joints == {"joint1": 0.1, "joint3": 0.9}
    assert spec.preview.singular_threshold == 0.03 and spec.preview.air_supply_s == 0.0  # 0: from the parameters
    again = loads_typed(dump_typed(spec), TrajectorySpec)
    assert again == spec
    with pytest.raises(IdseError, match="path.lenght"):
        loads_typed("path: {lenght: 1.0}", TrajectorySpec)


def test_default_case_study_line_is_the_top_of_the_full_stated_search():
    """Re-runs default_case_study_search (648 lines, about 13 s) and confirms the default still ranks first."""
    params = named_configuration("case_study")
    spec = default_case_study_trajectory()
    ranked = search_lines(spec, default_case_study_search(), params)
    best = ranked[0]
    assert best.feasible
    built = best.spec(spec)
    assert built.start_joints == spec.start_joints
    assert built.path.direction == spec.path.direction and built.path.length == spec.path.length
    assert built.duration_s == spec.duration_s
    assert sum(c.feasible for c in ranked) > 5
