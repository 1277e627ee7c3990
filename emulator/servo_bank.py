"""The emulated servos' control tables and what each Protocol 1.0 instruction does to them.

Pure logic, no timing: ``ServoBank.handle(packet)`` returns the status packets to send, in order, each with the
servo's return delay; the serial side (``emulator.serial_server``) adds wire time and faults. Servo IDs come from
``models.parameters.servo_ids``; servos of active joints are backed by ``emulator.physics.ArmPhysics``, servos
of locked joints hold their locked angle (``when_locked`` ``hold``: torque on; ``unpowered``: torque off).

Firmware behaviour modelled (ROBOTIS e-manual, MX Protocol 1.0): range / instruction error bits, status return
level, return delay, error bits of the shutdown mask (overload, overheating) set the torque limit register to 0
and stay set until the torque limit is written again; in a BULK_READ each servo answers after the one before it
and a silent servo silences the ones after it; at power-up the torque limit takes the max torque register's value.
Angle limits (e-manual "CW/CCW Angle Limit", "Goal Position"): in joint mode (not both limits 0, wheel mode, nor
both 4095, multi-turn) a goal position outside [CW, CCW] sets the angle-limit error bit in every status packet
while it stands, and the servo drives to the goal clamped into the limits (ASSUMED: the e-manual says the limits
restrain the motion, not whether the goal is clamped or ignored); with the angle-limit bit in the shutdown mask
the torque limit drops to 0. Writes (ASSUMED, the e-manual is silent): the control table is a byte array, so a
WRITE may cover part of a multi-byte register (the low byte of the goal position alone); the register then holds
the bytes written and its other bytes as they were, and the whole value is range-checked (out of range: range
bit, nothing written). Deviations: a RESET keeps the ID and baud rate (the real servo
returns to ID 1 and 57600 bps), a corrupted instruction packet gets no answer (the real servo may answer with
the checksum bit), the EEPROM lock (47) is stored but does not block writes.
"""

import threading
from dataclasses import dataclass, field

from hardware_interface import protocol as P
from models import control_table2 as ct2
from models.control_table import (
    EEPROM_END,
    FIRMWARE_VERSION,
    TABLE_SIZE,
    error_byte,
    goal_torque_to_amps,
    registers_of,
    signed_magnitude_to_int,
)
from models.servo_tables import ServoTable, table_for

_FIRMWARE_KEYS = {"p_gain": "p_gain", "i_gain": "i_gain", "d_gain": "d_gain", "torque_limit": "torque_limit",
                  "torque_enable": "torque_enable", "torque_control_mode_enable": "torque_mode"}
_PRESENT = {"present_position": "present_position_raw", "present_speed": "present_speed_raw",
            "present_load": "present_load_raw", "present_voltage": "present_voltage_raw",
            "current": "present_current_raw"}
TEMPERATURE_C = 32
"""Present temperature the emulated servos report. ASSUMED: a warm servo in a lab (no thermal model)."""
OVERLOAD_HOLD_S = 2.0
"""Seconds of a PWM output at the torque limit before the emulated firmware flags overload. ASSUMED: ROBOTIS
does not publish the MX overload criterion; a sustained stall of this length trips it."""


@dataclass
class EmulatedServo:
    """One servo: its control-table image, model, joint, alarm bits and fault state."""

    joint: str
    model: int
    table: bytearray
    locked: bool = False
    alarm: int = 0
    """Error bits the firmware latched (overload, overheating, ...), sent in every status packet."""
    silent: bool = False
    """A fault: the servo no longer answers."""
    pending: bytes | None = None
    """REG_WRITE data (address first) waiting for ACTION."""
    saturated_since: float | None = None
    extra: dict = field(default_factory=dict)

    @property
    def spec(self) -> ServoTable:
        """The servo's control table (``models.servo_tables``): its registers' layout, ranges and units."""
        return table_for(self.model)

    def get(self, name: str) -> int:
        reg = self.spec.register(name)
        return reg.decode(self.table[reg.address:reg.address + reg.size])

    def set(self, name: str, value: int) -> None:
        reg = self.spec.register(name)
        bits = 8 * reg.size
        value = int(value) & ((1 << bits) - 1)  # the register's bytes, whatever the sign
        self.table[reg.address:reg.address + reg.size] = value.to_bytes(reg.size, "little")

    @property
    def return_delay_s(self) -> float:
        return self.get("return_delay_time") * self.spec.return_delay_s_per_unit


