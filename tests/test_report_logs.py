"""Run logs: CSV and .mat round trips and summary metrics against hand-computed answers."""

import csv
import math

import numpy as np
import pytest
import scipy.io

from idse.report.logs import RunLog, read_csv, read_mat, summary_metrics, write_csv, write_mat
from models.errors import IdseError


def _log() -> RunLog:
    t = np.array([0.0, 0.5, 1.0])
    return RunLog(
        {
            "t": t,
            "base_x": np.array([0.1, 0.13, 0.14]),
            "base_y": np.array([0.2, 0.24, 0.2]),
            "base_yaw": np.radians([10.0, -20.0, 40.0]),
            "q_joint1": np.radians([0.0, 1.0, 2.0]),
            "q_ref_joint1": np.radians([0.0, 2.0, 2.0]),
            "q_joint3": np.radians([5.0, 5.0, 5.0]),
            "q_ref_joint3": np.radians([5.0, 5.0, 8.0]),
            "ee_x": np.array([0.0, 0.3, 0.3]),
            "ee_y": np.array([0.0, 0.0, 0.4]),
            "ee_z": np.array([0.5, 0.5, 0.5]),
            "ee_ref_x": np.array([0.0, 0.33, 0.3]),
            "ee_ref_y": np.array([0.0, 0.04, 0.4]),
            "ee_ref_z": np.array([0.5, 0.5, 0.5]),
            "com_x": np.array([1.0, 1.003, 1.0]),
            "com_y": np.array([2.0, 2.004, 2.001]),
            "qd_joint1": np.array([1 / 3, math.pi, -1e-300]),
        },
        ["joint1", "joint3"],
        {"config": "case_study", "seed": 3, "gains": [1.0, 2.0]},
    )


def test_csv_round_trip_is_bit_exact(tmp_path):
    log = _log()
    back = read_csv(write_csv(log, tmp_path / "run.csv"))
    assert list(back.columns) == list(log.columns)
    for name in log.columns:
        np.testing.assert_array_equal(back[name], log[name])
    assert back.joint_names == ["joint1", "joint3"]


def test_csv_metadata_line_round_trips_metadata(tmp_path):
    log = _log()
    back = read_csv(write_csv(log, tmp_path / "run.csv", metadata_line=True))
    assert back.metadata == log.metadata
    np.testing.assert_array_equal(back["t"], log["t"])


def test_csv_has_header_row_first_and_one_row_per_sample(tmp_path):
    path = write_csv(_log(), tmp_path / "run.csv")
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][:2] == ["t", "base_x"]
    assert len(rows) == 1 + 3
    assert all(len(row) == len(rows[0]) for row in rows)


def test_mat_columns_load_as_equal_column_vectors(tmp_path):
    log = _log()
    m = scipy.io.loadmat(write_mat(log, tmp_path / "run.mat"))
    for name in log.columns:
        assert m[name].shape == (3, 1)
        np.testing.assert_array_equal(m[name][:, 0], log[name])
    assert [str(c[0]) for c in m["joint_names"][:, 0]] == ["joint1", "joint3"]
    assert str(m["metadata"]["config"][0, 0][0]) == "case_study"


def test_mat_round_trip_through_read_mat(tmp_path):
    log = _log()
    back = read_mat(write_mat(log, tmp_path / "run.mat"))
    assert list(back.columns) == list(log.columns)
    for name in log.columns:
        np.testing.assert_array_equal(back[name], log[name])
    assert back.joint_names == log.joint_names
    assert back.metadata["seed"] == 3


def test_nan_samples_survive_both_round_trips(tmp_path):
    log = RunLog({"t": [0.0, 1.0], "imu_yaw": [float("nan"), 2.0]}, [], {"run id": 7, "2nd": "x"})
    np.testing.assert_array_equal(read_csv(write_csv(log, tmp_path / "a.csv"))["imu_yaw"], [np.nan, 2.0])
    back = read_mat(write_mat(log, tmp_path / "a.mat"))
    np.testing.assert_array_equal(back["imu_yaw"], [np.nan, 2.0])
    assert back.metadata == {"run_id": 7, "m_2nd": "x"}


def test_writers_leave_no_temporary_files(tmp_path):
    write_csv(_log(), tmp_path / "run.csv")
    write_mat(_log(), tmp_path / "run.mat")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv", "run.mat"]


def test_runlog_rejects_unequal_columns_and_missing_time():
    with pytest.raises(IdseError, match="base_x"):
        RunLog({"t": [0.0, 1.0], "base_x": [1.0]}, [])
    with pytest.raises(IdseError, match="'t'"):
        RunLog({"x": [0.0]}, [])


def test_summary_metrics_match_hand_computed_values():
    s = summary_metrics(_log())
    assert s["duration_s"] == pytest.approx(1.0)
    assert s["base_rotation_deg"] == pytest.approx(30.0)  # max(|-20-10|, |40-10|)
    assert s["base_translation_m"] == pytest.approx(0.05)  # (0.03, 0.04)
    assert s["ee_travel_m"] == pytest.approx(0.5)  # (0.3, 0.4, 0)
    assert s["ee_path_length_m"] == pytest.approx(0.7)  # 0.3 + 0.4
    assert s["ee_tracking_error_max_m"] == pytest.approx(0.05)  # (0.03, 0.04) at t = 0.5
    assert s["ee_tracking_error_rms_m"] == pytest.approx(math.sqrt(0.05**2 / 3))
    assert s["joint_tracking_error_rms_deg_joint1"] == pytest.approx(math.sqrt(1 / 3))
    assert s["joint_tracking_error_rms_deg_joint3"] == pytest.approx(math.sqrt(9 / 3))
    assert s["joint_tracking_error_rms_deg"] == pytest.approx(math.sqrt((1 + 9) / 6))
    assert s["joint_tracking_error_max_deg"] == pytest.approx(3.0)
    assert s["com_drift_m"] == pytest.approx(0.005)  # (0.003, 0.004)


def test_summary_metrics_unwraps_base_yaw():
    t = np.arange(4.0)
    yaw = np.radians([170.0, 179.0, -179.0, -170.0])  # a wrapped sensor angle crossing +-180 deg
    s = summary_metrics(RunLog({"t": t, "base_yaw": yaw}, []))
    assert s["base_rotation_deg"] == pytest.approx(20.0)


def test_summary_metrics_omit_metrics_of_absent_columns():
    s = summary_metrics(RunLog({"t": [0.0, 1.0]}, ["joint1"]))
    assert set(s) == {"duration_s"}


def test_ee_travel_is_horizontal_like_the_papers_table_plane_figure():
    log = _log()
    log.columns["ee_z"] = np.array([0.0, 1.0, 2.0])
    assert summary_metrics(log)["ee_travel_m"] == pytest.approx(0.5)
