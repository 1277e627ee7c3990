"""Sensor models (paper sections 2.3, 2.4, 3.3): IMU (MPU-6000 raw LSB), 12-bit joint encoders, overhead camera.

All blocks are Drake C++ systems (Gyroscope, Accelerometer, RandomSource, and ``SymbolicBlock`` for the
rounding/clamping): see ``systems.comm`` for why no Python LeafSystem runs in the loop. Each block samples at its
own rate and holds its output (discrete state), so the 1 ms plant step does not re-evaluate it.

Noise comes from Park-Miller generators inside the symbolic blocks (``systems.comm.gaussian_noise_expressions``),
seeded by each block's ``seed``: runs are deterministic without any reseeding step. Every block has a Diagram
class (named ports, for tests and small diagrams) and an ``add_*`` function that adds the same leaves flat into
a builder and returns a ``BlockPorts`` (a nested Diagram costs about 0.6 us per plant step).
"""

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.symbolic import abs as sabs
from pydrake.symbolic import cos, if_then_else, sin
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.sensors import Accelerometer, Gyroscope

from idse.errors import IdseError
from idse.units import ENCODER_CENTER_COUNT, ENCODER_COUNTS_PER_REV, STANDARD_GRAVITY, rad
from models.parameters import ArmParameters, BusParameters, CameraParameters, ImuParameters, replace
from systems.comm import (
    BlockPorts,
    add_merged_symbolic_block,
    add_symbolic_block,
    clip_expression,
    export_ports,
    gaussian_noise_expressions,
    lcg_seeds,
    register_state_initializer,
    round_expression,
)

RAW_LIMIT = 32767.0
"""MPU-6000 16-bit two's-complement output; a sample at +-32767 (or -32768) is flagged saturated."""
_RAD_PER_DEG = rad(1.0)


def _keep(rows: list, names: Sequence[str] | None) -> list:
    """The (port name, expressions) rows named in ``names`` (all if None): a flat block built with only the ports
    its caller connects has fewer leaves and cache entries in the loop (a single port needs no Demultiplexer)."""
    if names is None:
        return rows
    unknown = set(names) - {name for name, _ in rows}
    if unknown:
        raise IdseError(f"outputs: unknown port(s) {sorted(unknown)} (known: {', '.join(n for n, _ in rows)})")
    return [row for row in rows if row[0] in names]


# ------------------------------------------------------------------------------------------------------------
# IMU
# ------------------------------------------------------------------------------------------------------------


def gyro_lsb_per_rad_s(params: ImuParameters) -> float:
    """Gyro scale in LSB per rad/s (131 LSB/(deg/s) at +-250 deg/s)."""
    return params.gyro_sensitivity_lsb_per_dps / _RAD_PER_DEG


def accel_lsb_per_m_s2(params: ImuParameters) -> float:
    """Accelerometer scale in LSB per m/s^2 (16384 LSB/g at +-2 g)."""
    return params.accel_sensitivity_lsb_per_g / STANDARD_GRAVITY


def add_imu_group_leaves(builder: DiagramBuilder, plant: MultibodyPlant, mounts: Sequence[tuple],
                         params: ImuParameters | None = None, delay_samples: int = 0,
                         name: str = "imu", outputs: Sequence[str] | None = None) -> list[BlockPorts]:
    """Add several IMUs sharing one digitizer (fewer leaves in the loop); ``mounts`` = [(body, X_BS, seed), ...].

    Returns one ``BlockPorts`` per mount, with the ``Imu`` port names (only those in ``outputs`` if given).
    """
    return _add_imu_group(builder, plant, mounts, params, delay_samples, name, outputs)[0]


