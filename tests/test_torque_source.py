"""A joint without a servo (issue 21 item 2): ``servo: none``, an ideal torque source under the scenario's joint PD.

The arm is ``tests.robot_files.TwoRods`` imported with a servo on the shoulder only. Every figure is checked against
an answer computed here: the hand-derived mass matrix of the two rods (no Drake) for the joint PD's inertia, the PD
law evaluated on the logged states, the conservation of momentum under internal torques, the e-manual-free
structure of the written files."""

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from models.parameters import servo_catalog
from tests.cli_inprocess import call_idse, error_line
from tests.robot_files import TwoRods

REFLECTED = (servo_catalog()["MX-106T"].reflected_inertia, 0.0)
"""N^2 Jr on the diagonal: the shoulder's MX-106T; the elbow has no servo, so no rotor."""
QUICK = ["outputs.plots=false", "outputs.diagram_svg=false", "outputs.replay=false"]
GAINS = ["controller.gains.kp=[45.9]", "controller.gains.ki=[3.47]", "controller.gains.kd=[0.807]"]
"""The shoulder's tuned gains (``idse tune`` of the imported scenario), given so the runs skip the tuner."""


def _sets(*items: str) -> list[str]:
    return [a for item in items for a in ("--set", item)]


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    """``idse model import`` of the two rods with ``--servo`` for the shoulder only: (folder, scenario, stdout)."""
    folder = tmp_path_factory.mktemp("torque_source")
    (folder / "two.urdf").write_text(TwoRods().urdf())
    result = call_idse("model", "import", str(folder / "two.urdf"), "--base", "disc", "--ee", "tool",
                       "--servo", "shoulder=1:MX-106T", "--out", str(folder / "arm.yaml"))
    assert result.returncode == 0, result.stderr
    return folder, folder / "arm.yaml", result.stdout


def apparent_inertia(rods: TwoRods, joint: int, free: list[int]) -> float:
    """kg m^2: the smallest 1 / (M_FF^-1)_jj over the zero pose and the 3 x 3 grid of both joints' limits (-2.5, 0,
    2.5 rad), M the hand-derived mass matrix, F the base coordinates and the joints in ``free``."""
    rows = [0, 1, 2, *free]
    grid = [(0.0, 0.0), *itertools.product((-2.5, 0.0, 2.5), repeat=2)]
    least = np.inf
    for q1, q2 in grid:
        M = rods.mass_matrix(np.array([0.0, 0.0, 0.0, q1, q2]), REFLECTED)
        compliance = np.linalg.inv(M[np.ix_(rows, rows)])
        least = min(least, 1.0 / compliance[rows.index(joint), rows.index(joint)])
    return least


def test_import_without_a_servo_for_a_joint_writes_servo_none_and_says_which(arm):
    from models.configurations import load_parameters
    from models.parameters import servo_ids, torque_source_joints

    folder, _, stdout = arm
    written = yaml.safe_load((folder / "arm.params.yaml").read_text())
    assert written["joints"] == {"shoulder": {"servo": "MX-106T", "servo_id": 1}, "elbow": {"servo": "none"}}
    lines = [line for line in stdout.splitlines() if "no --servo" in line]
    assert len(lines) == 1 and "'elbow'" in lines[0] and "torque source" in lines[0], stdout
    params = load_parameters("all_joints", folder / "arm.params.yaml")
    assert torque_source_joints(params) == ("elbow",) and servo_ids(params) == {"shoulder": 1}


def test_the_unservoed_joints_applied_torque_is_the_pd_law_on_its_logged_error(arm, tmp_path):
    """Ideal sensors and a 1 ms controller, logged every step: the torque in row k is the PD law its update at
    t_(k-1) computed, on the references at t_(k-1) (row k - 1) and the plant's state output it read, which the
    logger records in row k (a discrete MultibodyPlant's state output as sampled at its last step); Kp = kp I and
    Kd = kd I with I the elbow's smallest apparent inertia from the hand-derived mass matrix. The summary states
    the joint and those gains."""
    from idse.report.logs import read_csv

    _, scenario, _ = arm
    kp_a, kd_a = 100.0, 20.0  # the scenario's controller.computed_torque_kp, _kd (their defaults, set explicitly)
    sim = call_idse("simulate", str(scenario), "--out", str(tmp_path / "sim"), *_sets(
        *QUICK, *GAINS, "duration_s=2", "settle_s=0.2", "instrumentation.enabled=false", "outputs.log_period_s=0.001",
        "controller.period_s=0.001", "controller.period_reason=the PD law checked step by step",
        f"controller.computed_torque_kp={kp_a}", f"controller.computed_torque_kd={kd_a}"))
    assert sim.returncode == 0, sim.stderr
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert summary["torque_source_joints"] == ["elbow"] and list(summary["gains"]) == ["shoulder"]
    assert any("no servo" in line and "elbow" in line for line in sim.stdout.splitlines()), sim.stdout
    inertia = apparent_inertia(TwoRods(), 4, [4])
    kp, kd = kp_a * inertia, kd_a * inertia
    stated = summary["torque_sources"]["gains"]["elbow"]
    assert stated["Kp_nm_per_rad"] == pytest.approx(kp, rel=1e-9) and stated["Kd_nm_s_per_rad"] == pytest.approx(
        kd, rel=1e-9)
    log = read_csv(tmp_path / "sim" / "log.csv")
    tau, q, qd = (np.asarray(log[c]) for c in ("tau_elbow", "q_elbow", "qd_elbow"))
    q_ref, qd_ref = np.asarray(log["q_ref_elbow"]), np.asarray(log["qd_ref_elbow"])
    law = kp * (q_ref[:-1] - q[1:]) + kd * (qd_ref[:-1] - qd[1:])
    assert np.abs(tau).max() > 1e-3  # the joint was driven
    assert np.abs(tau[1:] - law).max() <= 1e-12 * np.abs(tau).max()
    assert np.isnan(log["current_elbow"]).all() and "current_elbow" in summary["unmeasured"]
    assert summary["joint_tracking_error_rms_deg"] < 0.5
    assert summary["com_drift_m"] < 1e-5  # the closed loop's bound in tests/test_your_own_arm.py


