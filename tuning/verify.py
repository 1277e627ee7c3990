"""Nonlinear check of tuned gains: a Drake diagram of the configuration's plant, DC motors and the digital PID.

The MultibodyPlant (discrete, ``spec.plant_time_step_s``) carries the configuration's locked joints welded and the
free planar base. The motors are ``systems.motor.DcMotors`` (voltage clamped at the supply, current clamped at the
stall current), with each joint's back-EMF damping eta N^2 Kt Ke / R on the joint (``apply_back_emf_damping``:
integrated implicitly by the plant, docs/drake.md). One joint steps while the other joints' controllers hold
their angles.
"""

from dataclasses import asdict, dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, MatrixGain

from models.configurations import active_joint_names
from models.parameters import ArmParameters, ServoRegisters
from models.plant import add_arm, arm_handles
from systems.controllers import DigitalPid
from systems.motor import add_dc_motors, apply_back_emf_damping, servos_for_joints
from systems.servo import add_servos
from tuning.pd_design import JointModel
from tuning.tuner import StepMetrics, step_metrics


def _input(block, name: str):
    """Input port ``name`` of a system or of a flat block's port set (``systems.comm.BlockPorts``)."""
    return block.GetInputPort(name) if hasattr(block, "GetInputPort") else block.input(name)


def _output(block, name: str):
    """Output port ``name`` of a system or of a flat block's port set."""
    return block.GetOutputPort(name) if hasattr(block, "GetOutputPort") else block.output(name)


@dataclass
class NonlinearResult:
    """Metrics of the nonlinear step of one joint, plus how well the other joints held and the base moved."""

    metrics: StepMetrics
    hold_error_rad: float
    """Largest |deviation| of the other active joints from their start angles."""
    base_yaw_change_rad: float
    start: list[float]
    """Active-joint start angles (rad)."""
    static_error_rad: float = 0.0
    """Largest |sag| of the active joints from ``start`` after settling under gravity (0 without gravity load)."""

    def as_dict(self) -> dict:
        return {**self.metrics.as_dict(), "hold_error_rad": self.hold_error_rad,
                "base_yaw_change_rad": self.base_yaw_change_rad, "start": self.start,
                "static_error_rad": self.static_error_rad}


def simulate_step(params: ArmParameters, models: list[JointModel], gains: np.ndarray, joint: str, step: float,
                  horizon: float, start: np.ndarray, period: float = 1e-3, derivative_filter_s: float = 0.0,
                  time_step: float = 1e-3, current_limit: np.ndarray | None = None,
                  registers: np.ndarray | None = None, settle_s: float = 0.0):
    """Simulate a ``step`` on ``joint`` from ``start``; returns (t, q (n, T), current (n, T), voltage (n, T), yaw).

    With ``settle_s`` > 0 the loop first holds ``start`` for that long (a gravity-loaded arm sags to its static
    error), then steps; the returned traces are the step window only, with t = 0 at the step.

    ``models`` and ``gains`` (rows Kp, Ki, Kd) cover every active joint, in active-joint order. With ``registers``
    ((n, 3) P, I, D) the loop is instead the servo firmware PID (``systems.servo.Servos``, firmware period
    ``period``) fed the goal position; ``gains`` is then unused.
    """
    plant = MultibodyPlant(time_step)
    add_arm(plant, params)
    names = active_joint_names(params)
    servos = servos_for_joints(params, names)
    apply_back_emf_damping(plant, names, servos)
    plant.Finalize()
    handles = arm_handles(plant, params)
    n = len(handles.joint_names)
    nq, nv = plant.num_positions(), plant.num_velocities()
    builder = DiagramBuilder()
    builder.AddSystem(plant)
    if current_limit is None:
        current_limit = np.array([m.stall_current for m in models])
    select_q = np.zeros((n, nq + nv))
    select_v = np.zeros((n, nq + nv))
    select_yaw = np.zeros((1, nq + nv))
    select_yaw[0, handles.base_q[2]] = 1.0
    for j in range(n):
        select_q[j, handles.joint_q[j]] = 1.0
        select_v[j, nq + handles.joint_v[j]] = 1.0
    q_sel = builder.AddSystem(MatrixGain(select_q))
    v_sel = builder.AddSystem(MatrixGain(select_v))
    yaw_sel = builder.AddSystem(MatrixGain(select_yaw))
    state = plant.get_state_output_port()
    for sel in (q_sel, v_sel, yaw_sel):
        builder.Connect(state, sel.get_input_port())
    if registers is None:
        motors = add_dc_motors(builder, handles, servos, current_limits=current_limit)
        pid = builder.AddSystem(DigitalPid(gains[0], gains[1], gains[2], period=period,
                                           supply_voltage=[m.supply_voltage for m in models],
                                           derivative_filter_s=derivative_filter_s))
        builder.Connect(q_sel.get_output_port(), pid.GetInputPort("arm.position_measured"))
        builder.Connect(v_sel.get_output_port(), pid.GetInputPort("arm.velocity_estimated"))
        builder.Connect(pid.GetOutputPort("arm.command"), _input(motors, "voltage"))
        goal_q, goal_qd = pid.GetInputPort("q_ref"), pid.GetInputPort("qd_ref")
        current_port, voltage_port = _output(motors, "current"), pid.GetOutputPort("arm.command")
    else:
        regs = [ServoRegisters(p_gain=int(r[0]), i_gain=int(r[1]), d_gain=int(r[2]), firmware_period_s=period)
                for r in np.asarray(registers)]
        servo_block = add_servos(builder, handles, servos, registers=regs, current_limits=current_limit)
        goal_q, goal_qd = _input(servo_block, "goal_position"), None
        current_port, voltage_port = _output(servo_block, "current"), _output(servo_block, "voltage")
    target = np.array(start, dtype=float)
    target[handles.joint_names.index(joint)] += step
    ref = builder.AddSystem(ConstantVectorSource(np.asarray(start, dtype=float) if settle_s > 0 else target))
    builder.Connect(ref.get_output_port(), goal_q)
    if goal_qd is not None:
        zero = builder.AddSystem(ConstantVectorSource(np.zeros(n)))
        builder.Connect(zero.get_output_port(), goal_qd)
    log_q = LogVectorOutput(q_sel.get_output_port(), builder, time_step)
    log_i = LogVectorOutput(current_port, builder, time_step)
    log_u = LogVectorOutput(voltage_port, builder, time_step)
    log_yaw = LogVectorOutput(yaw_sel.get_output_port(), builder, time_step)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, handles.positions(np.zeros(3), np.asarray(start, dtype=float)))
    if settle_s > 0:
        simulator.AdvanceTo(settle_s)
        ref.get_mutable_source_value(ref.GetMyMutableContextFromRoot(context)).SetFromVector(target)
    simulator.AdvanceTo(settle_s + horizon)
    q = log_q.FindLog(context)
    t = q.sample_times()
    # The step window: the last sample at or before the step time onwards.
    k0 = int(np.searchsorted(t, settle_s + 1e-12) - 1) if settle_s > 0 else 0
    return (t[k0:] - t[k0], q.data()[:, k0:], log_i.FindLog(context).data()[:, k0:],
            log_u.FindLog(context).data()[:, k0:], log_yaw.FindLog(context).data()[0, k0:])


