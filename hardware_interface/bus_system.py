"""The servo bus as a Drake LeafSystem: each bus period one SYNC_WRITE of the commands, one BULK_READ of the
measurements, converted between SI and raw register units here, at the edge (``models.control_table``).

All blocking I/O of the servo bus happens in one place, ``ServoBusSystem._cycle`` (a periodic discrete update),
with the bus client's timeout on every read, sized from the status packets' wire time, the servos' return
delays and ``hardware.bus_timeout_s``; a failed read is retried only while the retry fits in the period.
The measurements live in the context's discrete state (so the
outputs depend on state only and the controller's feedback has no algebraic loop), with the cycle's time stamp,
validity and counters. A guard trip, a servo error bit, a port that vanishes or the watchdog turn torque off at
once and end the simulation with ``EventStatus.ReachedTermination``; the ``Trip`` is kept in ``self.trip``.

Command modes: ``position`` writes ``goal_position`` (rad -> counts), ``current`` the servo's current command
(Protocol 1.0 ``goal_torque``: A -> 4.5 mA units, bit 10 = direction, MX-64/106 torque mode; Protocol 2.0
``goal_current``: two's complement units of 2.69 or 3.36 mA, current mode). The firmware takes no voltage command
the scheme could use, so voltage-mode schemes (``digital_pid``) cannot drive the servos. Registers, their layout and
units come from each servo's table (``models.servo_tables``), the packets' sizes from the protocol's codec
(``hardware_interface.codec``): the system is the same on either protocol.
"""

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from hardware_interface.errors import BusTimeout, ChecksumError, PortGone, ServoError
from hardware_interface.read_timing import loop_read_requests, read_wire_time_s, sample_offsets_s
from hardware_interface.safety import Guards, HardwareSettings, Trip, WallClock, Watchdog
from models import control_table as ct
from models.configurations import locked_angle
from models.parameters import ArmParameters, servo_catalog, servo_ids
from models.servo_tables import ServoTable, table_for

BUS_COMMAND_MODES = ("position", "current")
READ_NAMES = ("present_position", "present_speed", "present_load", "present_voltage", "present_temperature")
"""Registers every Protocol 1.0 servo reports each cycle (one contiguous block, addresses 36-43); any servo's are
its table's ``loop_names`` (Protocol 2.0: present PWM or load, current, velocity, position, input voltage and
temperature, addresses 124-146)."""
CURRENT_NAME = "current"
"""Added on servos that have it (MX-64/106); the block then spans addresses 36-69."""
MODE_NAME = "torque_control_mode_enable"
"""Added in current mode on Protocol 1.0: the block then spans addresses 36-70, so each cycle confirms torque mode
(a servo's ``ServoTable.mode_check``; Protocol 2.0 has none: its operating mode is EEPROM, locked while torque is
on)."""
AUX_FIELDS = ("stamp", "valid", "cycles", "missed_in_row", "missed_total")
"""The status group of the bus system's discrete state: run time of the last cycle, whether it was valid,
cycles run, cycles in a row without a valid status, all such cycles."""


@dataclass
class ServoLayout:
    """Which servo drives which joint, and what the servos of locked joints do (``models.parameters``)."""

    joint_names: list[str]
    """Active joints in the controller's order."""
    ids: list[int]
    """Bus IDs of the active joints' servos, in ``joint_names`` order."""
    held: dict[int, float] = field(default_factory=dict)
    """Bus ID -> locked angle (rad) of each locked joint whose servo holds it (``when_locked: hold``)."""
    unpowered: list[int] = field(default_factory=list)
    """Bus IDs of locked joints' servos that stay with torque off (``when_locked: unpowered``)."""
    model_numbers: dict[int, int] = field(default_factory=dict)
    """Bus ID -> expected model number (from each joint's servo in the parameters)."""
    joint_of: dict[int, str] = field(default_factory=dict)
    """Bus ID -> joint name, all joints."""
    stall_current: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lower: np.ndarray = field(default_factory=lambda: np.zeros(0))
    upper: np.ndarray = field(default_factory=lambda: np.zeros(0))
    extended: bool = False
    """Protocol 2.0 goals in the extended range (extended or current-based position mode), not one turn."""

    def table(self, servo_id: int) -> ServoTable:
        """The control table of the servo with ``servo_id`` (its joint's model)."""
        return table_for(self.model_numbers[servo_id])

    @property
    def protocol(self) -> int:
        """The protocol the servos speak (one per arm, ``ArmParameters.check_fields``)."""
        return self.table(next(iter(self.model_numbers))).protocol if self.model_numbers else 1

    def goal_raw(self, servo_id: int, angle: float) -> int:
        """The goal position register of ``angle`` (rad) on that servo (rounded, clipped to its range)."""
        return int(self.table(servo_id).counts(angle, self.extended))

    def goals_raw(self, angles: dict[int, float]) -> dict[int, int]:
        return {sid: self.goal_raw(sid, a) for sid, a in angles.items()}

    @property
    def powered(self) -> list[int]:
        """IDs whose torque goes on: the active joints', then the held locked joints'."""
        return list(self.ids) + list(self.held)

    @property
    def all_ids(self) -> list[int]:
        return list(self.ids) + list(self.held) + list(self.unpowered)

    def has_current(self, servo_id: int) -> bool:
        return self.table(servo_id).current is not None