def _add_imu_group(builder: DiagramBuilder, plant: MultibodyPlant, mounts: Sequence[tuple], params, delay_samples: int,
                   name: str, outputs: Sequence[str] | None, extra_blocks: Sequence[tuple] = ()):
    """``add_imu_group_leaves`` whose digitizer also evaluates ``extra_blocks`` ((inputs, build, num_states) of
    other blocks sampled at the IMU period, see ``systems.comm.add_merged_symbolic_block``); returns
    (IMU ports, [(in_ports, out_ports, state_offset) per extra block], the merged system or None)."""
    keep = None if outputs is None else set(outputs)
    if keep is not None and not keep <= {"gyro_raw", "accel_raw", "gyro", "accel", "saturated"}:
        raise IdseError(f"imu outputs: unknown port(s) in {sorted(keep)}")
    params = params or ImuParameters()
    if not params.rate_hz > 0:
        raise IdseError(f"imu.rate_hz: must be positive, got {params.rate_hz}")
    if delay_samples < 0:
        raise IdseError(f"imu.delay_samples: must be >= 0, got {delay_samples}")
    period = 1.0 / params.rate_hz
    g_scale, a_scale = gyro_lsb_per_rad_s(params), accel_lsb_per_m_s2(params)
    bw = math.sqrt(params.rate_hz / 2.0)
    sigma = [params.gyro_noise_density_dps * _RAD_PER_DEG * bw] * 3 + \
            [params.accel_noise_density_g * STANDARD_GRAVITY * bw] * 3
    walk = [params.gyro_bias_walk_dps * _RAD_PER_DEG * math.sqrt(period)] * 3 + \
           [params.accel_bias_walk_g * STANDARD_GRAVITY * math.sqrt(period)] * 3
    bias0 = [params.gyro_bias_dps * _RAD_PER_DEG] * 3 + [params.accel_bias_g * STANDARD_GRAVITY] * 3
    scale = [g_scale] * 3 + [a_scale] * 3
    use_walk = any(w > 0 for w in walk)
    n_noise = 12 if use_walk else 6
    d = delay_samples
    # State per IMU: [noise generators (n_noise), bias drift (6), raw shift register (6 (d + 1)), newest first].
    per = n_noise + 6 + 6 * (d + 1)
    seeds = [lcg_seeds(seed, n_noise) for _, _, seed in mounts]
    gravity = plant.gravity_field().gravity_vector()
    sensors = [(builder.AddSystem(Gyroscope(body, X_BS or RigidTransform())),
                builder.AddSystem(Accelerometer(body, X_BS or RigidTransform(), gravity))) for body, X_BS, _ in mounts]

    def build(u, x):
        outputs, dynamics = [], []
        for k in range(len(mounts)):
            xk = x[k * per:(k + 1) * per]
            true = list(u[f"gyro{k}"]) + list(u[f"accel{k}"])
            gen, bias, raw = xk[:n_noise], xk[n_noise:n_noise + 6], xk[n_noise + 6:]
            normals, gen_next = gaussian_noise_expressions(gen, seeds[k])
            dynamics += list(gen_next)
            dynamics += [bias[i] + walk[i] * normals[6 + i] if use_walk else 0.0 * bias[i] for i in range(6)]
            for i in range(6):
                measured = true[i] + bias0[i] + bias[i] + sigma[i] * normals[i]
                dynamics.append(clip_expression(round_expression(measured * scale[i]), -RAW_LIMIT - 1, RAW_LIMIT))
            dynamics += [raw[i] for i in range(6 * d)]
            out = raw[6 * d:]
            outputs += [
                (f"{k}:gyro_raw", list(out[:3])),
                (f"{k}:accel_raw", list(out[3:])),
                (f"{k}:gyro", [out[i] / g_scale for i in range(3)]),
                (f"{k}:accel", [out[3 + i] / a_scale for i in range(3)]),
                (f"{k}:saturated", [if_then_else(sabs(out[i]) >= RAW_LIMIT, 1.0, 0.0) for i in range(6)]),
            ]
        if keep is not None:
            outputs = [row for row in outputs if row[0].split(":", 1)[1] in keep]
        return outputs, dynamics

    inputs = [(f"{kind}{k}", 3) for k in range(len(mounts)) for kind in ("gyro", "accel")]
    if extra_blocks:
        merged, system = add_merged_symbolic_block(builder, f"{name}_digitizer",
                                                   [(inputs, build, per * len(mounts)), *extra_blocks], period)
        (dig_in, dig_out, _), extra_ports = merged[0], merged[1:]
    else:
        dig_in, dig_out = add_symbolic_block(builder, f"{name}_digitizer", inputs, build, per * len(mounts), period)
        extra_ports, system = [], None
    result = []
    for k, (gyro, accel) in enumerate(sensors):
        builder.Connect(gyro.get_output_port(), dig_in[f"gyro{k}"])
        builder.Connect(accel.get_output_port(), dig_in[f"accel{k}"])
        ins = {
            "body_poses": (gyro.GetInputPort("body_poses"), accel.GetInputPort("body_poses")),
            "body_spatial_velocities": (gyro.GetInputPort("body_spatial_velocities"),
                                        accel.GetInputPort("body_spatial_velocities")),
            "body_spatial_accelerations": (accel.GetInputPort("body_spatial_accelerations"),),
        }
        outs = {key.split(":", 1)[1]: port for key, port in dig_out.items() if key.startswith(f"{k}:")}
        result.append(BlockPorts(ins, outs))
    return result, extra_ports, system