def initial_table(model: int, servo_id: int, baud_register: int, return_delay: int) -> bytearray:
    """A factory control table of a ``model`` servo with ``servo_id``, baud and return-delay registers."""
    spec = table_for(model)
    table = bytearray(spec.table_size)
    for reg in spec.registers.values():
        if reg.initial is not None:
            table[reg.address:reg.address + reg.size] = reg.encode(reg.initial)
    servo = EmulatedServo("", model, table)
    servo.set("model_number", model)
    servo.set("firmware_version", ct2.FIRMWARE_VERSION if spec.protocol == 2 else FIRMWARE_VERSION)
    servo.set("id", servo_id)
    servo.set("baud_rate", baud_register)
    servo.set("return_delay_time", return_delay)
    if spec.protocol == 2:  # power-up as after a mode switch (ASSUMED): Goal PWM / Current at their limits
        servo.set("goal_pwm", servo.get("pwm_limit"))
        if spec.has("goal_current"):
            servo.set("goal_current", servo.get("current_limit"))
    else:
        servo.set("torque_limit", servo.get("max_torque"))  # power-up: Torque Limit = Max Torque (e-manual)
    servo.set("present_temperature", TEMPERATURE_C)
    return table


def joint_mode(servo: "EmulatedServo") -> bool:
    """Neither wheel mode (both angle limits 0) nor multi-turn mode (both 4095): e-manual "CW/CCW Angle Limit"."""
    cw, ccw = servo.get("cw_angle_limit"), servo.get("ccw_angle_limit")
    return not (cw == ccw == 0 or cw == ccw == 4095)


def goal_outside_limits(servo: "EmulatedServo") -> bool:
    """Whether the goal position lies outside [CW, CCW] in joint mode (the angle-limit error condition)."""
    return joint_mode(servo) and not servo.get("cw_angle_limit") <= servo.get("goal_position") <= servo.get(
        "ccw_angle_limit")


def clamped_goal(servo: "EmulatedServo") -> int:
    """The goal the firmware drives to: the goal position clamped into the angle limits in joint mode."""
    goal = servo.get("goal_position")
    if not joint_mode(servo):
        return goal
    return min(max(goal, servo.get("cw_angle_limit")), servo.get("ccw_angle_limit"))