def bus_protocol(params: ArmParameters) -> int:
    """The protocol the bus of ``params``' servos speaks (1 or 2: their models', one per arm)."""
    return servo_catalog()[next(iter(params.joints.values())).servo].protocol


def servo_layout(params: ArmParameters, joint_names: list[str], position_mode: str = "position") -> ServoLayout:
    """The layout of ``params`` for the active ``joint_names`` (the plan's order); ``position_mode``
    (``hardware.servos.position_mode``) decides the goal range of Protocol 2.0 servos."""
    ids = servo_ids(params)
    catalog = servo_catalog()
    joints = params.joints
    layout = ServoLayout(joint_names=list(joint_names), ids=[ids[j] for j in joint_names])
    for name in joints:
        layout.model_numbers[ids[name]] = catalog[joints[name].servo].model_number
        layout.joint_of[ids[name]] = name
        if name in joint_names:
            continue
        angle = locked_angle(params, name)
        if joints[name].when_locked == "hold":
            layout.held[ids[name]] = 0.0 if angle is None else float(angle)
        else:
            layout.unpowered.append(ids[name])
    layout.extended = layout.protocol == 2 and position_mode != "position"
    layout.stall_current = np.array([catalog[joints[j].servo].stall_current for j in joint_names])
    layout.lower = np.array([joints[j].lower_limit for j in joint_names])
    layout.upper = np.array([joints[j].upper_limit for j in joint_names])
    return layout


def position_command_raw(q: np.ndarray) -> np.ndarray:
    """Goal positions in rad to goal_position registers (rounded, clipped to 0..4095)."""
    return ct.quantize_position(np.asarray(q, dtype=float))


def current_command_raw(i: np.ndarray) -> list[int]:
    """Goal currents in A to goal_torque registers (4.5 mA units, bit 10 = direction, magnitude <= 1023)."""
    return [ct.amps_to_goal_torque(float(x)) for x in np.asarray(i, dtype=float)]


@dataclass
class Measurement:
    """One cycle's measurements of the active joints in SI (NaN where a servo has no such register)."""

    q: np.ndarray
    qd: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    temperature: np.ndarray
    load: np.ndarray


def measurement_from_raw(layout: ServoLayout, data: dict) -> Measurement:
    """SI measurements of the active joints from a loop read ``{id: {name: raw}}`` (each servo's table's units;
    only ``present_position`` is needed, the rest is NaN where not read)."""
    n = len(layout.ids)
    m = Measurement(*(np.full(n, np.nan) for _ in range(6)))
    for k, sid in enumerate(layout.ids):
        regs, table = data[sid], layout.table(sid)
        m.q[k] = float(table.rad(regs["present_position"]))
        if table.velocity in regs:
            m.qd[k] = table.rad_s(regs[table.velocity])
        if table.effort in regs:
            m.load[k] = table.load_fraction(regs[table.effort])
        if table.voltage in regs:
            m.voltage[k] = table.volts(regs[table.voltage])
        if "present_temperature" in regs:
            m.temperature[k] = float(regs["present_temperature"])
        if table.current is not None and table.current in regs:
            m.current[k] = table.amps(regs[table.current])
    return m