def add_imu_leaves(builder: DiagramBuilder, plant: MultibodyPlant, body, X_BS: RigidTransform | None = None,
                   params: ImuParameters | None = None, seed: int = 0, delay_samples: int = 0,
                   name: str = "imu") -> BlockPorts:
    """Add the ``Imu`` leaves flat into ``builder`` (arguments as ``Imu``); returns its ports."""
    return add_imu_group_leaves(builder, plant, [(body, X_BS, seed)], params, delay_samples, name)[0]


class Imu(Diagram):
    """A 3-axis gyro plus 3-axis accelerometer on a body of a MultibodyPlant, digitized as the MPU-6000 reports.

    Constructor: ``Imu(plant, body, X_BS=RigidTransform(), params=ImuParameters(), seed=0, delay_samples=0)``.
    Input ports (connect from the plant's ports of the same names): ``body_poses``, ``body_spatial_velocities``,
    ``body_spatial_accelerations``. Output ports, sampled at ``params.rate_hz`` and held, published
    ``delay_samples`` samples late (the XBee link): ``gyro_raw`` (3, LSB), ``accel_raw`` (3, LSB), ``gyro`` (3,
    rad/s, from the raw value), ``accel`` (3, m/s^2, specific force a - g in the sensor frame, from the raw value),
    ``saturated`` (6, 1.0 where the raw sample sits at the +-32767 limit).

    Per sample: measured = true + bias + white noise (sigma = density * sqrt(rate/2), ASSUMED: the on-chip low-pass
    at the Nyquist frequency); bias random walk of ``gyro_bias_walk_dps`` deg/s/sqrt(s) (and ``accel_bias_walk_g``);
    raw = round(measured * sensitivity) clamped to -32768..32767. Noise comes from Park-Miller generators seeded by
    ``seed`` inside the block: runs are deterministic with no reseeding step. ``add_imu`` adds it flat.
    """

    def __init__(self, plant: MultibodyPlant, body, X_BS: RigidTransform | None = None,
                 params: ImuParameters | None = None, seed: int = 0, delay_samples: int = 0) -> None:
        super().__init__()
        self.params, self.seed = params or ImuParameters(), seed
        builder = DiagramBuilder()
        ports = add_imu_leaves(builder, plant, body, X_BS, params, seed, delay_samples)
        _export_fanout(builder, ports)
        builder.BuildInto(self)


def _export_fanout(builder: DiagramBuilder, ports: BlockPorts) -> None:
    """Export ports whose input entries may be tuples of leaf inputs (one diagram input feeding several)."""
    for name, targets in ports.inputs.items():
        targets = targets if isinstance(targets, tuple) else (targets,)
        builder.ExportInput(targets[0], name)
        for t in targets[1:]:
            builder.ConnectInput(name, t)
    for name, port in ports.outputs.items():
        builder.ExportOutput(port, name)