def test_under_computed_torque_the_unservoed_joint_takes_the_schemes_torque_in_newton_metres(arm, tmp_path):
    """The scheme's command entry for the elbow is its torque (N m, unclipped) and reaches the joint unchanged
    (ideal sensors, no bus: the applied torque equals the command row by row); the scheme tracks."""
    from idse.report.logs import read_csv

    _, scenario, _ = arm
    sim = call_idse("simulate", str(scenario), "--out", str(tmp_path / "sim"), *_sets(
        *QUICK, "duration_s=2", "settle_s=0.2", "instrumentation.enabled=false", "controller.scheme=computed_torque"))
    assert sim.returncode == 0, sim.stderr
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert summary["torque_source_joints"] == ["elbow"] and "computed torque" in summary["torque_sources"]["law"]
    log = read_csv(tmp_path / "sim" / "log.csv")
    tau, cmd = np.asarray(log["tau_elbow"]), np.asarray(log["cmd_elbow"])
    assert np.abs(tau).max() > 1e-4 and np.array_equal(tau, cmd)
    assert summary["joint_tracking_error_rms_deg"] < 0.1


def test_momentum_stays_zero_under_the_torque_source_to_the_built_in_arms_tolerance(arm):
    """As ``tests/test_physics.py`` for the Table 1 arm: continuous plant, RK5 at 1e-12, from rest, sine torques on
    both joints through ``systems.torque_source.add_split_actuators`` (the elbow's torque source; the shoulder's
    servo block stood in for by a unit gain, since Drake's symbolic blocks cannot sit beside a continuous plant):
    linear and angular momentum stay within 1e-9 of the run's momentum scale, and the torque the elbow receives is
    the commanded sine exactly."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, MatrixGain

    from models.configurations import load_parameters
    from systems.comm import BlockPorts
    from systems.motor import add_motorized_plant_to_builder
    from systems.torque_source import add_split_actuators, joint_split
    from tests.test_physics import SineTorques, assert_momentum_stays_zero

    folder, _, _ = arm
    params = load_parameters("all_joints", folder / "arm.params.yaml")
    builder = DiagramBuilder()
    handles, _, servos = add_motorized_plant_to_builder(builder, params, 0.0)
    plant = handles.plant
    servoed, torque = joint_split(params, handles.joint_names)
    assert list(servoed) == [0] and list(torque) == [1] and len(servos) == 1
    def stand_in(sub):
        gain = builder.AddSystem(MatrixGain(np.eye(len(sub.joint_names))))
        return BlockPorts({"goal": gain.get_input_port()}, {name: gain.get_output_port() for name in (
            "torque", "current", "voltage")})

    split = add_split_actuators(builder, handles, servoed, torque, stand_in, "goal", "voltage")
    amplitude, omega, phase = np.array([0.5, 0.3]), np.array([2.0, 3.0]), np.array([0.0, 0.5])
    source = builder.AddSystem(SineTorques(amplitude, omega, phase))  # joint torques, N m
    for port in split["targets"]:
        builder.Connect(source.get_output_port(), port)
    applied = LogVectorOutput(split["torque"], builder, 0.01)
    simulator = Simulator(builder.Build())
    pctx = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(pctx, handles.positions(np.array([0.1, -0.2, 0.3]), np.array([0.0, 0.0])))
    assert_momentum_stays_zero(simulator, plant, pctx, reach_m=1.0)  # the rods reach 0.95 m from the origin at most
    log = applied.FindLog(simulator.get_context())
    want = amplitude[1] * np.sin(omega[1] * log.sample_times() + phase[1])
    assert np.abs(log.data()[0] - want).max() <= 1e-15


def test_identify_recovers_the_viscous_friction_of_a_joint_without_a_servo_from_its_logged_torques(arm, tmp_path):
    """A simulation of the arm with the elbow's viscous friction at a value chosen here (0.08 N m s/rad, the model
    has none), replayed from its logged commands (the shoulder's goal positions, the elbow's torques in N m): the
    fit recovers the chosen value and its interval holds it; the written parameter file keeps the elbow servo-less."""
    folder, scenario, _ = arm
    true = yaml.safe_load((folder / "arm.params.yaml").read_text())
    true["joints"]["elbow"]["viscous_friction"] = 0.08
    (tmp_path / "true.params.yaml").write_text(yaml.safe_dump(true))
    (tmp_path / "two.urdf").write_text((folder / "two.urdf").read_text())
    run = tmp_path / "run"
    sim = call_idse("simulate", str(scenario), "--out", str(run), "--quiet", *_sets(
        *QUICK, *GAINS, "duration_s=2", "settle_s=0.5", f"params_file={tmp_path / 'true.params.yaml'}"))
    assert sim.returncode == 0, sim.stderr
    fit = call_idse("identify", str(run), "--params", str(folder / "arm.params.yaml"), "--fit",
                    "joints.elbow.viscous_friction", "--params-out", str(tmp_path / "ident.yaml"), "--quiet")
    assert fit.returncode == 0, fit.stderr
    report = json.loads((tmp_path / "ident_identify" / "identify.json").read_text())
    (elbow,) = report["parameters"]
    lo, hi = elbow["interval_95"]
    assert elbow["estimate"] == pytest.approx(0.08, rel=0.01) and lo <= 0.08 <= hi, elbow
    written = yaml.safe_load((tmp_path / "ident.yaml").read_text())["joints"]["elbow"]
    assert written["servo"] == "none" and written["viscous_friction"] == pytest.approx(elbow["estimate"])


def test_a_parameter_file_with_no_servo_at_all_simulates(arm, tmp_path):
    folder, scenario, _ = arm
    params = yaml.safe_load((folder / "arm.params.yaml").read_text())
    params["joints"]["shoulder"] = {"servo": "none"}
    (tmp_path / "arm.params.yaml").write_text(yaml.safe_dump(params | {"robot": dict(
        params["robot"], file=str(folder / "two.urdf"))}))
    data = yaml.safe_load(Path(scenario).read_text())
    (tmp_path / "arm.yaml").write_text(yaml.safe_dump(data | {"params_file": "arm.params.yaml"}))
    sim = call_idse("simulate", str(tmp_path / "arm.yaml"), "--out", str(tmp_path / "sim"),
                    *_sets(*QUICK, "duration_s=2", "settle_s=0.2"))
    assert sim.returncode == 0, sim.stderr
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert summary["torque_source_joints"] == ["shoulder", "elbow"] and summary["gains"] == {}
    assert summary["joint_tracking_error_rms_deg"] < 0.5 and summary["com_drift_m"] < 1e-5


def test_tune_tunes_the_servoed_joint_and_states_the_joint_pd_of_the_other(arm):
    _, scenario, _ = arm
    result = call_idse("tune", str(scenario), "--json", "--no-verify")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert list(data["joints"]) == ["shoulder"] and data["torque_source_joints"] == ["elbow"]
    inertia = apparent_inertia(TwoRods(), 4, [4])
    assert data["torque_source_pd"]["elbow"]["Kp"] == pytest.approx(100.0 * inertia, rel=1e-9)
    assert "scenario's joint PD" in data["torque_source_note"]


@pytest.mark.parametrize("command", ["hardware run", "hardware run --both", "hardware check", "emulate"])
def test_the_hardware_side_refuses_a_joint_without_a_servo_in_one_line(arm, tmp_path, command):
    _, scenario, _ = arm
    out = tmp_path / "hw"
    args = {"hardware run": ["hardware", "run", str(scenario), "--port", "/dev/null", "--out", str(out)],
            "hardware run --both": ["hardware", "run", str(scenario), "--port", "/dev/null", "--both", "--out",
                                    str(out)],
            "hardware check": ["hardware", "check", str(scenario), "--port", "/dev/null"],
            "emulate": ["emulate", str(scenario)]}[command]
    result = call_idse(*args)
    error_line(result, "joint 'elbow' has no servo", "every joint")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_dry_friction_on_a_joint_without_a_servo_is_refused_in_one_line(arm, tmp_path):
    folder, scenario, _ = arm
    params = yaml.safe_load((folder / "arm.params.yaml").read_text())
    params["joints"]["elbow"]["coulomb_friction"] = 0.05
    (tmp_path / "arm.params.yaml").write_text(yaml.safe_dump(params | {"robot": dict(
        params["robot"], file=str(folder / "two.urdf"))}))
    data = yaml.safe_load(Path(scenario).read_text())
    (tmp_path / "arm.yaml").write_text(yaml.safe_dump(data | {"params_file": "arm.params.yaml"}))
    result = call_idse("simulate", str(tmp_path / "arm.yaml"), "--out", str(tmp_path / "sim"))
    error_line(result, "joints.elbow.coulomb_friction", "without a servo")
    assert not (tmp_path / "sim").exists()
