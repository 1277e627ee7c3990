"""Joint controller schemes with fixed port names, so a scenario swaps one for another by name.

Every scheme is a Drake system with the inputs ``q_ref`` (n, rad), ``qd_ref`` (n, rad/s),
``arm.position_measured`` (n, rad), ``arm.velocity_estimated`` (n, rad/s) and the output ``arm.command`` (n),
one entry per active joint in chain order. Its ``command_mode`` tells the station what ``arm.command`` means:

- ``"voltage"``: motor terminal voltage in V (``DigitalPid``, the paper's Eq. 5 PID computed on the PC side);
- ``"position"``: goal position in rad for the servo firmware's own PID (``FirmwarePid``); the firmware gain
  registers (P, I, D per joint, integers 0..254) are in its ``firmware_registers`` attribute, shape (n, 3);
- ``"current"``: motor current in A for the MX torque (current) mode (``ComputedTorque``).

Select a scheme by name with ``make_controller(name, **settings)``; the names are the keys of
``CONTROLLER_SCHEMES``. To add a scheme: write a ``LeafSystem`` (or ``Diagram``) subclass that declares the four
inputs and the output above with exactly those names (``ControllerPorts`` does it for a LeafSystem), set the
class attribute ``command_mode`` to one of ``COMMAND_MODES``, then call
``register_controller("my_scheme", MyScheme)`` (or add it to ``CONTROLLER_SCHEMES``); its constructor's keyword
arguments are the scheme's settings. From a scenario: put the class and the ``register_controller`` call in a
Python file, then ``controller: {plugin: my_scheme.py, scheme: my_scheme, settings: {...}}``; a constructor
argument ``n`` receives the number of active joints (``tests/test_closed_loop.py`` has a worked example).
``tests/test_controllers.py`` shows the port check a new scheme should pass. A Diagram scheme may also define
``add_flat(builder, references)``: the same parts added straight into a closed loop built flat (``references``:
the ``q_ref`` and ``qd_ref`` output ports), returning (input ports by name, output ports by name), since a nested
Diagram costs per plant step.

Each scheme is one system for all joints, vectorized in numpy, and updates at its own period (a discrete state
holds the command between samples, so the output has no direct feedthrough and closes loops without an
algebraic loop).
"""

import inspect
import math
from collections.abc import Callable, Sequence

import numpy as np
from pydrake.symbolic import MakeVectorVariable, if_then_else, logical_and, logical_or
from pydrake.symbolic import max as smax
from pydrake.symbolic import min as smin
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import MatrixGain, Multiplexer, PassThrough, SymbolicVectorSystem, ZeroOrderHold

from models.control_table import firmware_gain_to_si, gains_from_registers, registers_from_gains, si_gain_to_firmware
from models.errors import IdseError

COMMAND_MODES = ("voltage", "position", "current")
INPUT_NAMES = ("q_ref", "qd_ref", "arm.position_measured", "arm.velocity_estimated")
OUTPUT_NAME = "arm.command"
REGISTER_MAX = 254
"""Largest value of the MX P/I/D gain registers (addresses 26-28)."""


def _sample_times(period, offset) -> tuple[float, float]:
    """(period, offset) of a periodic update as floats: period positive, offset (first sample) zero or positive."""
    if isinstance(period, bool) or not (isinstance(period, (int, float)) and period > 0):
        raise IdseError(f"period: must be a positive number of seconds, got {period!r}")
    if isinstance(offset, bool) or not (isinstance(offset, (int, float)) and offset >= 0):
        raise IdseError(f"offset: must be zero or a positive number of seconds, got {offset!r}")
    return float(period), float(offset)


def _vector(name: str, value, n: int | None = None, non_negative: bool = True) -> np.ndarray:
    """A per-joint float vector from a scalar or sequence; an IdseError names a bad entry."""
    arr = np.atleast_1d(np.asarray(value, dtype=float)).copy()
    if arr.ndim != 1:
        raise IdseError(f"{name}: expected one value per joint, got shape {arr.shape}")
    if n is not None:
        if arr.size == 1:
            arr = np.full(n, arr[0])
        elif arr.size != n:
            raise IdseError(f"{name}: expected {n} values (one per joint), got {arr.size}")
    for i, x in enumerate(arr):
        if not math.isfinite(x):
            raise IdseError(f"{name}[{i}]: must be a finite number, got {x!r}")
        if non_negative and x < 0:
            raise IdseError(f"{name}[{i}]: must be zero or positive, got {x!r}")
    return arr