def add_imu(builder: DiagramBuilder, plant, body, params: ImuParameters | None = None, *, name: str = "imu",
            ideal: bool = False, noise: bool = True, seed: int = 0, X_BS: RigidTransform | None = None,
            delay_samples: int = 0) -> BlockPorts:
    """Add an ``Imu`` flat into ``builder``, wired to the plant's pose, velocity and acceleration outputs.

    ``plant`` a MultibodyPlant or ArmHandles; ``body`` a body or its name. ``noise`` False drops white noise and
    bias walk; ``ideal`` True gives only the exact ``gyro`` and ``accel`` (SI, continuous, no raw ports).
    """
    if hasattr(plant, "plant"):
        instance = plant.instance
        plant = plant.plant
        body = plant.GetBodyByName(body, instance) if isinstance(body, str) else body
    elif isinstance(body, str):
        body = plant.GetBodyByName(body)
    params = params or ImuParameters()
    if not noise:
        params = replace(params, gyro_noise_density_dps=0.0, accel_noise_density_g=0.0, gyro_bias_walk_dps=0.0,
                         accel_bias_walk_g=0.0)
    sources = {
        "body_poses": plant.get_body_poses_output_port(),
        "body_spatial_velocities": plant.get_body_spatial_velocities_output_port(),
        "body_spatial_accelerations": plant.get_body_spatial_accelerations_output_port(),
    }
    if ideal:
        X_BS = X_BS or RigidTransform()
        gyro = builder.AddSystem(Gyroscope(body, X_BS))
        accel = builder.AddSystem(Accelerometer(body, X_BS, plant.gravity_field().gravity_vector()))
        for sensor in (gyro, accel):
            for k in range(sensor.num_input_ports()):
                port = sensor.get_input_port(k)
                builder.Connect(sources[port.get_name()], port)
        return BlockPorts({}, {"gyro": gyro.get_output_port(), "accel": accel.get_output_port()})
    ports = add_imu_leaves(builder, plant, body, X_BS, params, seed, delay_samples, name)
    for port_name, targets in ports.inputs.items():
        for t in targets:
            builder.Connect(sources[port_name], t)
    return ports


def add_imus(builder: DiagramBuilder, plant, mounts: dict, params: ImuParameters | None = None, *,
             noise: bool = True, seed: int = 0, delay_samples: int = 0,
             outputs: Sequence[str] | None = None) -> dict[str, BlockPorts]:
    """Several IMUs sharing one digitizer (3 leaves fewer per extra IMU than separate ``add_imu`` calls).

    ``mounts``: name -> body, body name, or (body, X_BS). IMU k is seeded ``seed + k``. Returns name ->
    ``BlockPorts`` with the ``Imu`` output names (only those in ``outputs`` if given), wired to the plant like
    ``add_imu``.
    """
    return _add_imus(builder, plant, mounts, params, noise, seed, delay_samples, outputs)[0]


def _add_imus(builder, plant, mounts: dict, params, noise: bool, seed: int, delay_samples: int, outputs,
              extra_blocks: Sequence[tuple] = ()):
    """``add_imus`` with ``extra_blocks`` merged into the digitizer (see ``_add_imu_group``)."""
    instance = plant.instance if hasattr(plant, "plant") else None
    plant = plant.plant if hasattr(plant, "plant") else plant
    params = params or ImuParameters()
    if not noise:
        params = replace(params, gyro_noise_density_dps=0.0, accel_noise_density_g=0.0, gyro_bias_walk_dps=0.0,
                         accel_bias_walk_g=0.0)
    resolved = []
    for k, spec in enumerate(mounts.values()):
        body, X_BS = spec if isinstance(spec, tuple) else (spec, None)
        if isinstance(body, str):
            body = plant.GetBodyByName(body, instance) if instance is not None else plant.GetBodyByName(body)
        resolved.append((body, X_BS, seed + k))
    groups, extra_ports, system = _add_imu_group(builder, plant, resolved, params, delay_samples, "imu", outputs,
                                                 extra_blocks)
    sources = {
        "body_poses": plant.get_body_poses_output_port(),
        "body_spatial_velocities": plant.get_body_spatial_velocities_output_port(),
        "body_spatial_accelerations": plant.get_body_spatial_accelerations_output_port(),
    }
    for ports in groups:
        for port_name, targets in ports.inputs.items():
            for t in targets:
                builder.Connect(sources[port_name], t)
    return dict(zip(mounts, groups)), extra_ports, system