def current_mask(layout: ServoLayout) -> np.ndarray:
    """True for each active joint whose servo has a current register (``guard_current``'s ``has``)."""
    return np.array([layout.has_current(sid) for sid in layout.ids], dtype=bool)


def guard_current(layout: ServoLayout, m: Measurement, has: np.ndarray | None = None) -> np.ndarray:
    """A, what the current guard compares with its limit: the current register on servos that have one (MX-64,
    MX-106; 0, the guard off, when ``hardware.read_current`` is false), and on servos without one (MX-28) the
    present load times the stall current instead of nothing: the load is the PWM duty, so this is the current of a
    stalled motor at that duty, which overstates the current while the joint moves and never understates it.
    ``has``: ``current_mask(layout)``, when the caller keeps it (the loop, every cycle)."""
    has = current_mask(layout) if has is None else has
    estimate = np.asarray(m.load, dtype=float) * np.asarray(layout.stall_current, dtype=float)
    out = np.where(has, np.asarray(m.current, dtype=float), estimate)
    out[np.isnan(out)] = 0.0
    return out


class _Stopped(Exception):
    """Leaves a cycle that has stopped the run (its trip is set, torque is off)."""


class ServoBusSystem(LeafSystem):
    """Input ``arm.command`` (rad or A per active joint); outputs ``arm.position_measured``,
    ``arm.velocity_estimated``, ``arm.current_measured`` and ``bus.status`` (``AUX_FIELDS``), all from state."""

    def __init__(self, bus, layout: ServoLayout, command_mode: str, period_s: float, settings: HardwareSettings,
                 air_supply_s: float, timing=None, t_offset: float = 0.0, return_delay_s: float = 0.0) -> None:
        super().__init__()
        if command_mode not in BUS_COMMAND_MODES:
            raise ValueError(f"bus command mode must be one of {BUS_COMMAND_MODES}, got {command_mode}")
        n = len(layout.ids)
        self.bus, self.layout, self.command_mode, self.period_s = bus, layout, command_mode, period_s
        self.settings = settings
        self.guards = Guards(layout.joint_names, layout.lower, layout.upper, layout.stall_current, settings,
                             period_s, air_supply_s)
        self.watchdog = Watchdog(settings.watchdog_periods)
        self.wall_clock = WallClock(period_s, settings.max_overrun_periods, settings.max_lag_s)
        self._clock_origin: tuple[float, float] | None = None
        """(time.monotonic(), run time) of this system's first cycle: the origin of its schedule."""
        self.timing = timing
        """A ``hardware_interface.timing.CsvRows`` of ``TIMING_COLUMNS``, or None."""
        self.t_offset = t_offset
        """s added to the run time in timing rows (the move to start logs its cycles at negative times)."""
        self.return_delay_s = return_delay_s
        """s, the servos' return delays summed over one BULK_READ (``return_delay_time`` registers, read at start-up):
        added to each read's timeout, beyond the status packets' wire time and ``bus_timeout_s``."""
        self.halted = False
        """Set by ``torque_off_now``: the cycle sends nothing more."""
        self.torque_mode_ids: list[int] = []
        """Servos to switch into torque mode right after the first cycle's goal torques (the hand-over from the
        move to start, which runs in position mode)."""
        self.trip: Trip | None = None
        self.trip_wall: float | None = None
        self.torque_off_wall: float | None = None
        """time.monotonic() when torque was switched off after a trip (None: not yet)."""
        self.last_measurement: Measurement | None = None
        self.last_command = np.full(n, np.nan)
        """``arm.command`` (SI) of the latest cycle's SYNC_WRITE, NaN before the first (the log's ``cmd_*``)."""
        self.held_goal = layout.goals_raw(layout.held)
        self._requests = loop_read_requests(layout, settings.read_current, command_mode)
        """The cycles' read requests in turn (``loop_read_requests``): in current mode torque mode must stay on, read
        back from the first cycle (the hand-over's, which writes it before its BULK_READ) on."""
        self._mode_checks = [[(sid, *layout.table(sid).mode_check) for sid, names in r.items()
                              if layout.table(sid).mode_check is not None and layout.table(sid).mode_check[0] in names]
                             for r in self._requests]
        """Per request: (id, register, value in torque mode) of each mode register it reads back."""
        self._turn = 0
        """Index in ``_requests`` of the next cycle's read (the next after each valid read)."""
        self._timing_of_reads({})
        self._has_current = current_mask(layout)
        self._wall0: float | None = None
        self._last_valid_wall = 0.0
        self._last_start: float | None = None
        self.DeclareVectorInputPort("arm.command", BasicVector(n))
        self._q = self.DeclareDiscreteState(n)
        self._qd = self.DeclareDiscreteState(n)
        self._i = self.DeclareDiscreteState(n)
        self._aux = self.DeclareDiscreteState(len(AUX_FIELDS))
        self.DeclareStateOutputPort("arm.position_measured", self._q)
        self.DeclareStateOutputPort("arm.velocity_estimated", self._qd)
        self.DeclareStateOutputPort("arm.current_measured", self._i)
        self.DeclareStateOutputPort("bus.status", self._aux)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._cycle)

    # --- state --------------------------------------------------------------------------------------------

    def set_measurement(self, context, m: Measurement, t: float = 0.0) -> None:
        """Start the state at the start-up read ``m`` (call on the system's context before simulating)."""
        context.SetDiscreteState(self._q, m.q)
        context.SetDiscreteState(self._qd, m.qd)
        context.SetDiscreteState(self._i, m.current)  # NaN where not measured
        context.SetDiscreteState(self._aux, [t, 1.0, 0.0, 0.0, 0.0])
        self.last_measurement = m

    def continue_from(self, other: "ServoBusSystem") -> None:
        """Count wall-clock times on from ``other``'s cycles (one timing log for the move to start and the run)."""
        self._wall0, self._last_start = other._wall0, other._last_start
        self._last_valid_wall = other._last_valid_wall if other._wall0 is not None else 0.0

    def set_return_delays(self, delays: dict[int, float]) -> None:
        """Each powered servo's return delay in s (read at start-up, ``bus_startup.return_delays_s``): their sum
        stretches each read's timeout, and they place each joint's measurement in time (``sample_offsets_s``)."""
        self.return_delay_s = float(sum(delays.get(sid, 0.0) for sid in self._requests[0]))
        self._timing_of_reads(delays)

    def _timing_of_reads(self, delays: dict[int, float]) -> None:
        """Each read request's status bytes on the wire, and each joint's sample offset: their mean over the turns
        (the first cycle's apart), which differ by the mode register of one servo (at most 0.27 ms at 1 Mbps)."""
        baud = getattr(self.bus, "baud", 1_000_000)
        fast_ids = getattr(self.bus, "fast_ids", None)  # start-up may have turned Fast Sync Read on since built
        self._fast = bool(fast_ids) and set(self._requests[0]) <= set(fast_ids)
        self._wires_s = [read_wire_time_s(r, baud, self.layout, self._fast) for r in self._requests]
        """s on the wire of the status packets one BULK_READ of each of ``_requests`` returns."""
        turns = self._requests[1:] or self._requests
        self.sample_offsets_s = np.mean([sample_offsets_s(self.layout, r, baud, delays, self._fast) for r in turns],
                                        axis=0)
        """s after each cycle's start at which each active joint was measured (``set_return_delays``)."""

    def enter_torque_mode_after_first_cycle(self, ids) -> None:
        """Switch ``ids`` into torque mode right after the first cycle's goal torques are written (the hand-over
        from the move to start, which runs in position mode)."""
        self.torque_mode_ids = list(ids)

    def torque_off_now(self) -> None:
        """Torque off on every servo now (best effort, never raises); for other systems' trips (the IMU's). No
        command is sent after it."""
        self.halted = True
        self._torque_off()

    def _torque_off(self) -> None:
        """Torque off on every servo (best effort, never raises); ``torque_off_wall`` records when."""
        try:
            self.bus.torque_off_all(self.layout.all_ids)
        finally:
            self.torque_off_wall = time.monotonic()

    @property
    def first_cycle_monotonic(self) -> float | None:
        """time.monotonic() at the start of the first cycle (timing.csv's ``start_s`` counts from it)."""
        return self._wall0

    def status(self, context) -> dict:
        return dict(zip(AUX_FIELDS, context.get_discrete_state(self._aux).value()))

    # --- the cycle ------------------------------------------------------------------------------------------

    def _write_commands(self, command: np.ndarray) -> list[int]:
        """Send the cycle's commands; returns the servos a hand-over to current mode did not switch (P2)."""
        layout = self.layout
        ids = layout.ids
        if self.command_mode == "position":
            raw = {sid: layout.goal_raw(sid, q) for sid, q in zip(ids, np.asarray(command, dtype=float))}
            raw.update(self.held_goal)
            self.bus.sync_write("goal_position", raw)
            return []
        goals = {sid: layout.table(sid).goal_current_raw(float(i)) for sid, i in zip(ids, np.asarray(command))}
        if self.torque_mode_ids:  # the hand-over from the move to start (position mode) to current mode
            from hardware_interface.servo_modes import hand_over_to_current

            failed = hand_over_to_current(self.bus, layout, self.torque_mode_ids, goals)
            self.torque_mode_ids = []
            return failed
        self.bus.sync_write(layout.table(ids[0]).goal_current, goals)
        return []

    def read_margin_s(self, elapsed_s: float = 0.0) -> float:
        """s a BULK_READ attempt waits beyond its status packets' wire time: the cycle's budget left after
        ``elapsed_s`` shared among the attempts (``retries`` + 1), less their wire time and the USB adapter's latency
        timer (the port handler adds both), but never less than ``bus_timeout_s`` plus the servos' return delays."""
        attempts = self.settings.retries + 1
        latency_s = getattr(getattr(self.bus, "port", None), "latency_ms", 0.0) / 1000.0
        wire_s = self._wires_s[self._turn]  # this cycle's read
        share = (self.settings.cycle_budget * self.period_s - elapsed_s) / attempts - wire_s - latency_s
        return max(self.settings.bus_timeout_s + self.return_delay_s, share)

    def _bulk_read(self, start: float) -> dict:
        """The cycle's BULK_READ, retried (up to ``retries`` times, each counted) only while the retry fits in the
        cycle's budget (``cycle_budget`` of the period, judged by the failed attempt's duration): a cycle never
        overruns its period by waiting out timeouts, so a silent bus costs one period per cycle and the watchdog's
        count of cycles is a bound in wall-clock time (see ``HardwareSettings.watchdog_periods``). After a failed
        attempt the late answers it may still get are discarded (``DynamixelBus.discard_late_answers``)."""
        bus, port = self.bus, getattr(self.bus, "port", None)
        saved = bus.retries, getattr(port, "timeout_ms", None)
        bus.retries = 0
        budget = self.settings.cycle_budget * self.period_s
        if saved[1] is not None:
            port.timeout_ms = 1000.0 * self.read_margin_s(time.monotonic() - start)
        try:
            for attempt in range(self.settings.retries + 1):
                t0 = time.monotonic()
                try:
                    return bus.bulk_read(self._requests[self._turn])
                except (BusTimeout, ChecksumError):
                    if hasattr(bus, "discard_late_answers"):  # else the next read may take them for its own
                        bus.discard_late_answers()
                    now = time.monotonic()
                    # A retry costs what this attempt did, its discard included: it is tried only if that fits.
                    if attempt == self.settings.retries or (now - start) + (now - t0) > budget:
                        raise
                    bus.stats.retries += 1
            raise AssertionError("unreachable")
        finally:
            bus.retries = saved[0]
            if saved[1] is not None:
                port.timeout_ms = saved[1]

    def _left_torque_mode(self, raw: dict) -> list[int]:
        """The servos whose mode register this cycle read back, and not as torque mode."""
        return [sid for sid, name, value in self._mode_checks[self._turn] if raw[sid][name] != value]

    def _stats(self) -> tuple[int, int, int]:
        s = self.bus.stats
        get = (lambda k: s.get(k, 0)) if isinstance(s, dict) else (lambda k: getattr(s, k, 0))
        return int(get("retries")), int(get("timeouts")), int(get("checksum_errors"))

    def _stop(self, trip: Trip) -> EventStatus:
        """Torque off on every servo now (best effort, never raises), then end the simulation."""
        self.trip, self.trip_wall = trip, time.monotonic()
        self._torque_off()
        return EventStatus.ReachedTermination(self, f"{trip.kind}: {trip.detail}")

    def _cycle(self, context, discrete_state):
        if self.trip is not None:  # stopped already (the simulator was advanced again)
            return EventStatus.ReachedTermination(self, f"{self.trip.kind}: {self.trip.detail}")
        if self.halted:  # another system's trip switched torque off
            return EventStatus.ReachedTermination(self, "torque switched off")
        t = context.get_time()
        command = self.get_input_port(0).Eval(context)
        aux = context.get_discrete_state(self._aux).value().copy()
        start = time.monotonic()
        if self._wall0 is None:
            self._wall0 = self._last_valid_wall = start
        period = np.nan if self._last_start is None else start - self._last_start
        self._last_start = start
        if self._clock_origin is None:  # this simulator's schedule starts here (a hand-over gap is not a lag)
            self._clock_origin = (start, t)
            own_period = None
        else:
            own_period = period
        lag = (start - self._clock_origin[0]) - (t - self._clock_origin[1])
        before = self._stats()
        write_s = read_s = np.nan
        status = EventStatus.Succeeded()
        measurement = None
        late = self.wall_clock.check(t, own_period, lag)
        if late is not None:  # a starved or frozen loop: stop before sending a command that is already stale
            status = self._stop(late)
        try:
            if self.command_mode == "position" and self.trip is None:
                trip = self.guards.check(t, context.get_discrete_state(self._q).value(),
                                         context.get_discrete_state(self._qd).value(), None, q_goal=command)
                if trip is not None:  # a goal beyond the guarded range is never sent
                    status = self._stop(trip)
            if self.trip is None:
                unswitched = self._write_commands(command)
                self.last_command = np.array(command, dtype=float)
                if unswitched:
                    status = self._stop(Trip("torque_mode", f"servo(s) {', '.join(map(str, unswitched))} did not "
                                                            "read back current mode after the hand-over", t))
                    raise _Stopped
                write_s = time.monotonic() - start
                raw = self._bulk_read(start)
                measurement = measurement_from_raw(self.layout, raw)
                read_s = time.monotonic() - start - write_s
                off = self._left_torque_mode(raw)
                self._turn = self._turn % (len(self._requests) - 1) + 1 if len(self._requests) > 1 else 0
                if off:
                    status = self._stop(Trip("torque_mode", f"servo(s) {', '.join(map(str, off))} read torque "
                                                            "control mode 0 in a current-mode run", t))
        except (BusTimeout, ChecksumError) as e:
            # No valid status for watchdog_periods bus cycles in a row. (Counted in cycles, not wall-clock time: a
            # cycle that waits out a timeout and a retry lasts longer than a period, and one transient failure
            # after it must not stop the run.)
            silent_s = time.monotonic() - self._last_valid_wall
            if self.watchdog.miss():
                status = self._stop(Trip("watchdog", f"no valid status for {self.watchdog.missed} bus cycles, "
                                                     f"{1000 * silent_s:.0f} ms (last: {e})", t))
        except ServoError as e:
            if isinstance(getattr(e, "result", None), dict) and all(i in e.result for i in self.layout.ids):
                measurement = measurement_from_raw(self.layout, e.result)  # the cycle's reads are still good
            status = self._stop(Trip("servo_error", str(e), t))
        except PortGone as e:
            status = self._stop(Trip("port_gone", str(e), t))
        except _Stopped:
            pass
        after = self._stats()
        valid = measurement is not None
        aux[0], aux[1], aux[2] = t, float(valid), aux[2] + 1
        if valid:
            self.watchdog.valid()
            self._last_valid_wall = time.monotonic()
            self.last_measurement = measurement
            discrete_state.set_value(self._q, measurement.q)
            discrete_state.set_value(self._qd, measurement.qd)
            discrete_state.set_value(self._i, measurement.current)
            trip = self.guards.check(t, measurement.q, measurement.qd,
                                     guard_current(self.layout, measurement, self._has_current))
            if trip is not None and self.trip is None:
                status = self._stop(trip)
        aux[3], aux[4] = self.watchdog.missed, self.watchdog.total_missed
        discrete_state.set_value(self._aux, aux)
        if self.timing is not None:
            self.timing.append((t + self.t_offset, int(aux[2]) - 1, start - self._wall0, write_s, read_s, period,
                                *(a - b for a, b in zip(after, before)), int(valid), lag))
        return status