class ControllerPorts(LeafSystem):
    """Base LeafSystem that declares the four standard inputs of a controller scheme for n joints."""

    command_mode: str = "voltage"

    def __init__(self, n: int):
        super().__init__()
        if n < 1:
            raise IdseError(f"joints: a controller needs at least one joint, got {n}")
        self.n = n
        self.q_ref_port = self.DeclareVectorInputPort("q_ref", n)
        self.qd_ref_port = self.DeclareVectorInputPort("qd_ref", n)
        self.q_port = self.DeclareVectorInputPort("arm.position_measured", n)
        self.v_port = self.DeclareVectorInputPort("arm.velocity_estimated", n)


class DigitalPid(Diagram):
    """Digital PID at the servo rate, voltage out: u = Kp e + Ki sum(e) T - Kd D(v) with e = q_ref - q.

    Derivative on measurement as in Eq. 5: the D term acts on ``arm.velocity_estimated`` (minus
    ``derivative_reference_weight`` x ``qd_ref``; 0 gives Eq. 5 exactly), through the backward-Euler first-order
    filter d_k = a d_(k-1) + (1 - a) v_k, a = Tf / (Tf + T). Integral by backward Euler, x_k = x_(k-1) + Ki T e_k,
    with anti-windup ("clamping": no integration while the output saturates in the error's direction;
    "back_calculation": x_k += T (u_sat - u) / Tt; "none"). The output saturates at +-supply_voltage and is held
    between samples (the first sample is at t = ``offset``, then every ``period``).

    Evaluated in C++: one ``SymbolicVectorSystem`` for all joints computing the next state [integral (V), filtered
    derivative signal (rad/s), held command (V)] per joint from the four inputs and the present state, which a
    ``ZeroOrderHold`` (period T, first sample at ``offset``) holds and feeds back.
    """

    command_mode = "voltage"

    def __init__(self, kp, ki, kd, period: float = 1e-3, supply_voltage=12.0, derivative_filter_s: float = 0.0,
                 anti_windup: str = "clamping", back_calculation_time_s: float = 0.05,
                 derivative_reference_weight: float = 0.0, offset: float = 0.0):
        super().__init__()
        kp_arr = _vector("kp", kp)
        n = self.n = kp_arr.size
        self.kp = kp_arr
        self.ki = _vector("ki", ki, n)
        self.kd = _vector("kd", kd, n)
        self.supply_voltage = _vector("supply_voltage", supply_voltage, n)
        period, offset = _sample_times(period, offset)
        if not (isinstance(derivative_filter_s, (int, float)) and derivative_filter_s >= 0):
            raise IdseError(f"derivative_filter_s: must be zero or positive, got {derivative_filter_s!r}")
        if anti_windup not in ("clamping", "back_calculation", "none"):
            raise IdseError(f"anti_windup: must be 'clamping', 'back_calculation' or 'none', got {anti_windup!r}")
        if not back_calculation_time_s > 0:
            raise IdseError(f"back_calculation_time_s: must be positive, got {back_calculation_time_s!r}")
        self.period = T = period
        self.offset = offset
        self.derivative_filter_s = float(derivative_filter_s)
        self.anti_windup = anti_windup
        self.back_calculation_time_s = tt = float(back_calculation_time_s)
        self.derivative_reference_weight = c = float(derivative_reference_weight)
        a = self.derivative_filter_s / (self.derivative_filter_s + T)

        u = MakeVectorVariable(4 * n, "pid_u")
        x = MakeVectorVariable(3 * n, "pid_x")
        q_ref, qd_ref, q, v = u[:n], u[n:2 * n], u[2 * n:3 * n], u[3 * n:]
        integral, d_prev = x[:n], x[n:2 * n]
        next_integral, next_d, next_u = [], [], []
        for j in range(n):
            vmax = float(self.supply_voltage[j])
            e = q_ref[j] - q[j]
            d = a * d_prev[j] + (1.0 - a) * (v[j] - c * qd_ref[j])
            i1 = integral[j] + float(self.ki[j]) * T * e
            raw = float(self.kp[j]) * e + i1 - float(self.kd[j]) * d
            if anti_windup == "clamping":
                windup = logical_or(logical_and(raw > vmax, e > 0), logical_and(raw < -vmax, e < 0))
                i_new = if_then_else(windup, integral[j], i1)
            elif anti_windup == "back_calculation":
                i_new = i1 + T * (_clip(raw, vmax) - raw) / tt
            else:
                i_new = i1
            next_integral.append(i_new)
            next_d.append(d)
            next_u.append(_clip(float(self.kp[j]) * e + i_new - float(self.kd[j]) * d, vmax))
        builder = DiagramBuilder()
        step = builder.AddNamedSystem("pid_step", SymbolicVectorSystem(
            input=np.concatenate([u, x]), output=next_integral + next_d + next_u))
        self._pid = builder.AddNamedSystem("digital_pid", ZeroOrderHold(T, 3 * n, self.offset))
        held = builder.AddNamedSystem("held_command", MatrixGain(np.hstack([np.zeros((n, 2 * n)), np.eye(n)])))
        mux = builder.AddNamedSystem("inputs", Multiplexer([n, n, n, n, 3 * n]))
        builder.Connect(mux.get_output_port(), step.get_input_port())
        builder.Connect(step.get_output_port(), self._pid.get_input_port())
        builder.Connect(self._pid.get_output_port(), mux.get_input_port(4))
        builder.Connect(self._pid.get_output_port(), held.get_input_port())
        for k, name in enumerate(INPUT_NAMES):
            builder.ExportInput(mux.get_input_port(k), name)
        builder.ExportOutput(held.get_output_port(), OUTPUT_NAME)
        builder.BuildInto(self)
        self.set_name("digital_pid")

    def integral_term(self, context) -> np.ndarray:
        """The integral part of the command (V) in this diagram's ``context``."""
        sub = self.GetSubsystemContext(self._pid, context)
        return sub.get_discrete_state_vector().CopyToVector()[:self.n].copy()


