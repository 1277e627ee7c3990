"""Camera measurement model (paper section 2.4, no rendering): the base's dark-green mark seen from 2.5 m.

The mark's world position is sampled at the camera's frame rate, delayed by its latency, given centroid noise
and quantized to the pixel grid (about 4.7 mm). The mark offset is read from the model's own SDFormat.
"""

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence

import numpy as np
from pydrake.symbolic import cos, sin
from pydrake.systems.framework import Diagram, DiagramBuilder

from models.errors import IdseError
from models.parameters import ArmParameters, CameraParameters, replace
from systems.comm import (
    BlockPorts,
    add_symbolic_block,
    export_ports,
    gaussian_noise_expressions,
    keep_outputs,
    lcg_seeds,
    round_expression,
)


def base_mark_offset(params: ArmParameters) -> np.ndarray:
    """(x, y) of the visual mark in the base frame, read from the model's own SDFormat (no duplicated number)."""
    from models.arm_sdf import arm_sdf

    root = ET.fromstring(arm_sdf(params))
    for link in root.iter("link"):
        if link.get("name") == "base":
            for visual in link.iter("visual"):
                if visual.get("name") == "mark":
                    pose = [float(v) for v in visual.find("pose").text.split()]
                    return np.array(pose[:2])
    raise IdseError("camera: the model has no visual named 'mark' on the base")


