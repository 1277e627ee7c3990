"""`idse compare` (Table 2) and `idse stats ttest` as a user runs them, on real simulation run folders."""

import json
import subprocess

import numpy as np
import pytest
from scipy import stats

from idse.report.logs import read_csv, write_csv
from models.errors import IdseError
from models.runlog import RunLog
from tests.conftest import IDSE, REPO, assert_one_line_error, run_idse

FAST = ["--quiet", "--set", "duration_s=1.0", "--set", "outputs.plots=false", "--set", "outputs.replay=false",
        "--set", "outputs.diagram_svg=false", "--set", "controller.gains.kp=[72.5,56.9]",
        "--set", "controller.gains.ki=[5.8,4.5]", "--set", "controller.gains.kd=[2.5,2.2]"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two simulation run folders of the case study differing in seed and joint torque noise (run in parallel)."""
    root = tmp_path_factory.mktemp("compare")
    procs = []
    for k, noise in enumerate((0.0, 0.05)):
        out = root / f"run{k}"
        procs.append((out, subprocess.Popen(
            [str(IDSE), "simulate", "scenarios/case_study.yaml", "--out", str(out), *FAST, "--set", f"seed={k}",
             "--set", "disturbances.enabled=true", "--set", f"disturbances.joint_torque_noise_nm={noise}"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
    for _out, p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    return root, [out for out, _ in procs]


def idse_mode_folder(root, hardware, sim):
    """An IDSE-mode run folder assembled from two simulation logs: hardware series under the plain names, the
    simulation's under sim_ names, mode 'both' (the layout the hardware station writes)."""
    a, b = read_csv(hardware / "log.csv"), read_csv(sim / "log.csv")
    cols = dict(a.columns)
    cols.update({f"sim_{n}": v for n, v in b.columns.items() if n != "t"})
    folder = root / "both"
    folder.mkdir(exist_ok=True)
    write_csv(RunLog(cols, a.joint_names, {"mode": "both"}), folder / "log.csv")
    (folder / "summary.json").write_text(json.dumps({"mode": "both"}))
    (folder / "scenario.yaml").write_text((hardware / "scenario.yaml").read_text())
    return folder


def test_compare_of_two_runs_gives_table2_rows_matching_an_independent_t(runs, tmp_path):
    root, (r0, r1) = runs
    proc = run_idse("compare", str(r0), str(r1), "--json", "--out", str(tmp_path / "cmp"))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    rows = {r["key"]: r for r in report["rows"]}
    assert {"joint_joint1", "joint_joint3", "base_yaw", "base_x", "base_y", "ee_x", "ee_y"} <= set(rows)
    # Recompute the joint 1 row from the two logs with scipy: differences in deg, delta one encoder count.
    d = (read_csv(r0 / "log.csv")["q_joint1"] - read_csv(r1 / "log.csv")["q_joint1"]) * 180 / np.pi
    row = rows["joint_joint1"]
    assert row["delta"] == pytest.approx(360 / 4096)
    n = len(d)
    sp = np.sqrt((n - 1) * np.var(d, ddof=1) / (2 * n - 2))
    assert row["t"] == pytest.approx((abs(d.mean()) - 360 / 4096) / (sp * np.sqrt(2 / n)))
    assert row["t_crit"] == pytest.approx(stats.t.ppf(0.9, 2 * n - 2))
    assert row["significant"] == (row["t"] > row["t_crit"])
    # Base x delta is one camera pixel: 2 h tan(fov/2) / width = 2 * 2.5 * tan(31 deg) / 640 m, in mm.
    assert rows["base_x"]["delta"] == pytest.approx(2 * 2.5 * np.tan(np.radians(31)) / 640 * 1000)
    for name in ("table2.csv", "table2.json", "table2.png"):
        assert (tmp_path / "cmp" / name).stat().st_size > 0


def test_compare_of_an_idse_mode_run_compares_its_two_series(runs):
    from idse.commands.compare import build_report

    root, (r0, r1) = runs
    folder = idse_mode_folder(root, r1, r0)
    proc = run_idse("compare", str(folder))
    assert proc.returncode == 0, proc.stderr
    assert "Joint 1" in proc.stdout and "End-effector Y" in proc.stdout and "(hardware)" in proc.stdout
    one = build_report(str(folder), None, 0.1)
    two = build_report(str(r1), str(r0), 0.1)
    assert [r["t"] for r in one["rows"]] == pytest.approx([r["t"] for r in two["rows"]])
    # The two series are two different runs: their metrics differ.
    assert one["metrics_a"]["tracking_joint_deg_rms"] != one["metrics_b"]["tracking_joint_deg_rms"]


def test_logs_of_different_rates_are_resampled_with_a_warning(runs, tmp_path):
    root, (r0, r1) = runs
    coarse = tmp_path / "coarse"
    coarse.mkdir()
    log = read_csv(r1 / "log.csv")
    write_csv(RunLog({n: v[::2] for n, v in log.columns.items()}, log.joint_names), coarse / "log.csv")
    (coarse / "scenario.yaml").write_text((r1 / "scenario.yaml").read_text())
    proc = run_idse("compare", str(r0), str(coarse), "--json")
    assert proc.returncode == 0, proc.stderr
    assert "resampled" in proc.stderr
    assert json.loads(proc.stdout)["warnings"]


def test_compare_bad_alpha_is_one_line_and_writes_nothing(runs, tmp_path):
    from idse.commands.compare import build_report

    root, (r0, r1) = runs
    assert_one_line_error(run_idse("compare", str(r0), str(r1), "--alpha", "1.5", "--out", str(tmp_path / "o")),
                          "--alpha")
    assert not (tmp_path / "o").exists()
    with pytest.raises(IdseError, match="--alpha"):
        build_report(str(r0), str(r1), 0.0)


def test_compare_of_a_plain_run_alone_or_a_missing_folder_is_one_line(runs, tmp_path):
    from idse.commands.compare import build_report

    root, (r0, r1) = runs
    assert_one_line_error(run_idse("compare", str(r0)), "IDSE-mode")
    with pytest.raises(IdseError, match="not a run folder"):
        build_report(str(tmp_path / "nope"), str(r0), 0.1)


def test_stats_ttest_json_keys_and_scipy_agreement(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    xa, xb = [1.0, 2.0, 3.0, 4.0, 2.5], [2.0, 3.5, 4.0, 6.0, 7.0, 5.0]
    a.write_text("x\n" + "\n".join(map(str, xa)) + "\n")
    b.write_text("x,other\n" + "\n".join(f"{v},0" for v in xb) + "\n")
    proc = run_idse("stats", "ttest", str(a), str(b), "--column", "x", "--delta", "0", "--json")
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert {"t", "t_crit", "df", "mean_a", "mean_b", "pooled_sd", "significant"} <= set(res)
    assert res["t"] == pytest.approx(abs(stats.ttest_ind(xa, xb).statistic))
    assert res["df"] == 9


@pytest.mark.parametrize("extra, needle", [
    (["--column", "nope", "--delta", "0"], "no column 'nope'"),
    (["--column", "x", "--delta", "-1"], "--delta"),
    (["--column", "x", "--delta", "0", "--alpha", "2"], "--alpha"),
    (["--column", "one", "--delta", "0"], "at least 2"),
])
def test_stats_ttest_bad_input_is_one_line(tmp_path, extra, needle):
    a = tmp_path / "a.csv"
    a.write_text("x,one\n1,5\n2,\n3,\n")
    assert_one_line_error(run_idse("stats", "ttest", str(a), str(a), *extra), needle)


def test_compare_of_an_idse_mode_run_on_the_emulator_prints_table2(tmp_path):
    """`idse hardware run --both` on the emulator, then `idse compare` of its folder: the joints are compared
    (the hardware without a camera has no base pose, so those rows are left out)."""
    from tests.emulated_arm import emulator_for, finish, start_run

    emu = emulator_for()
    try:
        code, _, err = finish(start_run(emu, tmp_path / "run", "--both", duration=1.5))
    finally:
        emu.stop()
    assert code == 0, err
    proc = run_idse("compare", str(tmp_path / "run"), "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    rows = {r["key"]: r for r in report["rows"]}
    assert set(rows) == {"joint_joint1", "joint_joint3"}
    log = read_csv(tmp_path / "run" / "log.csv")
    d = (log["q_joint3"] - log["sim_q_joint3"]) * 180 / np.pi
    assert rows["joint_joint3"]["n"] == np.sum(np.isfinite(d))
    assert rows["joint_joint3"]["mean"] == pytest.approx(np.nanmean(d))
    table = run_idse("compare", str(tmp_path / "run"))
    assert "(hardware)" in table.stdout and "Joint 3" in table.stdout


def test_resampling_onto_a_common_time_base_is_exact_for_a_linear_signal_and_refuses_disjoint_logs():
    from idse.analysis.table2 import common_time_base

    ta, tb = np.arange(0, 2.0001, 0.01), np.arange(0, 1.5001, 0.004)
    a = RunLog({"t": ta, "q_joint1": 2 * ta}, ["joint1"])
    b = RunLog({"t": tb, "q_joint1": 2 * tb + 1}, ["joint1"])
    warnings = []
    t, la, lb = common_time_base(a, b, warnings.append)
    assert t[-1] == pytest.approx(1.5) and len(warnings) == 1 and "resampled" in warnings[0]
    assert np.allclose(lb["q_joint1"] - la["q_joint1"], 1.0)
    late = RunLog({"t": ta + 1.8, "q_joint1": ta}, ["joint1"])
    with pytest.raises(IdseError, match="hardly overlap"):
        common_time_base(a, late)