# ------------------------------------------------------------------------------------------------------------
# Joint encoders
# ------------------------------------------------------------------------------------------------------------


def add_joint_encoder_leaves(builder: DiagramBuilder, n: int, period: float, delay_samples: int = 0,
                             counts_per_rev: int = ENCODER_COUNTS_PER_REV, state_select=None,
                             quantize: bool = True, outputs: Sequence[str] | None = None) -> BlockPorts:
    """Add the ``JointEncoders`` leaves flat into ``builder`` (arguments as ``JointEncoders``); returns its ports.

    ``state_select`` = (width, indices): the input takes a wider vector (the plant state) and reads the indices.
    ``quantize`` False keeps the sampling, delay and finite difference but not the rounding to counts.
    ``outputs``: build only these ports (default all three).
    """
    spec, build, num_states, initial = _joint_encoder_parts(n, period, delay_samples, counts_per_rev, state_select,
                                                            quantize, outputs)
    ports = BlockPorts(*add_symbolic_block(builder, "joint_encoders", [spec], build, num_states, period))
    register_state_initializer(ports.input("joint_position").get_system(),
                               lambda context, angles: context.SetDiscreteState(initial(angles)))
    return ports


def _joint_encoder_parts(n: int, period: float, delay_samples: int, counts_per_rev: int, state_select, quantize: bool,
                         keep: Sequence[str] | None):
    """(input spec, build, number of states, initial state from angles) of ``JointEncoders``."""
    if n < 1 or not period > 0 or delay_samples < 0:
        raise IdseError(f"encoder: need n >= 1, period > 0, delay >= 0; got {n}, {period}, {delay_samples}")
    per_rad = counts_per_rev / (2.0 * math.pi)
    center = ENCODER_CENTER_COUNT if counts_per_rev == ENCODER_COUNTS_PER_REV else counts_per_rev // 2
    d = delay_samples

    def build(u, x):
        # State: [newest counts (n), newest speed (n), started, older (counts, speed) pairs (2n d)].
        c, vel, started, old = x[:n], x[n:2 * n], x[2 * n], x[2 * n + 1:]
        q = u["joint_position"]
        new = [clip_expression(round_expression(q[i] * per_rad) if quantize else q[i] * per_rad, -center,
                               counts_per_rev - 1 - center) for i in range(n)]
        dynamics = new + [if_then_else(started > 0.5, (new[i] - c[i]) / (per_rad * period), 0.0)
                          for i in range(n)] + [1.0 + 0.0 * started]
        dynamics += list(c) + list(vel) + [old[i] for i in range(2 * n * (d - 1))] if d else []
        pub_c, pub_v = (c, vel) if d == 0 else (old[2 * n * (d - 1):2 * n * (d - 1) + n], old[2 * n * (d - 1) + n:])
        outputs = [
            ("position_raw", [pub_c[i] + center for i in range(n)]),
            ("position", [pub_c[i] / per_rad for i in range(n)]),
            ("velocity_estimated", list(pub_v)),
        ]
        return _keep(outputs, keep), dynamics

    spec = ("joint_position", n) if state_select is None else ("joint_position", *state_select)

    def initial(angles: np.ndarray) -> np.ndarray:
        """Counts of ``angles`` in every register slot, zero speed, 'started' set: no spike on the first read."""
        c = np.clip(np.rint(angles * per_rad) if quantize else angles * per_rad, -center, counts_per_rev - 1 - center)
        pair = np.concatenate([c, np.zeros(n)])
        return np.concatenate([pair, [1.0], np.tile(pair, d)])

    return spec, build, 2 * n + 1 + 2 * n * d, initial


