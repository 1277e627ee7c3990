"""Scenario loading: typed YAML, overrides, and one-line errors for bad input."""

import pytest

from diagrams.scenario import Scenario, load_scenario, scenario_yaml
from models.errors import IdseError
from tests.conftest import REPO

EXAMPLES = sorted(p for p in (REPO / "scenarios").glob("*.yaml") if not p.name.startswith("campaign_"))
"""Example scenarios (campaign_*.yaml are campaign files, tested in tests/test_campaign.py)."""


def test_default_scenario_is_the_paper_case_study():
    s = load_scenario(None)
    assert s.config == "case_study"
    assert s.trajectory.mode == "ee"
    assert set(s.trajectory.start_joints) <= {"joint1", "joint3"}


def test_case_study_file_equals_the_built_in_default():
    assert scenario_yaml(load_scenario(REPO / "scenarios" / "case_study.yaml")) == scenario_yaml(load_scenario(None))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_resolved_scenario_yaml_reads_back_to_the_same_scenario(path, tmp_path):
    s = load_scenario(path)
    out = tmp_path / "scenario.yaml"
    out.write_text(scenario_yaml(s))
    assert load_scenario(out) == s


def test_set_override_reaches_nested_fields():
    s = load_scenario(None, ["duration_s=1.5", "instrumentation.bus.period_s=0.005", "trajectory.path.length=0.5"])
    assert (s.duration_s, s.instrumentation.bus.period_s, s.trajectory.path.length) == (1.5, 0.005, 0.5)


@pytest.mark.parametrize(
    "overrides, needle",
    [
        (["bogus=1"], "bogus"),
        (["controller.schem=digital_pid"], "controller.schem"),
        (["duration_s=soon"], "duration_s"),
        (["controller.scheme=magic"], "controller.scheme"),
        (["instrumentation.bus.period_s=0"], "instrumentation.bus.period_s"),
        (["controller.gains.kp=[-1, 2]"], "controller.gains.kp"),
        (["duration_s"], "--set"),
    ],
)
def test_bad_scenario_values_raise_one_line_naming_the_field(overrides, needle):
    with pytest.raises(IdseError) as err:
        load_scenario(None, overrides)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_end_time_is_trajectory_plus_settle_unless_duration_given():
    s = Scenario()
    assert s.end_time == s.trajectory.duration_s + s.settle_s
    s.duration_s = 1.0
    assert s.end_time == 1.0


def test_plan_accepts_a_simulation_scenario_and_plans_its_trajectory(tmp_path):
    from tests.conftest import run_idse

    proc = run_idse("plan", str(REPO / "scenarios" / "zero_disturbance_planar3.yaml"), "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    header = (tmp_path / "plan.csv").read_text().splitlines()[0].split(",")
    assert [h for h in header if h.startswith("q_")] == ["q_joint1", "q_joint3", "q_joint5"]


def test_scientific_notation_in_overrides_is_a_number():
    s = load_scenario(None, ["plant_time_step_s=5e-4", "controller.gains.kp=[1e1, 2e1]"])
    assert s.plant_time_step_s == 5e-4 and s.controller.gains.kp == [10.0, 20.0]


def test_plan_search_prints_candidates_without_an_output_folder():
    from tests.conftest import run_idse

    proc = run_idse("plan", "--search")
    assert proc.returncode == 0, proc.stderr
    assert "feasible; best first:" in proc.stdout