def gravity_load(params: ArmParameters, start) -> float:
    """Largest |gravity torque| (N m) on the active joints at ``start`` (0 for the planar configurations)."""
    from models.plant import make_plant

    h = make_plant(params, 0.0)
    ctx = h.plant.CreateDefaultContext()
    h.plant.SetPositions(ctx, h.positions(np.zeros(3), np.asarray(start, dtype=float)))
    return float(np.max(np.abs(h.plant.CalcGravityGeneralizedForces(ctx)[h.joint_v])))


def verify_step(params: ArmParameters, models: list[JointModel], gains: np.ndarray, joint: str, step: float,
                horizon: float, start, period: float, derivative_filter_s: float, time_step: float,
                band: float = 0.02, registers: np.ndarray | None = None,
                settle_s: float = 1.0) -> tuple[NonlinearResult, tuple]:
    """Nonlinear step metrics of ``joint``; also returns the trace (t, q_joint - start, current, voltage).

    ``registers`` given: the servo-firmware PID loop with those (n, 3) registers instead of the digital PID.
    Under gravity (a joint axis not vertical) the loop first settles for ``settle_s`` holding ``start`` and the
    metrics are of the increment from the settled angles; ``static_error_rad`` reports the sag.
    """
    start = np.asarray(start, dtype=float)
    settle = settle_s if gravity_load(params, start) > 1e-9 else 0.0
    t, q, i, u, yaw = simulate_step(params, models, gains, joint, step, horizon, start, period,
                                    derivative_filter_s, time_step, registers=registers, settle_s=settle)
    names = [m.joint for m in models]
    j = names.index(joint)
    q0 = q[:, 0].copy()
    metrics = step_metrics(t, q[j] - q0[j], step, i[j], u[j], band)
    others = [k for k in range(len(names)) if k != j]
    hold = float(np.max(np.abs(q[others] - q0[others, None]))) if others else 0.0
    result = NonlinearResult(metrics, hold, float(np.max(np.abs(yaw - yaw[0]))), [float(x) for x in start],
                             float(np.max(np.abs(q0 - start))))
    return result, (t, q[j] - q0[j], i[j], u[j])


def as_plain(obj) -> dict:
    """Dataclass to a JSON-ready dict."""
    return asdict(obj)
