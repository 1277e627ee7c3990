"""The error contract on the inputs that broke it (issue 10): one stderr line naming the field, exit 2, nothing
written, in bounded time; engine and plugin failures as one line; --json prints JSON only; honest defaults."""

import json
import math
import re
import time

import pytest

from tests.cli_inprocess import call_idse, error_line
from tests.conftest import REPO, run_idse

CASE = str(REPO / "scenarios" / "case_study.yaml")
QUIET = ["--quiet", "--set", "outputs.plots=false", "--set", "outputs.replay=false", "--set",
         "outputs.diagram_svg=false"]

# (override, the field the one line must name) -- every one of these ran for minutes, crashed or exited 0.
HOSTILE_OVERRIDES = [
    ("trajectory.duration_s=1e4", "trajectory.duration_s"),
    ("duration_s=1e9", "duration_s"),
    ("settle_s=1e9", "settle_s"),
    ("trajectory.integration_step_s=1e-7", "trajectory.integration_step_s"),
    ("outputs.log_period_s=1e-9", "outputs.log_period_s"),
    ("tuning.horizon_s=1e6", "tuning.horizon_s"),
    ("instrumentation.bus.command_delay_samples=100000000", "instrumentation.bus.command_delay_samples"),
    ("trajectory.sample_period_s=1e-9", "trajectory.sample_period_s"),
    ("duration_s=.nan", "duration_s"),
    ("settle_s=.nan", "settle_s"),
    ("settle_s=.inf", "settle_s"),
    ("instrumentation.camera.width_px=0", "instrumentation.camera.width_px"),
    ("instrumentation.camera.latency_s=.nan", "instrumentation.camera.latency_s"),
    ("instrumentation.camera.width_px=-640", "instrumentation.camera.width_px"),
    ("instrumentation.camera.noise_px=-1", "instrumentation.camera.noise_px"),
    ("instrumentation.camera.horizontal_fov_deg=720", "instrumentation.camera.horizontal_fov_deg"),
    ("instrumentation.imu.gyro_sensitivity_lsb_per_dps=0", "instrumentation.imu.gyro_sensitivity_lsb_per_dps"),
    ("trajectory.preview.air_supply_s=-1", "trajectory.preview.air_supply_s"),
    ("trajectory.correction_gain=1e12", "trajectory.correction_gain"),
    ("trajectory.correction_gain=500", "trajectory.correction_gain"),  # within range, unstable with the RK4 step
    ("tuning.samples=[[.nan, 0.0]]", "tuning.samples[0]"),
    ("trajectory.path.center=[.nan, 0.0]", "trajectory.path.center"),  # was reported as path.sweep
    ("trajectory.base.rotation=.nan", "trajectory.base.rotation"),  # was reported as a singular GJM
    ("tuning.criteria.overshoot_percent=-5", "tuning.criteria.overshoot_percent"),  # the tuning. prefix
    ("controller.gains.kp=[60.0, -1.0]", "controller.gains.kp[1]"),
    ("controller.period_s=-0.001", "controller.period_s"),
    ("seed=-1", "seed"),
    ("name=", "--set name"),
]


@pytest.mark.parametrize("override, field", HOSTILE_OVERRIDES, ids=[o for o, _ in HOSTILE_OVERRIDES])
def test_hostile_override_is_one_line_naming_the_field_fast_and_writes_nothing(override, field, tmp_path):
    out = tmp_path / "out"
    start = time.perf_counter()
    result = call_idse("simulate", CASE, "--out", str(out), "--quiet", "--set", override, cwd=tmp_path)
    line = error_line(result, f"{field}:" if not field.startswith("--") else field)
    assert time.perf_counter() - start < 15.0
    assert "float64" not in line and "array(" not in line  # values shown as typed
    assert list(tmp_path.iterdir()) == []


def test_the_limit_message_says_how_to_go_past_it(tmp_path):
    line = error_line(call_idse("simulate", CASE, "--out", "o", "--set", "trajectory.duration_s=1000",
                                cwd=tmp_path), "trajectory.duration_s")
    assert "air supply" in line and "--allow-long" in line and "120" in line


def test_realtime_nan_is_refused():
    error_line(call_idse("simulate", CASE, "--out", "o", "--realtime", "nan"), "--realtime", "got nan")


