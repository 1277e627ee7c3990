"""``idse tune`` end to end in a subprocess: JSON keys, output files, one-line errors for bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

IDSE = [sys.executable, "-m", "idse.cli", "tune"]
ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*IDSE, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_tune_writes_json_and_plot_with_the_documented_keys(tmp_path):
    out = tmp_path / "out"
    proc = _run("--json", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert set(data["joints"]) == {"joint1", "joint3"}
    for joint in data["joints"].values():
        for key in ("Kp", "Ki", "Kd", "omega_n", "zeta", "K", "I_eff", "b_eff", "overshoot", "settling_time_s",
                    "rise_time_s", "peak_current_a", "phase_margin_deg", "firmware_registers", "nonlinear"):
            assert key in joint
        assert set(joint["firmware_registers"]) == {"P", "I", "D"}
        assert all(isinstance(v, int) and 0 <= v <= 254 for v in joint["firmware_registers"].values())
        assert {"overshoot_percent", "settling_time_s", "peak_current_a"} <= set(joint["nonlinear"])
    assert json.loads((out / "tuning.json").read_text()) == data
    assert (out / "step_response.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != ".idse-manifest.json"]


def _one_line_error(proc: subprocess.CompletedProcess, *words: str) -> None:
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for w in words:
        assert w in lines[0]


def test_locked_joint_is_a_one_line_error_naming_it():
    _one_line_error(_run("--joint", "joint2", "--no-verify"), "joint2", "locked")


@pytest.mark.parametrize("yaml_text, words", [
    ("criteria:\n  overshoot_percent: -5\n", ("criteria.overshoot_percent",)),
    ("criteria:\n  settling_time_s: 0\n", ("criteria.settling_time_s",)),
    ("gains:\n  joint1: {Kp: -2.0, Ki: 0.0, Kd: 1.0}\n", ("gains.joint1.Kp",)),
    ("step_rad: 0.1\nstep_size: 3\n", ("step_size", "unknown key")),
    ("joints: [joint2]\n", ("joint2", "locked")),
])
def test_bad_spec_is_a_one_line_error_naming_the_field(tmp_path, yaml_text, words):
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml_text)
    _one_line_error(_run(str(spec), "--no-verify"), *words)


def test_strict_best_effort_exits_1_when_a_criterion_is_missed(tmp_path):
    # Joint 1 cannot rise in 0.35 s with Kd held to 0.65 V s/rad (its damping comes from the motor alone).
    spec = tmp_path / "spec.yaml"
    spec.write_text("joints: [joint1]\nmax_kd: 0.65\n")
    proc = _run(str(spec), "--no-verify", "--strict", "--best-effort")
    assert proc.returncode == 1, proc.stderr
    assert "all criteria met: NO" in proc.stdout


def test_impossible_criterion_is_a_one_line_error_and_writes_nothing(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text("joints: [joint3]\ncriteria: {rise_time_s: 0.001, settling_time_s: 0.002}\n")
    out = tmp_path / "out"
    _one_line_error(_run(str(spec), "--no-verify", "--out", str(out)), "rise_time_s")
    assert not out.exists()
