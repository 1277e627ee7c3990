"""Design analysis (paper section 2.2) against hand computation from Table 1."""

import json

import pytest

from models.configurations import named_configuration
from models.design import design_report
from tests.conftest import run_idse

MASSES = [0.374, 0.504, 0.412, 0.341, 0.161, 0.342]
LENGTHS = [0.058, 0.307, 0.152, 0.135, 0.079, 0.142]


def hand_first_moment() -> float:
    """Sum of m_i times the horizontal distance of link i's midpoint from joint 1, fully extended."""
    total, x = 0.0, 0.0
    for m, length in zip(MASSES[1:], LENGTHS[1:]):
        total += m * (x + length / 2)
        x += length
    return total


def test_com_offset_extended_is_first_moment_over_total_mass():
    report = design_report(named_configuration("spatial6"))
    assert report.com_offset_extended_m == pytest.approx(hand_first_moment() / (8.4 + sum(MASSES)), abs=1e-12)


def test_ee_radius_is_reach_minus_com_offset_and_reach_is_paper_815mm():
    report = design_report(named_configuration("spatial6"))
    assert report.reach_m == pytest.approx(0.815, abs=1e-12)
    assert report.ee_motion_radius_m == pytest.approx(0.815 - report.com_offset_extended_m, abs=1e-12)


def test_report_explains_why_table1_cannot_give_the_paper_114mm():
    report = design_report(named_configuration("spatial6"))
    assert any("11.4 cm" in note for note in report.notes)


def test_ballast_design_reaches_its_target_radius_when_added_to_the_model():
    report = design_report(named_configuration("spatial6"), target_radius=0.114)
    m_total, s = 8.4 + sum(MASSES), hand_first_moment()
    expected = (0.114 * m_total - s) / (0.815 - 0.114)
    assert report.ballast.mass_kg == pytest.approx(expected, rel=1e-9)
    assert report.ballast.achieved_radius_m == pytest.approx(0.114, abs=1e-9)


def test_design_json_has_the_required_keys():
    proc = run_idse("design", "--config", "case_study", "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    for key in ["total_mass_kg", "mass_ratios", "com_offset_extended_m", "base_motion_radius_m", "ee_motion_radius_m"]:
        assert key in data
    assert data["mass_ratios"]["link2"] == pytest.approx(0.504 / 8.4)
    assert data["total_mass_kg"] == pytest.approx(8.4 + sum(MASSES))


def test_design_text_report_shows_paper_figures():
    proc = run_idse("design")
    assert proc.returncode == 0, proc.stderr
    assert "11.4 cm" in proc.stdout and "70.1 cm" in proc.stdout
