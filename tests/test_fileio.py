"""Atomic output: complete files or none under their final names."""

import os

import pytest

from models.errors import IdseError
from models.fileio import (
    MANIFEST,
    atomic_write_text,
    check_output_dir,
    prepare_output_dir,
    read_manifest,
    staged_output,
)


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
    assert list(tmp_path.iterdir()) == []  # neither the folder nor a staging folder beside it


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


# Output folders that lose nothing: the manifest, user entries, staging beside the folder.


def _run_into(out, files: dict[str, str], last: str = "summary.json"):
    with staged_output(out, last=last, note=False) as stage:
        for name, text in files.items():
            atomic_write_text(stage / name, text)


def test_staging_folder_is_beside_the_output_folder_and_the_folder_appears_only_at_the_end(tmp_path):
    out = tmp_path / "out"
    with staged_output(out, note=False) as stage:
        assert stage.parent == tmp_path and not out.exists()
        atomic_write_text(stage / "summary.json", "{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "summary.json"]


def test_a_later_run_replaces_exactly_the_previous_runs_files_and_keeps_the_users(tmp_path):
    out = tmp_path / "out"
    _run_into(out, {"log.csv": "old", "fig.png": "old", "summary.json": "old"})
    (out / "notes.txt").write_text("mine")
    (out / "mine").mkdir()
    (out / "mine" / "data.txt").write_text("mine too")
    _run_into(out, {"log.csv": "new", "summary.json": "new"})
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "log.csv", "mine", "notes.txt", "summary.json"]
    assert (out / "log.csv").read_text() == "new" and (out / "notes.txt").read_text() == "mine"
    assert (out / "mine" / "data.txt").read_text() == "mine too"
    assert read_manifest(out) == {"log.csv": "file", "summary.json": "file"}  # fig.png was ours and is gone


def test_the_second_run_says_what_it_replaced_and_what_it_left(tmp_path, capsys):
    out = tmp_path / "out"
    _run_into(out, {"log.csv": "1", "summary.json": "1"})
    (out / "notes.txt").write_text("mine")
    with staged_output(out) as stage:
        atomic_write_text(stage / "summary.json", "2")
    err = capsys.readouterr().err
    assert "replaced 1 file(s) of the previous run" in err and "removed 1" in err and "log.csv" in err
    assert "left 1 other entry alone (notes.txt)" in err


def test_a_folder_named_like_an_output_is_left_alone_with_a_reason(tmp_path):
    out = tmp_path / "out"
    (out / "log.csv").mkdir(parents=True)
    (out / "log.csv" / "kept.txt").write_text("precious")
    with pytest.raises(IdseError, match=r"--out: cannot write '.*log\.csv': it is a folder that an earlier run did "
                                        r"not write \(nothing was changed"):
        _run_into(out, {"log.csv": "t\n", "summary.json": "{}"})
    assert (out / "log.csv" / "kept.txt").read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == ["log.csv"]  # no manifest, no summary, no staging left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_users_file_with_an_output_name_is_not_overwritten(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("the user's own")
    with pytest.raises(IdseError, match="summary.json': it is a file that an earlier run did not write"):
        _run_into(out, {"summary.json": "{}"})
    assert (out / "summary.json").read_text() == "the user's own"


def test_an_output_replaced_by_a_folder_after_the_run_is_left_alone(tmp_path):
    out = tmp_path / "out"
    _run_into(out, {"log.csv": "1", "summary.json": "1"})
    (out / "log.csv").unlink()
    (out / "log.csv").mkdir()
    (out / "log.csv" / "x").write_text("user data")
    with pytest.raises(IdseError, match="written as a file but is now a dir"):
        _run_into(out, {"log.csv": "2", "summary.json": "2"})
    assert (out / "log.csv" / "x").read_text() == "user data" and (out / "summary.json").read_text() == "1"


def test_interrupt_while_writing_leaves_neither_a_partial_nor_an_empty_folder(tmp_path):
    out = tmp_path / "deep" / "out"
    with pytest.raises(KeyboardInterrupt):
        with staged_output(out, note=False) as stage:
            atomic_write_text(stage / "log.csv", "t\n")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bad", ["", "   "])
def test_an_empty_out_is_an_error(bad, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(IdseError, match="--out: empty path"):
        check_output_dir(bad)
    with pytest.raises(IdseError, match="--out: empty path"):
        with staged_output(bad):
            pass
    assert list(tmp_path.iterdir()) == []
