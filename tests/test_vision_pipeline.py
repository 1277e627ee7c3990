"""The blob pipeline and calibration (hardware_interface.vision) against frames and cameras built independently:
discs drawn at known sub-pixel centres, a pinhole camera projected by hand, and the measurement model's yaw."""

import math

import numpy as np
import pytest

from hardware_interface.vision.calibration import Calibration, fit_calibration, load_calibration, save_calibration
from hardware_interface.vision.pipeline import (
    Blob,
    BlobConfig,
    base_pose_from_marks,
    blob_depth,
    find_blobs,
    locate,
    mark_mask,
    red_bands,
)
from models.errors import IdseError
from tests.vision_frames import draw_frame

RNG_SEED = 7


def _pinhole(c, yaw=0.3, tilt=0.05, f=531.5, size=(640, 480)):
    """A camera at world centre ``c`` looking down (tilted by ``tilt``): project(points) -> pixels, and K."""
    cz, sz = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ct, st = math.cos(tilt), math.sin(tilt)
    rx = np.array([[1, 0, 0], [0, ct, -st], [0, st, ct]])
    down = np.diag([1.0, -1.0, -1.0])  # camera z along world -z, image rows along world -y
    r_wc = rz @ rx @ down  # camera axes in the world
    k = np.array([[f, 0, (size[0] - 1) / 2], [0, f, (size[1] - 1) / 2], [0, 0, 1]])

    def project(points):
        pc = (np.asarray(points, float) - c) @ r_wc  # world -> camera coordinates
        uv = (k @ pc.T).T
        return uv[:, :2] / uv[:, 2:]

    return project, f


def test_centroid_of_a_drawn_disc_is_within_a_quarter_pixel():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(12):
        u, v, r = rng.uniform(30, 610), rng.uniform(30, 450), rng.uniform(6.0, 10.0)
        (blob,) = find_blobs(draw_frame([(u, v, r)]))
        assert math.hypot(blob.u - u, blob.v - v) < 0.25
        assert not blob.occluded
        assert abs(blob.area - math.pi * r * r) < 2 * math.pi * r  # within a one-pixel ring of the true area


def test_several_marks_in_one_frame_are_all_found():
    marks = [(100.2, 80.7, 8.5), (320.5, 240.25, 6.4), (600.9, 420.1, 8.5), (40.0, 400.0, 7.0)]
    blobs = find_blobs(draw_frame(marks))
    assert len(blobs) == len(marks)
    for u, v, _ in marks:
        assert min(math.hypot(b.u - u, b.v - v) for b in blobs) < 0.2


def test_noise_and_specks_leave_the_marks_and_add_no_blob():
    rng = np.random.default_rng(RNG_SEED)
    marks = [(150.3, 120.6, 8.5), (420.8, 300.2, 6.4)]
    frame = draw_frame(marks).astype(float)
    frame += rng.normal(0.0, 8.0, frame.shape)  # sensor noise, 8 of 255 per channel
    for _ in range(300):  # green specks of one or two pixels all over the table
        y, x = rng.integers(0, 479), rng.integers(0, 639)
        frame[y:y + rng.integers(1, 3), x:x + rng.integers(1, 3)] = (26, 89, 13)
    blobs = find_blobs(np.clip(frame, 0, 255).astype(np.uint8))
    assert len(blobs) == 2
    for u, v, _ in marks:
        assert min(math.hypot(b.u - u, b.v - v) for b in blobs) < 0.35


def test_mark_partly_hidden_by_a_link_is_centred_within_a_pixel_where_the_centroid_is_not():
    rng = np.random.default_rng(RNG_SEED)
    fit_err, centroid_err = [], []
    for _ in range(10):
        u, v, r = rng.uniform(40, 600), rng.uniform(40, 440), 8.5
        off, slope = rng.uniform(-5, 5), rng.uniform(-8, 8)
        frame = draw_frame([(u, v, r)], bars=[(u - 30, v + off - slope, u + 30, v + off + slope, 6.0)])
        (fit,) = find_blobs(frame)
        (plain,) = find_blobs(frame, BlobConfig(circle_fit=False))
        assert fit.occluded
        fit_err.append(math.hypot(fit.u - u, fit.v - v))
        centroid_err.append(math.hypot(plain.u - u, plain.v - v))
    assert max(fit_err) < 1.0
    assert max(centroid_err) > 2.0  # the test can fail: the plain centroid is pulled off by the occluder