class JointEncoders(Diagram):
    """n 12-bit absolute joint encoders read every ``period``, with a finite-difference speed estimate.

    Constructor: ``JointEncoders(n, period, delay_samples=0, counts_per_rev=4096)``. Input port
    ``joint_position`` (n, rad). Output ports (held between reads, published ``delay_samples`` reads late, the
    bus's measurement delay): ``position_raw`` (n, counts, 2048 = zero angle, clamped 0..4095), ``position`` (n,
    rad, quantized), ``velocity_estimated`` (n, rad/s: difference of the last two quantized reads over
    ``period``, 0 on the first read), like the PC computing speed from successive present positions.
    ``add_joint_encoders`` adds it flat.
    """

    def __init__(self, n: int, period: float, delay_samples: int = 0,
                 counts_per_rev: int = ENCODER_COUNTS_PER_REV) -> None:
        super().__init__()
        self.period = period
        builder = DiagramBuilder()
        ports = add_joint_encoder_leaves(builder, n, period, delay_samples, counts_per_rev)
        export_ports(builder, ports.inputs, ports.outputs)
        builder.BuildInto(self)


def add_joint_encoders(builder: DiagramBuilder, handles, period: float, delay_samples: int = 0) -> BlockPorts:
    """Add ``JointEncoders`` for the active joints of ``handles`` flat, fed from the plant state."""
    plant = handles.plant
    nx = plant.num_positions() + plant.num_velocities()
    ports = add_joint_encoder_leaves(builder, len(handles.joint_names), period, delay_samples,
                                     state_select=(nx, handles.joint_q))
    builder.Connect(plant.get_state_output_port(), ports.input("joint_position"))
    return ports


def add_sampled_quantizer(builder: DiagramBuilder, name: str, width: int, period: float, delay_samples: int = 0,
                          step: float | None = None) -> BlockPorts:
    """Sample ``u`` every ``period``, round to multiples of ``step`` (None: no rounding), publish ``delay_samples``
    samples late as ``y``: a bus register read (e.g. present current in 4.5 mA units)."""
    d = delay_samples
    build, num_states = _sampled_quantizer_parts(width, delay_samples, step)
    ports = BlockPorts(*add_symbolic_block(builder, name, [("u", width)], build, num_states, period))
    register_state_initializer(ports.input("u").get_system(),
                               lambda ctx, value: ctx.SetDiscreteState(np.tile(value, d + 1)))
    return ports


def _sampled_quantizer_parts(width: int, d: int, step: float | None):
    """(build, number of states) of ``add_sampled_quantizer``; the initial state of a value is it tiled d + 1 times."""

    def build(u, x):
        new = [round_expression(u["u"][i] / step) * step if step else 1.0 * u["u"][i] for i in range(width)]
        return [("y", list(x[width * d:width * (d + 1)]))], new + [x[i] for i in range(width * d)]

    return build, width * (d + 1)


