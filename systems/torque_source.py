"""Joints without a servo (``servo: none``): an ideal torque source in simulation, under the scenario's joint PD.

Station side (``add_split_actuators``): ``arm.command`` is split by joint; the servoed joints' entries go to the
servo (or motor) block, the torque-source joints' entries are joint torques in N m put straight on the plant's
actuation (no motor dynamics, no current or voltage limit, no quantisation). Controller side (``add_torque_pd``):
the torque of each such joint, tau = kp (q_ref - q) + kd (qd_ref - qd) on the measured joint, held at the
controller's period. Both are matrix gains, multiplexers and one zero-order hold for all joints (C++ primitives),
added only when the arm has such a joint.
"""

import dataclasses
import itertools
from collections.abc import Sequence

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain, Multiplexer, ZeroOrderHold

from models.parameters import ArmParameters, torque_source_joints

MAX_GRID_JOINTS = 6
"""The inertia grid takes 3 angles per active joint (3^6 = 729 mass matrices at most)."""


def joint_split(params: ArmParameters, joint_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """(indices of the servoed joints, indices of the torque-source joints) in ``joint_names``."""
    torque = set(torque_source_joints(params, joint_names))
    servoed = np.array([i for i, j in enumerate(joint_names) if j not in torque], dtype=int)
    return servoed, np.array([i for i, j in enumerate(joint_names) if j in torque], dtype=int)


def selector(rows: np.ndarray, n: int) -> np.ndarray:
    """(len(rows) x n) matrix picking entries ``rows`` of an n-vector."""
    s = np.zeros((len(rows), n))
    s[np.arange(len(rows)), rows] = 1.0
    return s


def subset_handles(handles, rows: np.ndarray):
    """``handles`` restricted to the active joints ``rows`` (the servo blocks wire their joints from it)."""
    return dataclasses.replace(handles, joint_names=[handles.joint_names[i] for i in rows],
                               joint_q=np.asarray(handles.joint_q)[rows], joint_v=np.asarray(handles.joint_v)[rows])


def joint_inertias(params: ArmParameters, joint_names: Sequence[str]) -> dict[str, float]:
    """kg m^2, the smallest inertia each named torque-source joint shows over the zero pose and a grid of 3 angles
    per active joint (lower limit, middle, upper limit): its apparent inertia 1 / (M_FF^-1)_jj with the base and
    the other joints without a servo free (F) and the servoed joints held (their servos are far stiffer). The
    smallest, so that the joint PD's natural frequency sqrt(Kp / I) and derivative rate Kd / I stay within the
    scenario's everywhere: a lighter configuration under larger gains loses its phase margin to the bus delays."""
    from models.plant import make_plant

    handles = make_plant(params, 0.0)
    plant = handles.plant
    ctx = plant.CreateDefaultContext()
    limits = [(params.joints[j].lower_limit, params.joints[j].upper_limit) for j in handles.joint_names]
    points = 3 if len(limits) <= MAX_GRID_JOINTS else 2
    axes = [np.linspace(lo, hi, points) for lo, hi in limits]
    torque = set(torque_source_joints(params, handles.joint_names))
    free = np.concatenate([handles.base_v, [v for j, v in zip(handles.joint_names, handles.joint_v) if j in torque]])
    at = {j: 3 + k for k, j in enumerate(j for j in handles.joint_names if j in torque)}
    least = dict.fromkeys(joint_names, np.inf)
    for q in itertools.chain([np.zeros(len(limits))], itertools.product(*axes)):
        plant.SetPositions(ctx, handles.positions(np.zeros(3), np.asarray(q, dtype=float)))
        compliance = np.linalg.inv(plant.CalcMassMatrix(ctx)[np.ix_(free, free)])
        for j in joint_names:
            least[j] = min(least[j], 1.0 / compliance[at[j], at[j]])
    return {j: float(v) for j, v in least.items()}


def torque_pd_gains(params: ArmParameters, joint_names: Sequence[str], kp_accel: float,
                    kd_accel: float) -> dict[str, dict[str, float]]:
    """The joint PD of each torque-source joint in ``joint_names``: the scenario's joint-space PD (``kp_accel``
    1/s^2, ``kd_accel`` 1/s: natural frequency sqrt(kp), damping ratio kd / (2 sqrt(kp)) on a unit inertia) times
    the joint's inertia ``joint_inertias``: {joint: {"Kp": N m/rad, "Kd": N m s/rad, "I_eff": kg m^2}}."""
    inertia = joint_inertias(params, joint_names)
    return {j: {"Kp": kp_accel * inertia[j], "Kd": kd_accel * inertia[j], "I_eff": inertia[j]} for j in joint_names}


def add_torque_pd(builder: DiagramBuilder, n: int, rows: np.ndarray, kp: Sequence[float], kd: Sequence[float],
                  period: float, offset: float) -> tuple[Multiplexer, object]:
    """tau = kp (q_ref - q) + kd (qd_ref - qd) of the joints ``rows`` of n, held every ``period`` from ``offset``:
    (the Multiplexer whose inputs 0..3 take q_ref, qd_ref, q, qd (n each), the torque output port (len(rows)))."""
    k = len(rows)
    s = selector(rows, n)
    kp_m, kd_m = np.diag(np.asarray(kp, dtype=float)) @ s, np.diag(np.asarray(kd, dtype=float)) @ s
    law = np.hstack([kp_m, kd_m, -kp_m, -kd_m])
    mux = builder.AddNamedSystem("torque_pd_inputs", Multiplexer([n, n, n, n]))
    gain = builder.AddNamedSystem("torque_pd", MatrixGain(law))
    hold = builder.AddNamedSystem("torque_pd_hold", ZeroOrderHold(period, k, offset))
    builder.Connect(mux.get_output_port(), gain.get_input_port())
    builder.Connect(gain.get_output_port(), hold.get_input_port())
    return mux, hold.get_output_port()


def merge_commands(builder: DiagramBuilder, n: int, servoed: np.ndarray, torque: np.ndarray, servo_command,
                   torque_command):
    """The n-wide ``arm.command`` from the servoed joints' (``servo_command``, None when there are none) and the
    torque-source joints' entries."""
    widths = ([len(servoed)] if servo_command is not None else []) + [len(torque)]
    rows = np.concatenate([servoed, torque]) if servo_command is not None else torque
    place = selector(rows, n).T  # entry k of the stacked vector to joint rows[k]
    mux = builder.AddNamedSystem("command_merge", Multiplexer(widths))
    if servo_command is not None:
        builder.Connect(servo_command, mux.get_input_port(0))
    builder.Connect(torque_command, mux.get_input_port(len(widths) - 1))
    gain = builder.AddNamedSystem("command_place", MatrixGain(place))
    builder.Connect(mux.get_output_port(), gain.get_input_port())
    return gain.get_output_port()


def add_split_actuators(builder: DiagramBuilder, handles, servoed: np.ndarray, torque: np.ndarray,
                        add_servo_block, target: str, voltage: str) -> dict:
    """The actuators of an arm with torque-source joints: ``add_servo_block(sub_handles)`` builds the servo (or
    motor) block of the servoed joints (not called when there are none) without wiring its torque and returns its
    ports (``target`` its command input, ``voltage`` its voltage output); this adds the command split, the torque
    path and the actuation. Returns {"targets": the input ports the n-wide command feeds, "servo": the block's
    ports or None, "torque": the torque-source joints' applied torques (len(torque)), "current", "voltage": n-wide
    (0 on the torque-source joints: no motor)}."""
    from systems.motor import actuation_matrix

    plant = handles.plant
    n = len(handles.joint_names)
    m = len(servoed)
    pick_torque = builder.AddNamedSystem("torque_source", MatrixGain(selector(torque, n)))
    place = selector(np.concatenate([servoed, torque]).astype(int), n).T
    actuation = builder.AddNamedSystem("joint_actuation", MatrixGain(actuation_matrix(handles) @ place))
    out: dict = {"targets": [pick_torque.get_input_port()], "servo": None, "torque": pick_torque.get_output_port()}
    if m:
        ports = add_servo_block(subset_handles(handles, servoed))
        pick_servo = builder.AddNamedSystem("servo_command", MatrixGain(selector(servoed, n)))
        builder.Connect(pick_servo.get_output_port(), ports.input(target))
        out["targets"].append(pick_servo.get_input_port())
        mux = builder.AddNamedSystem("joint_torques", Multiplexer([m, len(torque)]))
        builder.Connect(ports.output("torque"), mux.get_input_port(0))
        builder.Connect(pick_torque.get_output_port(), mux.get_input_port(1))
        builder.Connect(mux.get_output_port(), actuation.get_input_port())
        spread = selector(servoed, n).T
        for name, port in (("current", "current"), ("voltage", voltage)):
            gain = builder.AddNamedSystem(f"{name}_by_joint", MatrixGain(spread))
            builder.Connect(ports.output(port), gain.get_input_port())
            out[name] = gain.get_output_port()
        out["servo"] = ports
    else:
        builder.Connect(pick_torque.get_output_port(), actuation.get_input_port())
        zeros = builder.AddNamedSystem("no_motors", ConstantVectorSource(np.zeros(n)))
        out["current"] = out["voltage"] = zeros.get_output_port()
    builder.Connect(actuation.get_output_port(), plant.get_actuation_input_port())
    return out