def test_empty_red_table_gives_no_blob():
    assert find_blobs(draw_frame()) == []
    rng = np.random.default_rng(RNG_SEED)
    noisy = np.clip(draw_frame().astype(float) + rng.normal(0, 10, (480, 640, 3)), 0, 255).astype(np.uint8)
    assert locate(noisy) == []


def test_red_wraps_hue_so_the_table_needs_both_red_bands():
    import cv2

    hsv = np.zeros((10, 20, 3), np.uint8)
    hsv[:, :10] = (2, 220, 180)  # red just above hue 0
    hsv[:, 10:] = (177, 220, 180)  # red just below hue 180
    frame = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    both = BlobConfig(bands=red_bands(), blur_px=0, open_px=0, close_px=0)
    one = BlobConfig(bands=red_bands()[:1], blur_px=0, open_px=0, close_px=0)
    assert (mark_mask(frame, both) > 0).all()
    assert (mark_mask(frame, one) > 0).mean() == pytest.approx(0.5)
    assert (mark_mask(draw_frame(), both) > 0).all()  # the synthetic table is red too


@pytest.mark.parametrize("frame, needle", [
    (None, "no image"),
    (np.zeros((0, 640, 3), np.uint8), "empty image"),
    (np.zeros((480, 640, 3), np.float32), "dtype float32"),
    (np.zeros((480, 640), np.uint8), "1 channels"),
    (np.zeros((480, 640, 4), np.uint8), "4 channels"),
])
def test_bad_frame_is_a_one_line_error(frame, needle):
    with pytest.raises(IdseError, match=needle) as info:
        locate(frame)
    assert "\n" not in str(info.value)


def test_homography_and_camera_centre_from_a_pinhole_camera_are_exact():
    c = np.array([0.07, -0.04, 2.5])
    project, f = _pinhole(c)
    table = np.array([[x, y, 0.0] for x in (-0.9, -0.3, 0.4, 0.9) for y in (-0.8, 0.1, 0.7)])
    cal = fit_calibration(project(table), table, horizontal_fov_deg=math.degrees(2 * math.atan(320 / f)))
    assert cal.camera_from == "intrinsics" and cal.residual_px < 1e-4
    np.testing.assert_allclose(cal.camera_position, c, atol=1e-5)
    probe = np.array([[0.55, -0.35, 0.0], [-0.8, 0.6, 0.0]])
    np.testing.assert_allclose(cal.pixel_to_world(*project(probe).T), probe[:, :2], atol=1e-6)
    # With raised points the camera centre needs no intrinsics: a wrong field of view does not matter.
    raised = np.array([[0.3, 0.2, 0.4], [-0.5, -0.4, 0.25], [0.6, -0.6, 0.5]])
    points = np.vstack([table, raised])
    cal2 = fit_calibration(project(points), points, horizontal_fov_deg=40.0)
    assert cal2.camera_from == "raised_points"
    np.testing.assert_allclose(cal2.camera_position, c, atol=1e-5)


def test_parallax_correction_puts_a_raised_mark_where_it_is():
    c = np.array([0.0, 0.0, 2.5])
    project, f = _pinhole(c, yaw=0.0, tilt=0.0)
    table = np.array([[x, y, 0.0] for x in (-1, 0, 1) for y in (-0.8, 0.8)])
    cal = fit_calibration(project(table), table, horizontal_fov_deg=math.degrees(2 * math.atan(320 / f)))
    h, mark = 0.1, np.array([1.0, 0.0, 0.1])
    (u, v), = project([mark])
    plane_only = cal.pixel_to_world(u, v)
    # Through the plane homography alone the ray is followed down to the table: r H / (H - h) = 1.0417 m.
    assert np.linalg.norm(plane_only - mark[:2]) == pytest.approx(1.0 * h / (2.5 - h), rel=1e-4)
    np.testing.assert_allclose(cal.pixel_to_world(u, v, h), mark[:2], atol=1e-6)
    np.testing.assert_allclose(cal.world_to_pixel(*mark), [u, v], atol=1e-3)