@pytest.mark.parametrize("out", ["", " "])
def test_an_empty_out_is_an_error(out, tmp_path):
    error_line(call_idse("simulate", CASE, "--out", out, cwd=tmp_path), "--out: empty path")
    assert list(tmp_path.iterdir()) == []


FILES = {
    "binary": (b"\x00\x01\x02\xff\xfe binary", "not a UTF-8 text"),
    "utf16_bom": (b"\xff\xfe" + "name: x\n".encode("utf-16-le"), "byte 0xff at offset 0"),
    "duplicate_key": (b"settle_s: 1.0\nsettle_s: 2.0\n", "key 'settle_s' appears twice"),
    "list_root": (b"- 1\n- 2\n", "expected a mapping"),
    "scalar_root": (b"42\n", "expected a mapping"),
    "control_char": (b"name: a\x07b\n", "not allowed in YAML"),
    "huge_integer": (b"seed: " + b"9" * 40 + b"\n", "seed"),
    "deep_nesting": (b"[" * 5000 + b"]" * 5000, "malformed YAML"),
}


@pytest.mark.parametrize("case", list(FILES))
def test_a_hostile_scenario_file_is_one_line(case, tmp_path):
    data, needle = FILES[case]
    path = tmp_path / "s.yaml"
    path.write_bytes(data)
    error_line(call_idse("simulate", str(path), "--out", str(tmp_path / "o"), cwd=tmp_path), needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.yaml"]


@pytest.mark.parametrize("command", [("design", "--params"), ("model", "export", "--out", "m.sdf", "--params"),
                                     ("tune", "--no-verify", "--params")])
def test_a_parameter_file_starting_with_a_utf16_mark_is_one_line(command, tmp_path):
    params = tmp_path / "p.yaml"
    params.write_bytes(b"\xff\xfebase: {mass: 8.4}\n")
    error_line(call_idse(*command, str(params), cwd=tmp_path), "p.yaml", "not a UTF-8 text")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.yaml"]


def test_a_folder_given_as_a_scenario_is_one_line(tmp_path):
    error_line(call_idse("simulate", str(tmp_path), "--out", str(tmp_path / "o")), "is a folder")


PLAN_FILES = [
    ("search: {step_s: .nan}\n", "search.step_s"),
    ("search: {step_s: -0.05}\n", "search.step_s"),
    ("search: {step_s: 0}\n", "search.step_s"),
    ("search: {top: -1}\n", "search.top"),
    ("search: {lengths: []}\n", "search.lengths"),
    ("trajectory: {path: {kind: circle, center: [.nan, 0.0]}}\n", "trajectory.path.center"),
    ("trajectory: {duration_s: 1000}\n", "trajectory.duration_s"),  # the air supply, before any integration
    ("trajectory: {start_base: [0, 0]}\n", "trajectory.start_base"),
    ("params_file: nowhere.yaml\n", "params_file"),
]


@pytest.mark.parametrize("text, field", PLAN_FILES, ids=[f for _, f in PLAN_FILES])
def test_a_bad_plan_file_is_one_line_naming_the_field_before_any_work(text, field, tmp_path):
    (tmp_path / "plan.yaml").write_text(text)
    start = time.perf_counter()
    error_line(call_idse("plan", "plan.yaml", "--out", "o", "--search" if "search" in field else "--json",
                         cwd=tmp_path), f"{field}:")
    assert time.perf_counter() - start < 10.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.yaml"]


@pytest.mark.parametrize("text, field", [("horizon_s: 1.0e6\n", "horizon_s"),
                                         ("samples: [[.nan, 0.1]]\n", "samples[0]"),
                                         ("plant_time_step_s: 1e-9\n", "plant_time_step_s")])
def test_a_bad_tuning_file_is_one_line_naming_the_field(text, field, tmp_path):
    (tmp_path / "t.yaml").write_text(text)
    error_line(call_idse("tune", "t.yaml", "--out", "o", cwd=tmp_path), f"{field}:")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.yaml"]


# User plugin code: one line naming the plugin file, however it fails.

PLUGIN_HEAD = """
import numpy as np
from pydrake.systems.framework import LeafSystem
from systems.controllers import ControllerPorts, register_controller
"""


@pytest.mark.parametrize("code, needle", [
    ("import sys\nsys.exit(3)\n", "it called sys.exit(3)"),
    ("raise SystemExit\n", "sys.exit(None)"),
    ("1 / 0\n", "ZeroDivisionError"),
    ("from systems.controllers import register_controller\n"
     "def make(n):\n    raise RuntimeError('factory exploded')\nmake.command_mode = 'voltage'\n"
     "register_controller('mine', make)\n", "factory exploded"),
    ("from systems.controllers import register_controller\n"
     "def make(n):\n    raise SystemExit(5)\nmake.command_mode = 'voltage'\nregister_controller('mine', make)\n",
     "sys.exit(5)"),
])
def test_failing_plugin_code_is_one_line_naming_the_plugin_file(code, needle, tmp_path):
    (tmp_path / "mine.py").write_text(code)
    (tmp_path / "s.yaml").write_text("controller: {plugin: mine.py, scheme: mine}\nduration_s: 0.1\n")
    line = error_line(call_idse("simulate", "s.yaml", "--out", "o", *QUIET, cwd=tmp_path), "controller.plugin",
                      "mine.py", needle)
    assert re.search(r"line \d+", line), line
    assert not (tmp_path / "o").exists()


CALLBACK_PLUGIN = '''
import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from systems.controllers import INPUT_NAMES, OUTPUT_NAME, register_controller


class Fails(LeafSystem):
    command_mode = "voltage"

    def __init__(self, n, after_s=0.05, nan=0.0):
        super().__init__()
        for name in INPUT_NAMES:
            self.DeclareVectorInputPort(name, n)
        self.n, self.after_s, self.nan = n, after_s, nan
        self.DeclareVectorOutputPort(OUTPUT_NAME, n, self.calc)

    def calc(self, context, output):
        if context.get_time() > self.after_s:
            if self.nan:
                output.SetFromVector(np.full(self.n, np.nan))
                return
            raise KeyError("no such gain")
        output.SetFromVector(np.zeros(self.n))


register_controller("fails", Fails)
'''


def test_plugin_code_failing_during_the_run_is_one_line_naming_the_plugin(tmp_path):
    (tmp_path / "fails.py").write_text(CALLBACK_PLUGIN)
    (tmp_path / "s.yaml").write_text("controller: {plugin: fails.py, scheme: fails}\nduration_s: 0.2\n")
    error_line(call_idse("simulate", "s.yaml", "--out", "o", *QUIET, cwd=tmp_path), "controller.plugin: fails.py",
               "during the simulation", "KeyError")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fails.py", "s.yaml"]


def test_valid_input_whose_physics_diverges_is_one_line_with_exit_1(tmp_path):
    """NaN voltage reaches the plant: Drake stops the run; the line names the time and the likely field."""
    (tmp_path / "fails.py").write_text(CALLBACK_PLUGIN)
    (tmp_path / "s.yaml").write_text(
        "controller: {plugin: fails.py, scheme: fails, settings: {nan: 1.0, after_s: 0.05}}\nduration_s: 0.2\n")
    line = error_line(call_idse("simulate", "s.yaml", "--out", "o", *QUIET, cwd=tmp_path), "failed at t = 0.0",
                      "most likely controller.scheme='fails'", status=1)
    assert "NaN" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fails.py", "s.yaml"]


# Output folders and --json.

def test_a_run_leaves_a_folder_named_like_an_output_alone_and_says_why(tmp_path):
    out = tmp_path / "out"
    (out / "log.csv").mkdir(parents=True)
    (out / "log.csv" / "kept.txt").write_text("precious")
    error_line(call_idse("case-study", "--out", str(out), *QUIET, "--set", "duration_s=0.1"),
               "log.csv", "a folder that an earlier run did not write")
    assert (out / "log.csv" / "kept.txt").read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == ["log.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_folder_named_like_an_output_is_refused_before_the_simulation_runs(tmp_path):
    """The plugin fails during the run; with OUT/log.csv/ in the way, the folder is named first, so nothing ran."""
    (tmp_path / "fails.py").write_text(CALLBACK_PLUGIN)
    (tmp_path / "s.yaml").write_text("controller: {plugin: fails.py, scheme: fails}\nduration_s: 0.2\n")
    (tmp_path / "o" / "log.csv").mkdir(parents=True)
    line = error_line(call_idse("simulate", "s.yaml", "--out", "o", *QUIET, cwd=tmp_path), "log.csv",
                      "a folder that an earlier run did not write")
    assert "KeyError" not in line and "fails.py" not in line


def test_json_prints_json_only_on_stdout(tmp_path):
    result = call_idse("case-study", "--out", str(tmp_path / "o"), "--json", *QUIET, "--set", "duration_s=0.1")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary == json.loads((tmp_path / "o" / "summary.json").read_text())
    for argv in (["design", "--json"], ["tune", "--json", "--no-verify"]):
        result = call_idse(*argv)
        assert result.returncode == 0, result.stderr
        json.loads(result.stdout)


# Honest defaults: plain `idse tune` meets the criteria it reports.

def test_plain_tune_meets_every_criterion_it_reports_and_exits_0():
    result = call_idse("tune", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    c = data["criteria"]
    assert data["all_criteria_met"] is True
    for joint in data["joints"].values():
        nl = joint["nonlinear"]  # checked here against the criteria, not against the tuner's own flags
        assert nl["overshoot_percent"] <= c["overshoot_percent"]
        assert nl["rise_time_s"] <= c["rise_time_s"] and nl["settling_time_s"] <= c["settling_time_s"]
        assert joint["overshoot_percent"] <= c["overshoot_percent"]
        assert joint["phase_margin_deg"] >= c["phase_margin_deg"]


def test_tune_exits_1_by_default_when_a_loop_misses_a_criterion(tmp_path):
    # Given (not tuned) gains this soft cannot rise within 0.35 s: the linear analysis reports the miss.
    (tmp_path / "t.yaml").write_text("joints: [joint3]\ngains: {joint3: {Kp: 2.0, Ki: 0.0, Kd: 0.1}}\n")
    missed = call_idse("tune", "t.yaml", "--no-verify", "--best-effort", cwd=tmp_path)
    assert missed.returncode == 1 and "all criteria met: NO" in missed.stdout
    assert "misses a criterion" in missed.stderr
    assert call_idse("tune", "t.yaml", "--no-verify", "--best-effort", "--no-strict", cwd=tmp_path).returncode == 0


# Help texts.

def test_top_level_help_says_what_the_tool_is_for():
    text = call_idse("--help").stdout
    assert "air bearings" in text and "exit status" in text


def test_set_help_says_values_are_yaml():
    assert re.search(r"VALUE\s+is\s+YAML", call_idse("simulate", "--help").stdout)


def test_a_subcommands_usage_error_points_at_its_own_help():
    assert "(see idse plan --help)" in call_idse("plan", "--bogus").stderr
    assert "(see idse model export --help)" in call_idse("model", "export").stderr


def test_subcommand_metavars_match_the_readme():
    readme = (REPO / "README.md").read_text()
    rows = re.findall(r"^\| `idse ([a-z-]+)( [a-z]+)? ([^`]*)`", readme, re.M)
    mine = [r for r in rows if r[0] in ("model", "design", "plan", "tune", "simulate", "case-study")]
    assert len(mine) >= 6
    for command, action, rest in mine:
        usage = call_idse(command, *([action.strip()] if action else []), "--help").stdout
        for metavar in re.findall(r"\b([A-Z][A-Z_.]*(?:=[A-Z]+)?|FILE\.sdf)\b", rest):
            assert metavar in usage, (command, metavar)


def test_a_real_subprocess_keeps_the_contract(tmp_path):
    """The in-process runs above hold for the console command itself."""
    proc = run_idse("simulate", CASE, "--out", str(tmp_path / "o"), "--set", "settle_s=.nan", timeout=60)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "settle_s: must be" in proc.stderr
    assert not math.isnan(0.0) and list(tmp_path.iterdir()) == []


def test_sigterm_during_a_run_leaves_neither_the_folder_nor_its_staging(tmp_path):
    """SIGTERM unwinds like Ctrl-C: the staging folder beside --out is removed and --out never appears."""
    import os
    import signal
    import subprocess

    from tests.conftest import IDSE

    out = tmp_path / "run"
    proc = subprocess.Popen([str(IDSE), "case-study", "--out", str(out), "--quiet", "--set", "duration_s=3"], cwd=REPO,
                            env=dict(os.environ, MPLBACKEND="Agg"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not any(tmp_path.iterdir()):
        time.sleep(0.01)  # the staging folder appears once the run has been planned, tuned and built
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:  # finished before the signal: nothing to check
        pytest.skip("the run ended before SIGTERM arrived")
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    left = [p.name for p in tmp_path.iterdir()]
    # Nothing, or (signal held during the millisecond the files move in) the complete set; never a staging folder.
    assert left == [] or (left == ["run"] and (out / "summary.json").exists()), left
