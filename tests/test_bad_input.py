"""Bad parameter input: one line naming the field, non-zero exit, nothing written."""

import pytest

from tests.conftest import assert_one_line_error, run_idse

CASES = {
    "negative_mass": ("links:\n  - {length: 0.058, mass: -0.374}\n", "links[0].mass"),
    "zero_base_mass": ("base: {mass: 0}\n", "base.mass"),
    "unknown_key": ("base: {mass: 8.4, colour: red}\n", "base.colour"),
    "locked_out_of_limit": ("locked:\n  - {name: joint2, angle: 3.0}\n", "locked[0].angle"),
    "malformed_yaml": ("base: {mass: [8.4\n", "malformed YAML"),
    "wrong_type": ("base: {mass: heavy}\n", "base.mass"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_parameter_file_fails_with_one_line_and_writes_nothing(case, tmp_path):
    text, needle = CASES[case]
    params = tmp_path / "params.yaml"
    params.write_text(text)
    out = tmp_path / "model.sdf"
    proc = run_idse("model", "export", "--params", str(params), "--out", str(out))
    assert_one_line_error(proc, needle)
    assert list(tmp_path.iterdir()) == [params]


@pytest.mark.parametrize("case", ["negative_mass", "unknown_key"])
def test_design_rejects_bad_parameter_file(case, tmp_path):
    text, needle = CASES[case]
    params = tmp_path / "params.yaml"
    params.write_text(text)
    assert_one_line_error(run_idse("design", "--params", str(params)), needle)


def test_unknown_configuration_name_is_one_line():
    assert_one_line_error(run_idse("design", "--config", "nonesuch"), "nonesuch")


def test_missing_parameter_file_is_one_line(tmp_path):
    assert_one_line_error(run_idse("design", "--params", str(tmp_path / "absent.yaml")), "absent.yaml")


def test_scientific_notation_is_a_number_in_parameter_files(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("base: {mass: 84e-1, radius: 2e-1}\n")
    proc = run_idse("design", "--params", str(params), "--json")
    assert proc.returncode == 0, proc.stderr
    assert '"base_mass_kg": 8.4' in proc.stdout


def test_usage_errors_are_one_line():
    assert_one_line_error(run_idse("design", "--target-radius", "abc"), "--target-radius")
    assert_one_line_error(run_idse("model"), "ACTION")


def test_failed_run_leaves_no_output_folder(tmp_path):
    out = tmp_path / "never"
    assert_one_line_error(run_idse("simulate", str(tmp_path / "missing.yaml"), "--out", str(out)), "missing.yaml")
    assert not out.exists()


def test_closed_pipe_ends_quietly():
    """A reader that has gone away (idse ... | head) gets no traceback on stderr."""
    import os
    import subprocess

    from tests.conftest import IDSE, REPO

    read_end, write_end = os.pipe()
    os.close(read_end)
    proc = subprocess.run([str(IDSE), "design", "--json"], stdout=write_end, stderr=subprocess.PIPE, text=True,
                          cwd=REPO)
    os.close(write_end)
    assert "Traceback" not in proc.stderr
    assert proc.returncode == 141
