"""Atomic output: complete files or none under their final names."""

import os

import pytest

from models.errors import IdseError
from models.fileio import atomic_write_text, prepare_output_dir, staged_output


def test_atomic_write_leaves_no_temporary_file_and_readable_permissions(tmp_path):
    path = tmp_path / "a.txt"
    atomic_write_text(path, "hello")
    assert path.read_text() == "hello"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]
    assert os.stat(path).st_mode & 0o044


def test_failure_inside_staged_output_writes_nothing(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with staged_output(out) as stage:
            atomic_write_text(stage / "log.csv", "t\n0\n")
            raise RuntimeError("simulated crash")
    assert list(out.iterdir()) == []


def test_staged_output_moves_the_marker_file_last(tmp_path, monkeypatch):
    order = []
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (order.append(os.path.basename(b)), real(a, b)))
    with staged_output(tmp_path / "out") as stage:
        for name in ["zeta.png", "summary.json", "alpha.csv"]:
            (stage / name).write_text(name)
    assert order[-1] == "summary.json"


def test_unwritable_output_folder_is_a_one_line_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(IdseError, match="--out"):
        prepare_output_dir(blocker / "sub")