class ServoBank:
    """All servos on the emulated bus, by ID; ``physics`` (``ArmPhysics``) backs the active joints."""

    def __init__(self, servos: dict[int, EmulatedServo], physics, locked_values: dict[str, dict]) -> None:
        self.servos = servos
        self.physics = physics
        self.locked_values = locked_values
        self.lock = threading.RLock()

    # --- time-driven firmware -------------------------------------------------------------------------------

    def refresh(self, ids=None, t: float | None = None) -> None:
        """Copy the physics' present registers into the tables of ``ids`` (default all); with the time ``t``,
        also run the firmware's overload check (a PWM output held at the torque limit for ``OVERLOAD_HOLD_S``)."""
        with self.lock:
            servos = self.servos.values() if ids is None else [self.servos[i] for i in ids if i in self.servos]
            for servo in servos:
                values = self.locked_values[servo.joint] if servo.locked else self.physics.present(servo.joint)
                for name, key in _PRESENT.items():
                    if name == "current" and not servo.spec.has(name):
                        continue
                    servo.set(name, values[key])
                speed = signed_magnitude_to_int(values["present_speed_raw"])
                servo.set("moving", 1 if abs(speed) > 1 else 0)
                if servo.locked or t is None:
                    continue
                limit = servo.get("torque_limit")
                load = abs(signed_magnitude_to_int(values["present_load_raw"]))
                if servo.get("torque_enable") and limit > 0 and load >= limit:
                    if servo.saturated_since is None:
                        servo.saturated_since = t
                    elif t - servo.saturated_since >= OVERLOAD_HOLD_S:
                        self.raise_alarm(servo, "overload")
                else:
                    servo.saturated_since = None

    def raise_alarm(self, servo: EmulatedServo, bit: str) -> None:
        """Latch error ``bit``; if it is in the shutdown mask, the torque limit drops to 0 (firmware shutdown)."""
        with self.lock:
            mask = error_byte([bit])
            servo.alarm |= mask
            if servo.get("shutdown") & mask:
                servo.set("torque_limit", 0)
                self._sync_firmware(servo)

    def reboot(self, servo: EmulatedServo) -> None:
        """A brown-out and restart (the fault ``reboot``): the EEPROM kept, the RAM at its power-up values (torque
        off, position mode, Torque Limit = Max Torque, goal torque 0), no alarm; Goal Position the present one
        (ASSUMED, as a servo powers up holding still)."""
        with self.lock:
            eeprom = bytes(servo.table[:EEPROM_END])
            position = servo.get("present_position")
            servo.table[:] = initial_table(servo.model, servo.get("id"), servo.get("baud_rate"),
                                           servo.get("return_delay_time"))
            servo.table[:EEPROM_END] = eeprom
            servo.set("torque_limit", servo.get("max_torque"))
            servo.set("goal_position", position)
            servo.alarm, servo.pending, servo.saturated_since = 0, None, None
            self._apply(servo, {"goal_position", "goal_torque", *_FIRMWARE_KEYS})

    # --- instructions ---------------------------------------------------------------------------------------

    def handle(self, packet: P.Packet) -> list[tuple[int, float, bytes]]:
        """Execute one instruction packet; returns (servo id, return delay s, status packet) in answer order."""
        with self.lock:
            inst, pid, params = packet.code, packet.id, packet.params
            if inst == P.SYNC_WRITE:
                self._sync_write(params)
                return []
            if inst == P.READ and pid in self.servos:
                self.refresh([pid])  # the present_* registers as of the simulation's last step
            elif inst == P.BULK_READ:
                self.refresh([params[k] for k in range(2, len(params), 3)])
                return self._bulk_read(params)
            if pid == P.BROADCAST_ID:
                targets = list(self.servos.values())
            elif pid in self.servos:
                targets = [self.servos[pid]]
            else:
                return []
            replies = []
            for servo in targets:
                error, data = self._execute(servo, inst, params)
                if pid != P.BROADCAST_ID and not servo.silent and self._answers(servo, inst):
                    replies.append(self._status(servo, error, data))
            return replies

    def _answers(self, servo: EmulatedServo, inst: int) -> bool:
        level = servo.get("status_return_level")
        return inst == P.PING or level == 2 or (level == 1 and inst == P.READ)

    def _status(self, servo: EmulatedServo, error: int, data: bytes = b"") -> tuple[int, float, bytes]:
        servo_id = servo.get("id")
        if not servo.locked and goal_outside_limits(servo) and not servo.get("torque_control_mode_enable"):
            error |= error_byte(["angle_limit"])
        return servo_id, servo.return_delay_s, P.status(servo_id, error | servo.alarm, data)

    def _execute(self, servo: EmulatedServo, inst: int, params: bytes) -> tuple[int, bytes]:
        instruction_bit = error_byte(["instruction"])
        if inst == P.PING:
            return 0, b""
        if inst == P.READ:
            if len(params) != 2:
                return instruction_bit, b""
            address, length = params
            if address + length > TABLE_SIZE or length == 0:
                return error_byte(["range"]), b""
            return 0, bytes(servo.table[address:address + length])
        if inst == P.WRITE:
            if len(params) < 2:
                return instruction_bit, b""
            return self._write(servo, params[0], params[1:]), b""
        if inst == P.REG_WRITE:
            if len(params) < 2:
                return instruction_bit, b""
            servo.pending = bytes(params)
            servo.set("registered", 1)
            return 0, b""
        if inst == P.ACTION:
            if servo.pending is None:
                return instruction_bit, b""
            data, servo.pending = servo.pending, None
            servo.set("registered", 0)
            return self._write(servo, data[0], data[1:]), b""
        if inst == P.RESET:
            keep = servo.get("id"), servo.get("baud_rate"), servo.get("return_delay_time")
            servo.table[:] = initial_table(servo.model, *keep)
            servo.alarm = 0
            self._sync_firmware(servo)
            return 0, b""
        return instruction_bit, b""

    def _write(self, servo: EmulatedServo, address: int, data: bytes) -> int:
        """Write ``data`` at ``address``: all or nothing; the range bit if any touched register refuses it. A write
        may cover part of a multi-byte register: its other bytes keep their values (module docstring)."""
        end = address + len(data)
        if end > TABLE_SIZE:
            return error_byte(["range"])
        image = bytearray(servo.table)
        image[address:end] = data
        touched = [r for r in registers_of(servo.model) if r.address < end and address < r.address + r.size]
        if not touched:
            return error_byte(["range"])  # no register there (e.g. torque mode on an MX-28)
        for reg in touched:
            value = int.from_bytes(image[reg.address:reg.address + reg.size], "little")
            if not reg.writable or not reg.lo <= value <= reg.hi:
                return error_byte(["range"])
        servo.table[:] = image
        names = {r.name for r in touched}
        if "torque_limit" in names and servo.get("torque_limit") > 0:
            servo.alarm &= ~error_byte(["overload", "overheating"])  # rewriting the limit recovers (e-manual)
        if "id" in names:
            self._rekey(servo)
        self._apply(servo, names)
        angle_bit = error_byte(["angle_limit"])
        if "goal_position" in names and goal_outside_limits(servo):
            if servo.get("shutdown") & angle_bit and not servo.locked:
                servo.set("torque_limit", 0)  # the shutdown mask names the angle-limit error: output 0 %
                self._sync_firmware(servo)
            return angle_bit
        return 0

    def _rekey(self, servo: EmulatedServo) -> None:
        old = next(k for k, v in self.servos.items() if v is servo)
        del self.servos[old]
        self.servos[servo.get("id")] = servo

    def _apply(self, servo: EmulatedServo, names: set[str]) -> None:
        """Pass the written registers on to the physics."""
        if servo.locked:
            return
        if names & {"goal_position", "cw_angle_limit", "ccw_angle_limit"}:
            self.physics.set_goal_position(servo.joint, clamped_goal(servo))
        if "goal_torque" in names:
            self.physics.set_goal_current(servo.joint, goal_torque_to_amps(servo.get("goal_torque")))
        if names & set(_FIRMWARE_KEYS):
            self._sync_firmware(servo)

    def _sync_firmware(self, servo: EmulatedServo) -> None:
        if servo.locked:
            return
        changes = {key: servo.get(name) for name, key in _FIRMWARE_KEYS.items() if servo.spec.has(name)}
        self.physics.configure(servo.joint, **changes)

    def _sync_write(self, params: bytes) -> None:
        if len(params) < 2:
            return
        address, size = params[0], params[1]
        body = params[2:]
        if size == 0 or len(body) % (size + 1):
            return
        for k in range(0, len(body), size + 1):
            servo = self.servos.get(body[k])
            if servo is not None:
                self._write(servo, address, body[k + 1:k + 1 + size])

    def _bulk_read(self, params: bytes) -> list[tuple[int, float, bytes]]:
        if len(params) < 4 or params[0] != 0 or (len(params) - 1) % 3:
            return []
        replies = []
        for k in range(1, len(params), 3):
            length, servo_id, address = params[k], params[k + 1], params[k + 2]
            servo = self.servos.get(servo_id)
            if servo is None or servo.silent:
                break  # each servo answers after the one before it: a silent one silences the rest
            error, data = self._execute(servo, P.READ, bytes((address, length)))
            replies.append(self._status(servo, error, data))
        return replies

