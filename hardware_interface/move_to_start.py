"""The move to start: after start-up, the powered servos driven in position mode from where they stand to the
plan's start pose (held locked joints to their locked angle) along a quintic profile, before the plan clock starts.

The profile q(t) = q0 + (q1 - q0) s(t / T), s(x) = 10 x^3 - 15 x^4 + 6 x^5, starts and ends at rest with zero
acceleration (no jerk step at either end); its peak speed is 1.875 |q1 - q0| / T, so T is set by the joint with
farthest to go at ``hardware.move_to_start_speed_deg_s``. The move runs as its own small Diagram under a
real-time Simulator: a ``QuinticMove`` source feeding a ``ServoBusSystem`` in position mode over every powered
servo, so the same guards (joint limit, current, air supply) and the same watchdog are active and every cycle
goes to ``timing.csv``, at negative times ending at 0 where the plan clock starts; nothing goes to ``log.csv``.
It is refused (a one-line IdseError, before torque goes on) only when its end points would leave a joint limit.
"""

from dataclasses import dataclass, replace

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from hardware_interface.bus_startup import patient
from hardware_interface.bus_system import (
    Measurement,
    ServoBusSystem,
    ServoLayout,
    measurement_from_raw,
    servo_layout,
)
from hardware_interface.read_timing import read_request
from models.errors import IdseError
from models.units import deg, rad

MIN_DURATION_S = 0.2
"""s, the shortest move (an arm already at its start still gets a smooth hand-over)."""


def quintic(x):
    """s(x) = 10 x^3 - 15 x^4 + 6 x^5 on [0, 1] (0 before, 1 after)."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x**2)


def move_duration(q0, q1, speed_deg_s: float) -> float:
    """s of the quintic move whose fastest joint peaks at ``speed_deg_s`` (at least ``MIN_DURATION_S``)."""
    distance = float(np.max(np.abs(np.asarray(q1, float) - np.asarray(q0, float)), initial=0.0))
    return max(MIN_DURATION_S, 1.875 * distance / rad(speed_deg_s))


class QuinticMove(LeafSystem):
    """Output ``arm.command``: q0 + (q1 - q0) s(t / T)."""

    def __init__(self, q0, q1, duration_s: float) -> None:
        super().__init__()
        self.q0, self.q1, self.duration_s = np.asarray(q0, float), np.asarray(q1, float), float(duration_s)
        self.DeclareVectorOutputPort("arm.command", BasicVector(len(self.q0)), self._calc)

    def value(self, t: float) -> np.ndarray:
        return self.q0 + (self.q1 - self.q0) * quintic(t / self.duration_s)

    def _calc(self, context, output) -> None:
        output.SetFromVector(self.value(context.get_time()))


def move_layout(params, layout: ServoLayout) -> ServoLayout:
    """Every powered servo as an active joint: the run's active joints first, then the held locked joints."""
    names = list(layout.joint_names) + [layout.joint_of[sid] for sid in layout.held]
    moving = servo_layout(params, names)
    moving.extended = layout.extended
    return moving


def move_targets(layout: ServoLayout, q_start) -> np.ndarray:
    """Targets of ``move_layout``'s joints: the plan's start, then each held joint's locked angle."""
    return np.concatenate([np.asarray(q_start, float), np.array(list(layout.held.values()), float)])


def check_move(bus, params, layout: ServoLayout, q_start) -> np.ndarray:
    """The move's end points lie within the joint limits (each joint moves monotonically between them), else a
    one-line IdseError naming the joint. Returns the present angles of the run's active joints (where the move
    starts)."""
    moving = move_layout(params, layout)
    present = bus.bulk_read({sid: ["present_position"] for sid in moving.ids})
    q0 = np.array([moving.table(sid).rad(present[sid]["present_position"]) for sid in moving.ids])
    q1 = move_targets(layout, q_start)
    for label, q in (("present angle", q0), ("start angle", q1)):
        out = (q < moving.lower) | (q > moving.upper)
        if np.any(out):
            k = int(np.argmax(out))
            raise IdseError(f"{moving.joint_names[k]}: the move to start would pass its {label} "
                            f"{deg(q[k]):.1f} deg, outside the joint limits "
                            f"[{deg(moving.lower[k]):.1f}, {deg(moving.upper[k]):.1f}] deg")
    return q0[:len(layout.ids)]