def _clip(expr, limit: float):
    """Symbolic clamp of ``expr`` to [-limit, limit] (evaluated in C++)."""
    return smin(smax(expr, -limit), limit)


def _table(model_number):
    from models.servo_tables import table_for

    table = table_for(model_number)
    return table if table is not None and table.protocol == 2 else None


def register_max(model_number=None) -> int:
    """Largest value of the position gain registers of ``model_number`` (MX: 254; Protocol 2.0: 16,383)."""
    table = _table(model_number)
    return REGISTER_MAX if table is None else table.gain_register_max


def realized_gains_si(regs, volts, model_number=None, tick_s: float = 1e-3) -> list[float]:
    """SI (Kp, Ki, Kd) the P/I/D registers ``regs`` of a servo of ``model_number`` realize at ``volts``."""
    table = _table(model_number)
    if table is None:
        return [firmware_gain_to_si(g, volts) for g in gains_from_registers(*regs)]
    return list(table.firmware_gain_to_si(table.gains_from_registers(*regs), volts, tick_s))


def firmware_registers_from_si(kp, ki, kd, supply_voltage=12.0, models=None,
                               tick_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P/I/D registers (rounded, clipped to 0..254 on the MX, 0..16,383 on Protocol 2.0 servos) of SI gains, the SI
    gains they realize, and the error.

    SI gains (V/rad, V/(rad s), V s/rad) convert to firmware units (PWM per encoder count, ...) with
    ``models.control_table.si_gain_to_firmware``, then to registers with ``models.control_table.registers_from_gains``;
    for the Protocol 2.0 servos of ``models`` (model numbers, one per joint; None: all MX) with the X-series scaling
    (``models.servo_tables.ServoTable.si_gain_to_firmware``: PWM of 885, KPP = P/128, KPI = I/65,536 and KPD = D/16
    per firmware tick ``tick_s``). Returns (registers (n, 3) int, realized SI gains (n, 3), relative error (n, 3);
    inf where a gain is 0 but its register is not).
    """
    kp, ki, kd = (np.atleast_1d(np.asarray(g, dtype=float)) for g in (kp, ki, kd))
    volts = np.broadcast_to(np.atleast_1d(np.asarray(supply_voltage, dtype=float)), kp.shape)
    models = [None] * kp.size if models is None else list(models)
    regs = np.zeros((kp.size, 3), dtype=int)
    realized = np.zeros((kp.size, 3))
    for j in range(kp.size):
        table = _table(models[j])
        if table is None:
            fw = [si_gain_to_firmware(g, volts[j]) for g in (kp[j], ki[j], kd[j])]
            raw = registers_from_gains(*fw)
        else:
            raw = table.registers_from_gains(*table.si_gain_to_firmware((kp[j], ki[j], kd[j]), volts[j], tick_s))
        top = register_max(models[j])
        regs[j] = [int(min(top, max(0, round(r)))) for r in raw]
        realized[j] = realized_gains_si(regs[j], volts[j], models[j], tick_s)
    wanted = np.stack([kp, ki, kd], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.where(wanted > 0, (realized - wanted) / np.where(wanted > 0, wanted, 1.0),
                       np.where(realized > 0, np.inf, 0.0))
    return regs, realized, err


class FirmwarePid(Diagram):
    """Servo-firmware PID scheme: ``arm.command`` is the goal position q_ref; the gains live in the servos.

    Built of C++ primitives (a PassThrough of q_ref; the other inputs end in a Multiplexer): a Python LeafSystem
    in the 1 ms loop would cost about 10 us per plant step for what is a pass-through.

    ``firmware_registers`` (n, 3) holds the P, I, D register values (0..254; on Protocol 2.0 servos, ``models``
    their model numbers, the Position P/I/D Gains, 0..16,383) the station's servo model (or the hardware) loads;
    ``firmware_gains_si`` the SI gains those integers realize; ``register_error`` the relative rounding/clipping
    error against the requested SI gains.
    """

    command_mode = "position"

    def __init__(self, kp=None, ki=None, kd=None, supply_voltage=12.0, registers=None, models=None):
        if registers is not None:
            regs = np.atleast_2d(np.asarray(registers))
            if regs.ndim != 2 or regs.shape[1] != 3:
                raise IdseError(f"registers: expected (P, I, D) per joint, got shape {regs.shape}")
            models = [None] * regs.shape[0] if models is None else list(models)
            for (j, k), r in np.ndenumerate(regs):
                top = register_max(models[j] if j < len(models) else None)
                if not (float(r).is_integer() and 0 <= r <= top):
                    raise IdseError(f"registers[{j}][{k}]: must be an integer 0..{top}, got {r!r}")
            n = regs.shape[0]
            volts = _vector("supply_voltage", supply_voltage, n)
            regs = regs.astype(int)
            realized = np.array([realized_gains_si(regs[j], volts[j], models[j]) for j in range(n)])
            err = np.zeros((n, 3))
        else:
            if kp is None or ki is None or kd is None:
                raise IdseError("firmware_pid: give kp, ki and kd (SI gains) or registers")
            kp_arr = _vector("kp", kp)
            n = kp_arr.size
            volts = _vector("supply_voltage", supply_voltage, n)
            regs, realized, err = firmware_registers_from_si(kp_arr, _vector("ki", ki, n), _vector("kd", kd, n), volts,
                                                             models)
        super().__init__()
        self.n = n
        self.firmware_registers = regs
        self.firmware_gains_si = realized
        self.register_error = err
        self.supply_voltage = volts
        builder = DiagramBuilder()
        goal = builder.AddNamedSystem("goal_position", PassThrough(n))
        builder.ExportInput(goal.get_input_port(), INPUT_NAMES[0])
        builder.ExportOutput(goal.get_output_port(), OUTPUT_NAME)
        # The firmware closes the loop itself; the other standard inputs end in one sink.
        unused = builder.AddNamedSystem("unused_inputs", Multiplexer([n] * 3))
        for k, name in enumerate(INPUT_NAMES[1:]):
            builder.ExportInput(unused.get_input_port(k), name)
        builder.BuildInto(self)
        self.set_name("firmware_pid")

    def add_flat(self, builder: DiagramBuilder, references: dict) -> tuple[dict, dict]:
        """The scheme in a closed loop built flat: the goal position is ``references["q_ref"]`` itself, so nothing
        is added (the PassThrough and the input sink only give this Diagram its named ports, and a nested Diagram
        costs per plant step). Returns (input ports by name to connect, output ports by name)."""
        return {}, {OUTPUT_NAME: references["q_ref"]}


class ComputedTorque(ControllerPorts):
    """Model-based computed torque in torque (current) mode, from a MultibodyPlant of the configuration.

    a = qdd_ref + Kp (q_ref - q) + Kd (qd_ref - v); the free-floating base is taken into account exactly: the
    base is unactuated, so its acceleration follows from the joints' (a_b = -M_bb^-1 (M_bm a + h_b)) and
    tau = (M_mm - M_mb M_bb^-1 M_bm) a + h_m - M_mb M_bb^-1 h_b, with h = C(q, v) v - tau_g + D v.
    With ``use_base_state=True`` the base state comes from an extra input ``base.state_estimated``
    ([x, y, yaw, vx, vy, wz]). By default (or while that input is unconnected) no base measurement is needed:
    the joint dynamics do not depend on the base pose (taken at the origin), and the base velocity follows from
    momentum conservation with zero momentum, v_b = -M_bb^-1 M_bm v (exact on the air table for a system that
    started at rest and has no external in-plane forces; an external push makes it an approximation).
    ``base="fixed"`` uses the fixed-base approximation tau = M_mm a + h_m instead. The optional input ``qdd_ref``
    defaults to zero. ``extra_damping`` (N m s/rad per joint) is compensated on top of the joints' viscous
    friction, e.g. if a station keeps back-EMF damping on the joints in torque mode. The command is the current
    tau / (eta N Kt), clipped at ``current_limit`` (default the servo's stall current). It updates every
    ``period`` from t = ``offset``. A joint without a servo (``servo: none``) gets its torque itself, in N m,
    unclipped (``systems.torque_source``).
    """

    command_mode = "current"

    def __init__(self, params, kp, kd, period: float = 1e-3, base: str = "free", current_limit=None,
                 extra_damping=0.0, use_base_state: bool = False, offset: float = 0.0):
        from models.parameters import servo_catalog
        from models.plant import make_plant

        handles = make_plant(params, 0.0)
        n = len(handles.joint_names)
        super().__init__(n)
        if base not in ("free", "fixed"):
            raise IdseError(f"base: must be 'free' or 'fixed', got {base!r}")
        self.period, self.offset = _sample_times(period, offset)
        self.kp = _vector("kp", kp, n)
        self.kd = _vector("kd", kd, n)
        self.base = base
        self.handles = handles
        self._plant = handles.plant
        self._plant_context = self._plant.CreateDefaultContext()
        catalog = servo_catalog()
        # A joint without a servo (an ideal torque source) takes its command in N m: one "amp" per N m, no limit.
        servos = [catalog.get(params.joints[j].servo) for j in handles.joint_names]
        self.torque_per_amp = np.array([1.0 if s is None else s.gearbox_efficiency * s.gear_ratio * s.torque_constant
                                        for s in servos])
        self.current_limit = (np.array([np.inf if s is None else s.stall_current for s in servos])
                              if current_limit is None else _vector("current_limit", current_limit, n))
        self.current_limit[[s is None for s in servos]] = np.inf
        nv = self._plant.num_velocities()
        b, m = handles.base_v, handles.joint_v
        self._bb, self._bm, self._mb, self._mm = np.ix_(b, b), np.ix_(b, m), np.ix_(m, b), np.ix_(m, m)
        """Index grids of the mass matrix's base and joint blocks (built once: the loop calls ``joint_torque`` every
        period)."""
        self._damping = np.zeros(nv)
        for j, name in enumerate(handles.joint_names):
            self._damping[handles.joint_v[j]] = params.joints[name].viscous_friction
        self._damping[handles.joint_v] += _vector("extra_damping", extra_damping, n)
        self.qdd_ref_port = self.DeclareVectorInputPort("qdd_ref", n)
        self.base_port = self.DeclareVectorInputPort("base.state_estimated", 6) if use_base_state else None
        self._state = self.DeclareDiscreteState(n)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, self.offset, self._update)
        self.DeclareVectorOutputPort(OUTPUT_NAME, n, self._output, prerequisites_of_calc={self.xd_ticket()})

    def joint_torque(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, base_state: np.ndarray | None) -> np.ndarray:
        """Joint torques (N m) that give the active joints acceleration ``a`` at this state.

        ``base_state`` None: base pose at the origin (the joint dynamics do not depend on it) and base velocity
        from zero momentum, v_b = -M_bb^-1 M_bm v (exact on the air table when the system started at rest).
        """
        h = self.handles
        plant, ctx = self._plant, self._plant_context
        plant.SetPositions(ctx, h.positions(np.zeros(3) if base_state is None else base_state[:3], q))
        M = plant.CalcMassMatrix(ctx)
        b, m = h.base_v, h.joint_v
        m_bb_inv, m_bm = np.linalg.inv(M[self._bb]), M[self._bm]
        base_v = -m_bb_inv @ (m_bm @ v) if base_state is None else base_state[3:]
        vel = h.velocities(base_v, v)
        plant.SetVelocities(ctx, vel)
        bias = plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx) + self._damping * vel
        if self.base == "fixed":
            return M[self._mm] @ a + bias[m]
        gain = M[self._mb] @ m_bb_inv
        return (M[self._mm] - gain @ m_bm) @ a + bias[m] - gain @ bias[b]

    def _update(self, context, discrete_state) -> None:
        q = self.q_port.Eval(context)
        v = self.v_port.Eval(context)
        qdd = self.qdd_ref_port.Eval(context) if self.qdd_ref_port.HasValue(context) else np.zeros(self.n)
        base = (self.base_port.Eval(context) if self.base_port is not None and self.base_port.HasValue(context)
                else None)
        a = qdd + self.kp * (self.q_ref_port.Eval(context) - q) + self.kd * (self.qd_ref_port.Eval(context) - v)
        current = self.joint_torque(q, v, a, base) / self.torque_per_amp
        discrete_state.get_mutable_vector(self._state).set_value(
            np.clip(current, -self.current_limit, self.current_limit))

    def _output(self, context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._state).get_value())


CONTROLLER_SCHEMES: dict[str, Callable[..., LeafSystem]] = {
    "digital_pid": DigitalPid,
    "firmware_pid": FirmwarePid,
    "computed_torque": ComputedTorque,
}


def register_controller(name: str, factory: Callable[..., LeafSystem]) -> None:
    """Make ``factory`` (a scheme class or function returning one) selectable as ``make_controller(name)``."""
    mode = getattr(factory, "command_mode", None)
    if mode is not None and mode not in COMMAND_MODES:
        raise IdseError(f"command_mode: must be one of {', '.join(COMMAND_MODES)}, got {mode!r}")
    CONTROLLER_SCHEMES[name] = factory


def make_controller(name: str, **settings):
    """The controller scheme ``name`` built with ``settings``; an IdseError names an unknown scheme or setting."""
    if name not in CONTROLLER_SCHEMES:
        raise IdseError(f"controller: unknown scheme '{name}' (known: {', '.join(CONTROLLER_SCHEMES)})")
    factory = CONTROLLER_SCHEMES[name]
    try:
        accepted = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        accepted = {}
    if accepted and not any(p.kind is p.VAR_KEYWORD for p in accepted.values()):
        for key in settings:
            if key not in accepted:
                raise IdseError(f"controller.{key}: unknown setting of '{name}' "
                                f"(known: {', '.join(k for k in accepted if k != 'self')})")
    system = factory(**settings)
    if getattr(system, "command_mode", None) not in COMMAND_MODES:
        raise IdseError(f"controller: scheme '{name}' has no valid command_mode")
    return system


def check_controller_ports(system, n: int | None = None) -> None:
    """Raise IdseError unless ``system`` has the standard controller inputs and output (of size n if given)."""
    names_in = {system.get_input_port(i).get_name(): system.get_input_port(i) for i in range(system.num_input_ports())}
    names_out = {system.get_output_port(i).get_name(): system.get_output_port(i)
                 for i in range(system.num_output_ports())}
    for name in INPUT_NAMES:
        if name not in names_in:
            raise IdseError(f"controller: missing input port '{name}'")
        if n is not None and names_in[name].size() != n:
            raise IdseError(f"controller: input '{name}' has size {names_in[name].size()}, expected {n}")
    if OUTPUT_NAME not in names_out:
        raise IdseError(f"controller: missing output port '{OUTPUT_NAME}'")
    if getattr(system, "command_mode", None) not in COMMAND_MODES:
        raise IdseError("controller: command_mode must be one of " + ", ".join(COMMAND_MODES))


def pid_settings(gains: Sequence[dict], period: float = 1e-3, derivative_filter_s: float = 0.0) -> dict:
    """``make_controller('digital_pid', **...)`` settings from per-joint dicts with Kp, Ki, Kd, supply_voltage."""
    return {
        "kp": [g["Kp"] for g in gains],
        "ki": [g["Ki"] for g in gains],
        "kd": [g["Kd"] for g in gains],
        "supply_voltage": [g.get("supply_voltage", 12.0) for g in gains],
        "period": period,
        "derivative_filter_s": derivative_filter_s,
    }
