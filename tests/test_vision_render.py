"""The pipeline on frames the VTK-rendered overhead camera takes of the model, against the poses rendered.

Rendering runs in a subprocess (tests/vision_render_checks.py): a missing GL driver kills the process that
renders instead of raising, so these tests skip, saying why, when rendering is unavailable here.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import REPO

YAW_BOUND_DEG = 0.5
"""Stated bound on the yaw from the two marks in view: the marks are 17 cm apart and each centre is good to about
a tenth of a pixel (0.5 mm), so atan(2 x 0.5 mm / 17 cm) = 0.35 deg."""
YAW_BOUND_OCCLUDED_DEG = 1.5
"""With link 2 passing over the first mark (circle fit on the visible arc, about half a pixel)."""


@pytest.fixture(scope="module")
def rendered():
    from diagrams.rendered_camera import rendering_available

    ok, reason = rendering_available()
    if not ok:
        pytest.skip(reason)
    proc = subprocess.run([sys.executable, "-m", "tests.vision_render_checks"], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def _true_mark(pose):
    x, y, yaw = pose
    # The first mark sits at (-0.6 base radius, 0) in the base frame (models.arm_sdf).
    ox = -0.6 * 0.20
    return np.array([x + math.cos(yaw) * ox, y + math.sin(yaw) * ox])


def test_rendered_calibration_recovers_the_camera_placed_over_the_table(rendered):
    cal = rendered["calibration"]
    np.testing.assert_allclose(cal["camera_position"], [0.0, 0.0, 2.5], atol=0.01)
    assert cal["residual_px"] < 0.1
    assert cal["camera_from"] == "raised_points"


def test_mark_position_is_within_one_pixel_of_truth_across_the_table(rendered):
    px = rendered["pixel_size_m"]
    assert 0.0045 < px < 0.0049  # Kinect-like: about 4.7 mm per pixel at 2.5 m
    errors = [np.linalg.norm(np.array(p["mark"]) - _true_mark(p["pose"])) for p in rendered["poses"]]
    assert len(errors) == 9 and max(errors) < px


def test_yaw_from_two_marks_is_within_the_stated_bound(rendered):
    errors = [abs(math.degrees(math.remainder(p["yaw"] - p["pose"][2], 2 * math.pi))) for p in rendered["poses"]]
    assert max(errors) < YAW_BOUND_DEG


def test_a_link_passing_over_the_mark_leaves_it_within_a_pixel(rendered):
    occ = rendered["occluded"]
    assert any(occ["occluded_flags"])  # the link really does hide part of a mark
    assert np.linalg.norm(np.array(occ["mark"]) - _true_mark(occ["pose"])) < rendered["pixel_size_m"]
    assert abs(math.degrees(occ["yaw"] - occ["pose"][2])) < YAW_BOUND_OCCLUDED_DEG


def test_empty_rendered_table_gives_no_blob(rendered):
    assert rendered["empty_table_blobs"] == 0


def test_simulated_frame_source_gives_the_same_marks_at_the_camera_rate(rendered):
    source = rendered["source"]
    assert [round(item["t"] * 30, 6) for item in source] == [0, 1, 2]
    for item, pose in zip(source, rendered["poses"]):
        np.testing.assert_allclose(item["mark"], pose["mark"], atol=1e-9)
        assert item["depth"] is None


def test_a_hidden_first_mark_is_not_mistaken_for_the_second_and_follows_from_it_with_the_last_yaw(rendered):
    lone = rendered["lone"]
    assert lone["blobs"] == 1
    assert lone["without_yaw"] is None  # the lone blob is the smaller mark: no position without a yaw
    assert np.linalg.norm(np.array(lone["with_yaw"]) - _true_mark(lone["pose"])) < rendered["pixel_size_m"]