def mark_world_position(base_pose: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """World (x, y) of a mark at ``offset`` in the base frame for base pose [x, y, yaw]."""
    x, y, yaw = base_pose
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([x + c * offset[0] - s * offset[1], y + s * offset[0] + c * offset[1]])


def base_position_from_mark(mark_xy: np.ndarray, yaw: float, offset: np.ndarray) -> np.ndarray:
    """Base-origin (x, y) from a measured mark position and a yaw estimate (inverse of ``mark_world_position``)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.asarray(mark_xy) - np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]])


def add_camera_mark_leaves(builder: DiagramBuilder, offset: Sequence[float], params: CameraParameters | None = None,
                           seed: int = 0, state_select=None, outputs: Sequence[str] | None = None) -> BlockPorts:
    """Add the ``CameraMark`` leaves flat into ``builder`` (arguments as ``CameraMark``); returns its ports.

    ``state_select`` = (width, indices): the input takes a wider vector (the plant state) and reads the indices.
    ``outputs``: build only these ports (default both).
    """
    params = params or CameraParameters()
    if not params.rate_hz > 0 or params.latency_s < 0:
        raise IdseError(f"camera: rate must be > 0 and latency >= 0, got {params.rate_hz} Hz, {params.latency_s} s")
    period = 1.0 / params.rate_hz
    px = params.pixel_size
    lag = int(round(params.latency_s * params.rate_hz))
    ox, oy = float(offset[0]), float(offset[1])
    cu, cv = params.width_px // 2, params.height_px // 2
    seeds = lcg_seeds(seed, 2)

    def build(u, x):
        bx, by, yaw = u["base_pose"]
        normals, gen_next = gaussian_noise_expressions(x[:2], seeds)
        mx = bx + cos(yaw) * ox - sin(yaw) * oy
        my = by + sin(yaw) * ox + cos(yaw) * oy
        # Pixel offsets from the image centre (a zero state is the table origin before the first frame).
        col = round_expression(mx / px + params.noise_px * normals[0])
        row = round_expression(-my / px + params.noise_px * normals[1])
        frames = x[2:]  # shift register: [newest col, row, ..., published col, row]
        dynamics = list(gen_next) + [col, row] + [frames[i] for i in range(2 * lag)]
        c_out, r_out = frames[2 * lag], frames[2 * lag + 1]
        rows = [("mark_position", [c_out * px, -r_out * px]), ("mark_pixel", [c_out + cu, r_out + cv])]
        return keep_outputs(rows, outputs), dynamics

    spec = ("base_pose", 3) if state_select is None else ("base_pose", *state_select)
    return BlockPorts(*add_symbolic_block(builder, "camera_mark", [spec], build, 2 + 2 * (lag + 1),
                                          period))


class CameraMark(Diagram):
    """The overhead Kinect's measurement of the base mark: pixel-quantized world position at 30 Hz with latency.

    Constructor: ``CameraMark(offset, params=CameraParameters(), seed=0)``; ``offset`` the mark (x, y) in the
    base frame (``base_mark_offset(arm_params)``). Input port ``base_pose`` (3: x, y, yaw of the base in the
    world). Output ports: ``mark_position`` (2, m, world), ``mark_pixel`` (2, [column, row] of the centroid; the
    table origin before the first frame arrives).
    Per frame: world mark position, plus Gaussian centroid noise of ``noise_px`` pixels, rounded to the pixel grid;
    the value is published ``round(latency_s * rate_hz)`` frames later (ASSUMED latency in whole frames).
    ASSUMED: the camera looks straight down with its optical axis over the table origin, image columns along
    world +x and rows along world -y (a calibrated homography makes this so up to the residual the noise covers).
    ``add_camera`` adds it flat, fed from the plant state.
    """

    def __init__(self, offset: Sequence[float], params: CameraParameters | None = None, seed: int = 0) -> None:
        super().__init__()
        self.params, self.seed = params or CameraParameters(), seed
        self.latency_frames = int(round(self.params.latency_s * self.params.rate_hz))
        builder = DiagramBuilder()
        ports = add_camera_mark_leaves(builder, offset, params, seed)
        export_ports(builder, ports.inputs, ports.outputs)
        builder.BuildInto(self)


def base_pose_selector(handles) -> np.ndarray:
    """(3 x nx) matrix picking the base [x, y, yaw] from the plant state."""
    plant = handles.plant
    s = np.zeros((3, plant.num_positions() + plant.num_velocities()))
    s[np.arange(3), handles.base_q] = 1.0
    return s


def add_camera(builder: DiagramBuilder, handles, params: ArmParameters, camera: CameraParameters | None = None,
               seed: int = 0) -> BlockPorts:
    """Add a ``CameraMark`` flat, fed with the base pose from the plant state of ``handles``."""
    plant = handles.plant
    nx = plant.num_positions() + plant.num_velocities()
    ports = add_camera_mark_leaves(builder, base_mark_offset(params), camera, seed, state_select=(nx, handles.base_q))
    builder.Connect(plant.get_state_output_port(), ports.input("base_pose"))
    return ports


def add_camera_measurement(builder: DiagramBuilder, handles, params: ArmParameters,
                           camera: CameraParameters | None = None, ideal: bool = False, noise: bool = True,
                           seed: int = 0):
    """The camera's mark position (2, m, world) as an output port, fed from the plant state of ``handles``.

    ``noise`` False drops the centroid noise (pixel rounding and latency stay); ``ideal`` True gives the exact
    mark position, continuously. NOTE: this is the MARK, at ``base_mark_offset`` from the base origin; the base
    origin follows with a yaw estimate (``base_position_from_mark``).
    """
    camera = camera or CameraParameters()
    if not noise:
        camera = replace(camera, noise_px=0.0)
    plant = handles.plant
    nx = plant.num_positions() + plant.num_velocities()
    if not ideal:
        ports = add_camera_mark_leaves(builder, base_mark_offset(params), camera, seed,
                                       state_select=(nx, handles.base_q), outputs=("mark_position",))
        builder.Connect(plant.get_state_output_port(), ports.input("base_pose"))
        return ports["mark_position"]
    ox, oy = base_mark_offset(params)

    def build(u, _x):
        bx, by, yaw = u["base_pose"]
        return [("mark_position", [bx + cos(yaw) * ox - sin(yaw) * oy, by + sin(yaw) * ox + cos(yaw) * oy])], None

    in_ports, out_ports = add_symbolic_block(builder, "camera_ideal", [("base_pose", nx, handles.base_q)], build)
    builder.Connect(plant.get_state_output_port(), in_ports["base_pose"])
    return out_ports["mark_position"]