@dataclass
class MoveResult:
    first: Measurement
    """The last measurement of the run's active joints (the run's bus state starts from it)."""
    bus_system: ServoBusSystem
    duration_s: float
    settle_s: float
    max_error_deg: float
    """Largest difference between a powered joint and its target at the end of the move."""
    imu_system: object = None

    @property
    def trip(self):
        if self.bus_system.trip is None and self.imu_system is not None:
            return self.imu_system.trip
        return self.bus_system.trip

    def as_dict(self) -> dict:
        return {"duration_s": self.duration_s, "settle_s": self.settle_s, "max_error_deg": self.max_error_deg,
                "cycles": len(self.bus_system.timing) if self.bus_system.timing is not None else None,
                "stopped_by": None if self.trip is None else self.trip.as_dict()}


def _slice(m: Measurement, n: int) -> Measurement:
    return Measurement(*(getattr(m, f)[:n].copy() for f in ("q", "qd", "current", "voltage", "temperature", "load")))


def move_to_start(bus, params, layout: ServoLayout, q_start, settings, period_s: float, air_supply_s: float,
                  timing=None, return_delay_s: float = 0.0, imu_link=None, imu=None) -> MoveResult:
    """Drive the powered servos to the start (torque must be on, servos in position mode); see the module
    docstring. With ``imu_link`` (and its ``ImuParameters`` ``imu``) the IMU watchdog watches the move too. A guard
    or fault ends it with torque off and ``result.trip`` set."""
    moving = move_layout(params, layout)
    with patient(bus):  # nothing moves yet: the start-up's patience
        first = measurement_from_raw(moving, bus.bulk_read(read_request(moving, settings.read_current)))
    q1 = move_targets(layout, q_start)
    duration = move_duration(first.q, q1, settings.move_to_start_speed_deg_s)
    total = duration + settings.move_to_start_settle_s
    # The guards keep their margin where the arm allows it; an arm that stands within the margin of a limit
    # (where check_move let it start) may still leave it.
    slack = np.minimum(np.minimum(first.q, q1) - moving.lower, moving.upper - np.maximum(first.q, q1))
    margin = min(settings.joint_margin_deg, max(0.0, deg(float(np.min(slack))) - 0.5))
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("quintic_move", QuinticMove(first.q, q1, duration))
    bus_system = builder.AddNamedSystem("servo_bus", ServoBusSystem(
        bus, moving, "position", period_s, replace(settings, joint_margin_deg=margin), air_supply_s,
        timing=timing, t_offset=-total, return_delay_s=return_delay_s))
    builder.Connect(source.get_output_port(0), bus_system.GetInputPort("arm.command"))
    imu_system = None
    if imu_link is not None:
        from hardware_interface.imu_system import ImuLinkSystem

        imu_system = builder.AddNamedSystem("imu_link", ImuLinkSystem(
            imu_link, imu, period_s, settings.imu_timeout(imu.rate_hz), on_trip=bus_system.torque_off_now))
    diagram = builder.Build()
    diagram.set_name("move_to_start")
    simulator = Simulator(diagram)
    bus_system.set_measurement(bus_system.GetMyMutableContextFromRoot(simulator.get_mutable_context()), first)
    simulator.set_target_realtime_rate(1.0)
    simulator.Initialize()
    # The last cycle lands one period before the plan clock's first (at t = 0 of the run).
    simulator.AdvanceTo(max(0.0, total - period_s))
    if imu_system is not None:
        imu_system.final_context = imu_system.GetMyContextFromRoot(simulator.get_context())
        imu_system.simulator = simulator  # keeps the context alive for ``continue_from``
    last = bus_system.last_measurement
    error = float(np.max(deg(np.abs(last.q - q1)), initial=0.0))
    return MoveResult(_slice(last, len(layout.ids)), bus_system, duration, settings.move_to_start_settle_s, error,
                      imu_system)
