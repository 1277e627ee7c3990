"""`idse campaign`: trials from a typed file, per-trial records, resume after a kill, determinism, bad input."""

import json
import os
import signal
import subprocess
import time

import pytest

from tests.conftest import IDSE, REPO, assert_one_line_error, run_idse

GAINS = ["controller.gains.kp=[72.5,56.9]", "controller.gains.ki=[5.8,4.5]", "controller.gains.kd=[2.5,2.2]"]


def campaign_file(folder, name="tiny", levels=(0.0, 1.0, 3.0), trials=2, duration=1.0, extra="",
                  metrics="tracking_ee_m_rms, tracking_joint_deg_rms, power_mean_w"):
    path = folder / f"{name}.yaml"
    overrides = ", ".join(repr(o) for o in [f"duration_s={duration}", "disturbances.pulse_start_s=0.2", *GAINS])
    path.write_text(f"""name: {name}
scenario: {REPO / 'scenarios' / 'case_study.yaml'}
overrides: [{overrides}]
factors:
  - path: disturbances.base_force_n
    levels: [{', '.join(map(str, levels))}]
trials_per_level: {trials}
seed: 3
metrics: [{metrics}]
{extra}""")
    return path


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("campaign")
    out = root / "out"
    proc = run_idse("campaign", str(campaign_file(root)), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_a_disturbance_sweep_writes_one_record_per_trial_a_table_and_plots(sweep):
    out, proc = sweep
    records = [json.loads(p.read_text()) for p in sorted((out / "trials").glob("*.json"))]
    assert len(records) == 6
    assert len({r["seed"] for r in records}) == 6
    for r in records:
        assert "scenario_yaml" in r and f"seed: {r['seed']}" in r["scenario_yaml"]
    # One build served every trial: the force level is a context parameter.
    assert sum(r["built"] for r in records) == 1
    lines = (out / "results.csv").read_text().splitlines()
    assert len(lines) == 7 and "disturbances.base_force_n" in lines[0]
    for metric in ("tracking_ee_m_rms", "tracking_joint_deg_rms", "power_mean_w"):
        assert (out / f"plot_{metric}.png").stat().st_size > 0
    assert "%" in proc.stderr  # the progress bar


def test_tracking_error_grows_with_the_disturbance_level(sweep):
    out, _ = sweep
    summary = json.loads((out / "summary.json").read_text())
    ee = sorted((r["disturbances.base_force_n"], r["mean"]) for r in summary if r["metric"] == "tracking_ee_m_rms")
    means = [m for _, m in ee]
    assert means[0] < means[1] < means[2]
    # The confidence band holds the mean.
    for r in summary:
        if r["n"] > 1 and r["sd"] > 0:
            assert r["ci_low"] < r["mean"] < r["ci_high"]


def test_the_same_seed_gives_the_same_trial_bit_for_bit(sweep):
    from idse.campaign import trial as trial_module
    from idse.campaign.spec import expand_trials, load_campaign

    out, _ = sweep
    spec, scenario = load_campaign(out.parent / "tiny.yaml")
    trials = expand_trials(spec, scenario)
    again = trial_module.run_trial(trials[3])  # built here, in this process
    recorded = json.loads((out / "trials" / f"{trials[3]['id']}.json").read_text())
    assert again["metrics"]["tracking_ee_m_rms"] == recorded["metrics"]["tracking_ee_m_rms"]
    twice = trial_module.run_trial(trials[3])  # the cached build, a fresh context
    assert not twice["built"]
    for key, value in again["metrics"].items():
        if not key.startswith("controller_step_time"):
            assert twice["metrics"][key] == value, key


def test_a_killed_campaign_resumes_without_redoing_or_losing_trials(tmp_path):
    path = campaign_file(tmp_path, name="killme", levels=(0.0, 1.0, 2.0), trials=4, duration=1.0)
    out = tmp_path / "out"
    proc = subprocess.Popen([str(IDSE), "campaign", str(path), "--out", str(out), "--quiet"], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            done = list((out / "trials").glob("*.json")) if (out / "trials").is_dir() else []
            if len(done) >= 2 or proc.poll() is not None:
                break
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    before = {p.name: p.read_bytes() for p in (out / "trials").glob("*.json")}
    assert 2 <= len(before) < 12, "the campaign must be killed mid-way"
    assert not list((out / "trials").glob("*.part"))
    resumed = run_idse("campaign", str(path), "--out", str(out), "--json", "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    result = json.loads(resumed.stdout)
    assert result["resumed"] == len(before) and result["ran"] == 12 - len(before)
    after = {p.name: p.read_bytes() for p in (out / "trials").glob("*.json")}
    assert len(after) == 12
    assert all(after[name] == data for name, data in before.items())  # nothing redone


def test_unknown_factor_is_a_one_line_error(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("factors:\n  - path: disturbances.bogus\n    levels: [1.0]\n")
    proc = run_idse("campaign", str(path), "--out", str(tmp_path / "o"))
    assert_one_line_error(proc, "factors[0].path", "disturbances.bogus")
    assert proc.returncode == 2 and not (tmp_path / "o").exists()


def test_unreachable_scheduler_is_a_one_line_error(tmp_path):
    path = campaign_file(tmp_path, trials=1, levels=(0.0,))
    proc = run_idse("campaign", str(path), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9")
    assert_one_line_error(proc, "--scheduler", "127.0.0.1:9")
    assert proc.returncode == 2


def test_a_two_scheme_campaign_on_two_processes_reports_the_eq7_comparison(tmp_path):
    from scipy import stats

    path = campaign_file(tmp_path, name="schemes", levels=(1.0,), trials=3, duration=0.6,
                         extra="schemes: [firmware_pid, digital_pid]\n",
                         metrics="tracking_ee_m_rms, tracking_joint_deg_rms, power_mean_w, controller_step_time_mean_s")
    out = tmp_path / "out"
    proc = run_idse("campaign", str(path), "--out", str(out), "--workers", "2", "--quiet")
    assert proc.returncode == 0, proc.stderr
    rows = json.loads((out / "scheme_comparison.json").read_text())
    assert {r["metric"] for r in rows} == {"tracking_ee_m_rms", "tracking_joint_deg_rms", "power_mean_w",
                                           "controller_step_time_mean_s"}
    records = [json.loads(p.read_text()) for p in (out / "trials").glob("*.json")]
    assert sorted(r["scheme"] for r in records) == ["digital_pid"] * 3 + ["firmware_pid"] * 3
    row = next(r for r in rows if r["metric"] == "tracking_joint_deg_rms")
    a = [r["metrics"]["tracking_joint_deg_rms"] for r in records if r["scheme"] == row["scheme_a"]]
    b = [r["metrics"]["tracking_joint_deg_rms"] for r in records if r["scheme"] == row["scheme_b"]]
    assert row["t"] == pytest.approx(abs(stats.ttest_ind(a, b).statistic))
    assert "t_crit" in proc.stdout
    # A trial run on a worker process equals the same trial run here.
    from idse.campaign.trial import run_trial

    remote = min(records, key=lambda r: r["index"])
    trial = {k: remote[k] for k in ("id", "index", "seed", "replicate", "levels", "scheme", "overrides",
                                    "scenario_path")}
    local = run_trial(trial)
    for key, value in local["metrics"].items():
        if not key.startswith("controller_step_time"):
            assert remote["metrics"][key] == value, key


def test_a_base_force_pulse_changes_the_systems_momentum_by_its_impulse():
    """No other horizontal external force acts on the floating arm, so its CoM, at rest before, moves after a
    pulse F for w seconds at the speed F w / M: at time T it has moved F w / M (T - t0 - w / 2)."""
    import numpy as np

    from diagrams.disturbances import disturbance_parameters
    from diagrams.run import build_run, initialize, run_log, simulate
    from diagrams.scenario import load_scenario

    t0, w, force, end = 0.2, 0.1, 3.0, 0.6
    scenario = load_scenario(None, [f"duration_s={end}", *GAINS, "disturbances.enabled=true",
                                    f"disturbances.base_force_n={force}", f"disturbances.pulse_start_s={t0}",
                                    f"disturbances.pulse_duration_s={w}", "disturbances.seed=11"])
    run = build_run(scenario)
    initialize(run)
    simulate(run)
    log = run_log(run)
    plant = run.station.plant
    mass = plant.CalcTotalMass(plant.CreateDefaultContext())
    fx, fy = disturbance_parameters(scenario.disturbances, 2)[:2]
    assert np.hypot(fx, fy) == pytest.approx(force)
    moved = np.array([log["com_x"][-1] - log["com_x"][0], log["com_y"][-1] - log["com_y"][0]])
    expected = np.array([fx, fy]) * w / mass * (log.t[-1] - t0 - w / 2)
    # The 1 ms plant step places the pulse edges to within a step.
    assert moved == pytest.approx(expected, rel=0.03, abs=1e-5)


def test_mass_and_inertia_errors_scale_each_body_about_its_own_com():
    import numpy as np

    from diagrams.disturbances import apply_model_errors, moving_bodies
    from diagrams.scenario import ModelErrorSettings
    from models.configurations import load_parameters
    from models.plant import make_plant

    plant = make_plant(load_parameters("case_study")).plant
    ctx = plant.CreateDefaultContext()
    apply_model_errors(plant, ctx, ModelErrorSettings(mass_scale=1.3, inertia_scale=0.7))
    bodies = moving_bodies(plant)
    assert len(bodies) >= 3
    for body in bodies:
        m0, c0 = body.default_mass(), body.default_com()
        I0 = body.default_rotational_inertia().CopyToFullMatrix3()
        M = body.CalcSpatialInertiaInBodyFrame(ctx)
        assert M.get_mass() == pytest.approx(1.3 * m0)
        assert M.get_com() == pytest.approx(c0)
        # Parallel axis theorem by hand: I_Bo = I_cm + m (|c|^2 E - c c^T).
        shift = lambda m, c: m * (c @ c * np.eye(3) - np.outer(c, c))  # noqa: E731
        I_cm0 = I0 - shift(m0, c0)
        I_new = M.CalcRotationalInertia().CopyToFullMatrix3()
        assert I_new == pytest.approx(1.3 * 0.7 * I_cm0 + shift(1.3 * m0, c0), abs=1e-12)
