"""Rendered-camera checks, run in a subprocess by test_vision_render.py (a missing GL driver kills the process
that renders): prints one JSON object with the pipeline's estimates and the ground truth they are checked against.
"""

import json
import math

import numpy as np


def main() -> None:
    from diagrams.rendered_camera import FrameRenderer, base_mark_specs, blob_config, calibrate_rendered
    from hardware_interface.vision.pipeline import find_blobs, identify_base_marks
    from models.configurations import load_parameters
    from models.parameters import CameraParameters

    params = load_parameters("case_study")
    camera = CameraParameters()
    cal = calibrate_rendered(params, camera)
    specs = base_mark_specs(params)
    renderer = FrameRenderer(params, camera)
    poses = []
    for x in (-0.8, 0.0, 0.8):
        for y in (-0.75, 0.0, 0.75):
            # Seen obliquely, the 30 cm air tank and the arm 36 cm up hide marks at some yaws: this one (the
            # direction from the table centre less 90 deg) leaves both marks in view at the table's corners.
            yaw = math.atan2(y, x) - math.radians(90) if (x, y) != (0.0, 0.0) else 0.4
            poses.append((x, y, math.remainder(yaw, 2 * math.pi)))
    out = {"pixel_size_m": camera.pixel_size, "calibration": cal.as_dict(), "poses": []}
    for pose in poses:
        blobs = find_blobs(renderer.render(pose), blob_config(camera))
        mark, yaw = identify_base_marks(blobs, cal, specs)
        out["poses"].append({"pose": pose, "blobs": len(blobs), "mark": None if mark is None else list(mark),
                             "yaw": yaw})
    # Joint 1 turned half a turn: link 2 passes over the first mark, 25 cm above it.
    joints = np.zeros(len(renderer.handles.joint_names))
    joints[renderer.handles.joint_names.index("joint1")] = math.pi
    blobs = find_blobs(renderer.render((0.0, 0.0, 0.0), joints), blob_config(camera))
    mark, yaw = identify_base_marks(blobs, cal, specs)
    out["occluded"] = {"pose": (0.0, 0.0, 0.0), "mark": None if mark is None else list(mark), "yaw": yaw,
                       "occluded_flags": [b.occluded for b in blobs]}
    # Near the table's edge the air tank hides the first mark at this yaw: only the smaller second one is seen.
    lone = (-0.3, -0.7, 1.2)
    blobs = find_blobs(renderer.render(lone), blob_config(camera))
    without = identify_base_marks(blobs, cal, specs)[0]
    with_yaw = identify_base_marks(blobs, cal, specs, previous_yaw=lone[2])[0]
    out["lone"] = {"pose": lone, "blobs": len(blobs), "without_yaw": None if without is None else list(without),
                   "with_yaw": None if with_yaw is None else list(with_yaw)}
    out["empty_table_blobs"] = len(find_blobs(FrameRenderer(params, camera, with_arm=False).render()))
    # The same frames through the frame-source interface (what the hardware side replays).
    from hardware_interface.vision.sources import SimulatedSource

    with SimulatedSource(renderer.render, [(p, None) for p in poses[:3]]) as source:
        out["source"] = [{"t": t, "mark": identify_base_marks(find_blobs(frame, blob_config(camera)), cal, specs)[0]
                          .tolist(), "depth": depth} for t, frame, depth in source]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