@pytest.mark.parametrize("world, needle", [
    ([[0, 0], [1, 0], [0, 1]], "at least 4"),
    ([[0, 0], [0.5, 0.5], [1, 1], [1.5, 1.5], [-1, -1]], "collinear"),
])
def test_degenerate_calibration_is_a_one_line_error(world, needle):
    world = np.array(world, float)
    pixels = 320 + 200 * world * [1, -1]
    with pytest.raises(IdseError, match=needle):
        fit_calibration(pixels, world)


def test_yaw_and_base_origin_from_two_marks_match_the_pose():
    rng = np.random.default_rng(RNG_SEED)
    o1, o2 = np.array([-0.12, 0.0]), np.array([0.0, -0.12])
    for _ in range(20):
        x, y, yaw = rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi)
        rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        got = base_pose_from_marks([x, y] + rot @ o1, [x, y] + rot @ o2, o1, o2)
        np.testing.assert_allclose(got[:2], [x, y], atol=1e-12)
        assert math.remainder(got[2] - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_depth_median_over_the_blob_gives_its_height_despite_dropouts():
    rng = np.random.default_rng(RNG_SEED)
    depth = np.full((480, 640), 2500, np.uint16)  # the table, in millimetres as the Kinect gives
    vv, uu = np.mgrid[0:480, 0:640]
    disc = (uu - 300) ** 2 + (vv - 200) ** 2 <= 8**2
    depth[disc] = 2200 + rng.integers(-20, 21, disc.sum())  # a mark 30 cm up, 2 cm depth steps
    depth[disc & (rng.random(depth.shape) < 0.2)] = 0  # dropouts
    blob = Blob(u=300.0, v=200.0, area=201, radius_px=8.0)
    assert blob_depth(depth, blob, depth.shape) == pytest.approx(2.2, abs=0.005)
    cal = Calibration(camera_position=[0.0, 0.0, 2.5])
    assert cal.height_from_depth(300, 200, 2.2) == pytest.approx(0.3)


def test_calibration_file_round_trips_and_bad_files_are_one_line_errors(tmp_path):
    project, _ = _pinhole(np.array([0.0, 0.0, 2.5]))
    table = np.array([[x, y, 0.0] for x in (-1, 0, 1) for y in (-0.8, 0.8)])
    cal = fit_calibration(project(table), table)
    save_calibration(cal, tmp_path / "cal.yaml")
    back = load_calibration(tmp_path / "cal.yaml")
    np.testing.assert_allclose(back.pixel_to_world(100.0, 50.0, 0.05), cal.pixel_to_world(100.0, 50.0, 0.05))
    (tmp_path / "bad.yaml").write_text("homography: [[1, 0], [0, 1]]\n")
    with pytest.raises(IdseError, match="3 x 3"):
        load_calibration(tmp_path / "bad.yaml")
    with pytest.raises(IdseError, match="cannot read"):
        load_calibration(tmp_path / "missing.yaml")


def test_measurement_model_yaw_follows_a_turning_base_within_its_pixel_bound():
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from models.parameters import CameraParameters
    from systems.camera import CameraMark

    o1, o2 = (-0.12, 0.0), (0.0, -0.12)
    camera = CameraParameters(noise_px=0.0, latency_s=0.0)
    builder = DiagramBuilder()
    # The base at (0.31, -0.22) turning at 1.5 rad/s: past +pi within the run.
    ramp = PiecewisePolynomial.FirstOrderHold([0.0, 3.0], np.array([[0.31, 0.31], [-0.22, -0.22], [0.0, 4.5]]))
    pose = builder.AddSystem(TrajectorySource(ramp))
    cam = builder.AddSystem(CameraMark(o1, camera, offset2=o2))
    builder.Connect(pose.get_output_port(), cam.GetInputPort("base_pose"))
    log = LogVectorOutput(cam.GetOutputPort("yaw_measured"), builder, 1.0 / camera.rate_hz)
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(3.0)
    data = log.FindLog(sim.get_context())
    t, measured = data.sample_times(), data.data()[0]
    keep = t > 0.1
    # The value published at t was computed from the frame taken at t - one period (state-only output).
    truth = 1.5 * (t[keep] - 1.0 / camera.rate_hz)
    # Each mark's centre is rounded to the pixel grid (0.5 px each way): the line between the two 17 cm apart
    # turns by at most atan(2 * 0.5 * sqrt(2) px / 17 cm).
    bound = math.atan(math.sqrt(2) * camera.pixel_size / math.dist(o1, o2))
    assert np.max(np.abs(measured[keep] - truth)) <= bound
    assert measured[-1] > math.pi  # unwrapped, not folded into [-pi, pi)


def test_tracker_replays_a_recording_into_the_base_estimate_with_unwrapped_yaw(tmp_path):
    import cv2

    from hardware_interface.vision.pipeline import MarkSpec
    from hardware_interface.vision.sources import RecordedSource
    from hardware_interface.vision.tracker import BaseMarkTracker

    px = 0.0047  # a camera straight down, image centre over the table origin, marks on the table plane

    def pixel(x, y):
        return 319.5 + x / px, 239.5 - y / px

    corners = np.array([[-1.0, -0.8], [1.0, -0.8], [1.0, 0.8], [-1.0, 0.8]])
    cal = fit_calibration(np.array([pixel(*c) for c in corners]), corners)
    marks = [MarkSpec((-0.12, 0.0), 0.0, 0.04), MarkSpec((0.0, -0.12), 0.0, 0.03)]
    poses = [(0.1 + 0.02 * k, -0.05, 0.9 * k) for k in range(6)]  # turning past +pi
    for k, (x, y, yaw) in enumerate(poses):
        rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        discs = [(*pixel(*(np.array([x, y]) + rot @ m.offset)), m.radius / px) for m in marks]
        cv2.imwrite(str(tmp_path / f"frame_{k:03d}.png"), draw_frame(discs))
    with BaseMarkTracker(RecordedSource(tmp_path), cal, marks) as tracker:
        tracker.join(30.0)
    assert tracker.error is None and tracker.frames == len(poses)
    est = tracker.latest()
    x, y, yaw = poses[-1]
    mark = np.array([x, y]) + np.array([math.cos(yaw) * -0.12, math.sin(yaw) * -0.12])
    np.testing.assert_allclose(est["base.mark_position"], mark, atol=0.25 * px)
    assert est["base.yaw_measured"][0] == pytest.approx(yaw, abs=math.radians(0.5))  # 4.5 rad, not 4.5 - 2 pi
    assert est["t"] == pytest.approx(5 / 30)


def test_a_lone_mark_is_told_by_its_size_and_the_second_gives_the_first_through_the_last_yaw():
    from hardware_interface.vision.pipeline import MarkSpec, identify_base_marks

    px = 0.0047

    def pixel(x, y):
        return 319.5 + x / px, 239.5 - y / px

    corners = np.array([[-1.0, -0.8], [1.0, -0.8], [1.0, 0.8], [-1.0, 0.8]])
    cal = fit_calibration(np.array([pixel(*c) for c in corners]), corners)
    marks = [MarkSpec((-0.12, 0.0), 0.0, 0.04), MarkSpec((0.0, -0.12), 0.0, 0.03)]
    x, y, yaw = 0.3, 0.2, 0.8
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    first, second = (np.array([x, y]) + rot @ m.offset for m in marks)
    only_second = find_blobs(draw_frame([(*pixel(*second), 0.03 / px)]))
    only_first = find_blobs(draw_frame([(*pixel(*first), 0.04 / px)]))
    mark, got_yaw = identify_base_marks(only_second, cal, marks, previous_yaw=yaw)
    np.testing.assert_allclose(mark, first, atol=0.25 * px)
    assert got_yaw is None
    assert identify_base_marks(only_second, cal, marks) == (None, None)  # no yaw known yet: nothing to lean on
    mark, got_yaw = identify_base_marks(only_first, cal, marks)
    np.testing.assert_allclose(mark, first, atol=0.25 * px)
    assert got_yaw is None