def add_bus_sensors(builder: DiagramBuilder, handles, current, mounts: dict, bus: BusParameters,
                    imu: ImuParameters | None = None, *, quantize: bool = True, noise: bool = True,
                    seed: int = 0) -> tuple[BlockPorts, BlockPorts, dict[str, BlockPorts]]:
    """The station's bus-rate sensors: (joint encoders, present current register, IMUs by mount name).

    The same blocks as ``add_joint_encoder_leaves`` (fed from the plant state of ``handles``; ports ``position``,
    ``velocity_estimated``), ``add_sampled_quantizer`` (``current``, an output port of the motor currents, in
    4.5 mA units unless ``quantize`` is False; port ``y``), published ``bus.measurement_delay_samples`` samples
    late, and ``add_imus`` (ports ``gyro``, ``accel``) published ``imu.delay_samples`` late (XBee, not the
    bus). When the IMU rate equals the bus rate the three share
    ONE symbolic system (same expressions, same sampling instants: identical results, four leaves fewer per plant
    step); otherwise they are added separately.
    """
    from idse.units import CURRENT_A_PER_UNIT

    plant = handles.plant
    n = len(handles.joint_names)
    nx = plant.num_positions() + plant.num_velocities()
    d = bus.measurement_delay_samples
    imu = imu or ImuParameters()
    step = CURRENT_A_PER_UNIT if quantize else None
    enc_outputs = ("position", "velocity_estimated")
    if not (imu.rate_hz > 0 and 1.0 / imu.rate_hz == bus.period_s):
        enc = add_joint_encoder_leaves(builder, n, bus.period_s, d, state_select=(nx, handles.joint_q),
                                       quantize=quantize, outputs=enc_outputs)
        builder.Connect(plant.get_state_output_port(), enc.input("joint_position"))
        cur = add_sampled_quantizer(builder, "present_current", n, bus.period_s, d, step)
        builder.Connect(current, cur.input("u"))
        imus = add_imus(builder, handles, mounts, imu, noise=noise, seed=seed, delay_samples=imu.delay_samples,
                        outputs=("gyro", "accel"))
        return enc, cur, imus
    enc_spec, enc_build, enc_states, enc_initial = _joint_encoder_parts(
        n, bus.period_s, d, ENCODER_COUNTS_PER_REV, (nx, handles.joint_q), quantize, enc_outputs)
    cur_build, cur_states = _sampled_quantizer_parts(n, d, step)
    imus, extra, system = _add_imus(builder, handles, mounts, imu, noise, seed, imu.delay_samples, ("gyro", "accel"),
                                    [([enc_spec], enc_build, enc_states), ([("u", n)], cur_build, cur_states)])
    (enc_in, enc_out, enc_at), (cur_in, cur_out, cur_at) = extra
    builder.Connect(plant.get_state_output_port(), enc_in["joint_position"])
    builder.Connect(current, cur_in["u"])
    enc, cur = BlockPorts(enc_in, enc_out), BlockPorts(cur_in, cur_out)
    enc_ports = {int(port.get_index()) for port in enc_out.values()}
    cur_ports = {int(port.get_index()) for port in cur_out.values()}

    def initial(context, value: np.ndarray, output) -> bool:
        """Start the encoder or current registers at ``value`` (by the output port it was given for)."""
        if output in enc_ports:
            at, slot = enc_at, enc_initial(value)
        elif output in cur_ports:
            at, slot = cur_at, np.tile(value, d + 1)
        else:
            return False
        x = context.get_discrete_state_vector().CopyToVector()
        x[at:at + slot.size] = slot
        context.SetDiscreteState(x)
        return True

    register_state_initializer(system, initial, by_output=True)
    return enc, cur, imus


def add_joint_measurements(builder: DiagramBuilder, joint_state, current, n: int, bus: BusParameters | None = None,
                           quantize: bool = True) -> dict:
    """The PC's joint measurements over the bus: {"arm.position_measured", "arm.velocity_estimated",
    "arm.current_measured"} output ports.

    ``joint_state`` an output port of [q; v] (2n), ``current`` an output port of the motor currents (n, A).
    Positions: ``JointEncoders`` at the bus period with the measurement delay (12-bit unless ``quantize`` is
    False); speed: their finite difference; current: the present current register (4.5 mA) read likewise.
    """
    from idse.units import CURRENT_A_PER_UNIT

    bus = bus or BusParameters()
    enc = add_joint_encoder_leaves(builder, n, bus.period_s, bus.measurement_delay_samples,
                                   state_select=(2 * n, np.arange(n)), quantize=quantize)
    builder.Connect(joint_state, enc.input("joint_position"))
    cur = add_sampled_quantizer(builder, "present_current", n, bus.period_s, bus.measurement_delay_samples,
                                CURRENT_A_PER_UNIT if quantize else None)
    builder.Connect(current, cur.input("u"))
    return {"arm.position_measured": enc["position"], "arm.velocity_estimated": enc["velocity_estimated"],
            "arm.current_measured": cur["y"]}


# ------------------------------------------------------------------------------------------------------------
# Camera (no rendering): the base mark seen from 2.5 m
# ------------------------------------------------------------------------------------------------------------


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
        return _keep(rows, outputs), dynamics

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
