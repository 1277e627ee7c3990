"""Case-study plots (Figs. 10-15): PNG files with stable names whose plotted data are the log's."""

import numpy as np
import pytest
from matplotlib.image import imread

from idse.report.logs import RunLog
from idse.report.plots import case_study_figures, write_case_study_plots
from models.configurations import named_configuration
from models.plant import make_plant

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def setup():
    params = named_configuration("case_study")
    handles = make_plant(params)
    q0 = handles.positions(np.array([0.1, -0.05, 0.3]), np.array([0.4, -0.7]))
    t = np.linspace(0.0, 2.0, 21)
    cols = {
        "t": t,
        "base_x": 0.1 + 0.01 * t,
        "base_y": -0.05 - 0.02 * t,
        "base_yaw": 0.3 + 0.2 * t,
        "q_joint1": 0.4 + 0.1 * t,
        "q_ref_joint1": 0.4 + 0.12 * t,
        "q_joint3": -0.7 + 0.3 * t,
        "q_ref_joint3": -0.7 + 0.31 * t,
        "ee_x": 0.5 + 0.1 * t,
        "ee_y": 0.2 - 0.1 * t,
        "ee_ref_x": 0.5 + 0.11 * t,
        "ee_ref_y": 0.2 - 0.09 * t,
    }
    return RunLog(cols, ["joint1", "joint3"]), handles, q0, params


def _line(fig, gid):
    lines = [ln for ax in fig.axes for ln in ax.lines if ln.get_gid() == gid]
    assert len(lines) == 1, gid
    return lines[0]


def test_written_plots_have_stable_names_and_are_valid_pngs(setup, tmp_path):
    log, handles, q0, params = setup
    paths = write_case_study_plots(log, handles, q0, tmp_path / "plots", params)
    assert [p.name for p in paths] == [
        "fig10_initial_configuration.png",
        "fig11_joint1.png",
        "fig12_joint3.png",
        "fig13_base_orientation.png",
        "fig14_base_position.png",
        "fig15_end_effector.png",
    ]
    for p in paths:
        data = p.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 1000
        img = imread(p)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert sorted(x.name for x in (tmp_path / "plots").iterdir()) == sorted(p.name for p in paths)


def test_joint_plots_show_log_angles_in_degrees(setup):
    log, handles, q0, params = setup
    figs = case_study_figures(log, handles, q0, params)
    line = _line(figs["fig12_joint3.png"], "q_joint3")
    np.testing.assert_allclose(line.get_xdata(), log.t)
    np.testing.assert_allclose(line.get_ydata(), np.degrees(log["q_joint3"]))
    ref = _line(figs["fig11_joint1.png"], "q_ref_joint1")
    np.testing.assert_allclose(ref.get_ydata(), np.degrees(log["q_ref_joint1"]))


def test_base_and_ee_plots_show_log_data_in_their_units(setup):
    log, handles, q0, params = setup
    figs = case_study_figures(log, handles, q0, params)
    np.testing.assert_allclose(_line(figs["fig13_base_orientation.png"], "base_yaw").get_ydata(),
                               np.degrees(log["base_yaw"]))
    np.testing.assert_allclose(_line(figs["fig14_base_position.png"], "base_x").get_ydata(), 1000 * log["base_x"])
    track = _line(figs["fig14_base_position.png"], "base_xy")
    np.testing.assert_allclose(track.get_ydata(), 1000 * log["base_y"])
    np.testing.assert_allclose(_line(figs["fig15_end_effector.png"], "ee_ref_y").get_ydata(), log["ee_ref_y"])
    path = _line(figs["fig15_end_effector.png"], "ee_xy")
    np.testing.assert_allclose(path.get_xdata(), log["ee_x"])
    np.testing.assert_allclose(path.get_ydata(), log["ee_y"])


def test_fig10_arm_polyline_runs_from_base_to_plant_ee(setup):
    log, handles, q0, params = setup
    fig = case_study_figures(log, handles, q0, params)["fig10_initial_configuration.png"]
    arm = _line(fig, "arm")
    plant = handles.plant
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q0)
    ee = handles.ee_frame.CalcPoseInWorld(ctx).translation()
    x, y = arm.get_xdata(), arm.get_ydata()
    assert (x[0], y[0]) == pytest.approx((0.1, -0.05))
    assert (x[-1], y[-1]) == pytest.approx((ee[0], ee[1]))
    np.testing.assert_allclose(_line(fig, "ee_ref_xy").get_xdata(), log["ee_ref_x"])


def test_missing_columns_drop_their_figures(setup):
    _, handles, q0, params = setup
    log = RunLog({"t": np.arange(3.0), "q_joint1": np.zeros(3)}, ["joint1", "joint3"])
    figs = case_study_figures(log, handles, q0, params)
    assert list(figs) == ["fig10_initial_configuration.png", "fig11_joint1.png"]
