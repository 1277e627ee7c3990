"""The emulated Protocol 2.0 servos (X series, MX(2.0)): what each instruction does to their control tables.

The same shape as the Protocol 1.0 ``emulator.servo_bank.ServoBank`` (pure logic, no timing: ``handle(packet)``
returns the status packets in answer order with each servo's return delay; the physics behind the active joints),
with the Protocol 2.0 firmware behaviour of the e-manual (``docs/en/dxl/protocol2.md``, the X-series and MX(2.0)
control-table pages):

- the status packet's error field: Result Fail, Instruction, CRC, Data Range, Data Length, Data Limit, Access
  error numbers, and bit 7 (alert) in every status packet while Hardware Error Status (70) is not 0;
- a WRITE outside the defined registers or to a read-only one, or to the EEPROM area (below 64) while torque is on,
  is an Access Error; one that covers part of a multi-byte register a Data Length Error ("when you attempt to only
  use 2 bytes of a item that has been defined as 4 bytes"); a value outside a register's range a Data Range Error;
  a Goal Position outside Min/Max Position Limit in Position Control Mode, a Goal Current, Goal PWM or Goal
  Velocity beyond Current/PWM/Velocity Limit a Data Limit Error (ASSUMED: refused, nothing written);
- a hardware error (the ``error:ID:BIT@T`` fault, or the PWM held at Goal PWM for ``OVERLOAD_HOLD_S``: overload)
  sets its bit in Hardware Error Status; if the bit is in Shutdown (63, factory 52) Torque Enable is cleared and the
  output is 0 %, and "REBOOT is the only method to reset Torque Enable(64) to '1'": a torque-on write is answered
  with the alert and ignored until a REBOOT (which clears the error, the RAM back to its defaults);
- switching Operating Mode resets Goal PWM and Goal Current to PWM Limit and Current Limit and the profile to 0;
- status return level 0 answers PING only, 1 PING and the reads (READ, Sync Read, Bulk Read, ASSUMED for the group
  reads), 2 everything; to the broadcast ID only PING, Sync Read and Bulk Read answer, each servo in turn;
- Sync Read and Bulk Read: each servo answers after the one before it; a silent servo silences the rest (ASSUMED,
  as on Protocol 1.0). Fast Sync Read (firmware 45+ of the X430/540, ``control_table2.FAST_SYNC_READ_FIRMWARE``):
  the servos build one status packet in turn, each part after its return delay (ASSUMED); a servo without it does
  not answer the instruction, nor the servos after it (ASSUMED: an unknown instruction to the broadcast ID).

Deviations: a corrupted instruction gets no answer (the real servo may answer with the CRC error); the Bus Watchdog
(98), the secondary ID, the time-based profile and the indirect addresses are stored or absent, not modelled; the
temperature reads a constant.
"""

from emulator.servo_bank import OVERLOAD_HOLD_S, EmulatedServo, ServoBank, initial_table
from hardware_interface import protocol2 as P2
from models import control_table2 as ct2

_PRESENT = {"present_position": "present_position_raw", "present_velocity": "present_speed_raw",
            "present_current": "present_current_raw", "present_input_voltage": "present_voltage_raw"}
_TRAJECTORY = {"position_trajectory": "position_trajectory_raw", "velocity_trajectory": "velocity_trajectory_raw"}
_FIRMWARE_KEYS = ("position_p_gain", "position_i_gain", "position_d_gain", "feedforward_1st_gain",
                  "feedforward_2nd_gain", "goal_pwm", "profile_velocity", "profile_acceleration", "operating_mode",
                  "torque_enable")
"""Registers the physics' firmware model reads (``systems.servo_x.REGISTER_FIELDS``, in that order)."""
FIRMWARE_FIELDS = ("p_gain", "i_gain", "d_gain", "ff1_gain", "ff2_gain", "goal_pwm", "profile_velocity",
                   "profile_acceleration", "operating_mode", "torque_enable")
_LIMITED = {"goal_current": "current_limit", "goal_pwm": "pwm_limit", "goal_velocity": "velocity_limit",
            "profile_velocity": "velocity_limit"}
READS = (P2.READ, P2.SYNC_READ, P2.FAST_SYNC_READ, P2.BULK_READ)


def _err(name: str) -> int:
    return ct2.error_field(name)


class ServoBank2(ServoBank):
    """All Protocol 2.0 servos on the emulated bus, by ID; see the module docstring."""

    protocol = 2

    # --- time-driven firmware -------------------------------------------------------------------------------

    def refresh(self, ids=None, t: float | None = None) -> None:
        with self.lock:
            servos = self.servos.values() if ids is None else [self.servos[i] for i in ids if i in self.servos]
            for servo in servos:
                values = self.locked_values[servo.joint] if servo.locked else self.physics.present(servo.joint)
                spec = servo.spec
                for name, key in _PRESENT.items():
                    if spec.has(name):
                        servo.set(name, values[key])
                servo.set(spec.effort, values["present_load_raw"])
                for name, key in _TRAJECTORY.items():
                    servo.set(name, values.get(key, values["present_position_raw"] if name == "position_trajectory"
                                               else 0))
                servo.set("moving", 1 if abs(values["present_speed_raw"]) > 1 else 0)
                if t is not None:
                    servo.set("realtime_tick", int(t * 1000.0) % 32768)
                if servo.locked or t is None:
                    continue
                limit = abs(servo.get("goal_pwm"))
                pwm = abs(values["present_load_raw"]) if spec.effort == "present_pwm" else \
                    abs(values["present_load_raw"]) * ct2.PWM_FULL_SCALE / 1000.0
                if servo.get("torque_enable") and limit > 0 and pwm >= limit:
                    if servo.saturated_since is None:
                        servo.saturated_since = t
                    elif t - servo.saturated_since >= OVERLOAD_HOLD_S:
                        self.raise_alarm(servo, "overload")
                else:
                    servo.saturated_since = None

    def raise_alarm(self, servo: EmulatedServo, bit: str) -> None:
        """Latch hardware error ``bit``; in the Shutdown mask it clears Torque Enable (output 0 %)."""
        with self.lock:
            mask = ct2.hardware_error_byte([bit])
            servo.alarm |= mask
            servo.set("hardware_error_status", servo.alarm)
            if servo.get("shutdown") & mask:
                servo.set("torque_enable", 0)
                self._sync_firmware(servo)

    # --- instructions ---------------------------------------------------------------------------------------

    def handle(self, packet) -> list[tuple[int, float, bytes]]:
        with self.lock:
            inst, pid, params = packet.code, packet.id, bytes(packet.params)
            if inst in (P2.SYNC_READ, P2.FAST_SYNC_READ):
                return self._sync_read(params, fast=inst == P2.FAST_SYNC_READ)
            if inst == P2.BULK_READ:
                return self._bulk_read(params)
            if inst == P2.SYNC_WRITE:
                self._sync_write(params)
                return []
            if inst == P2.BULK_WRITE:
                self._bulk_write(params)
                return []
            if pid == P2.BROADCAST_ID:
                targets = sorted(self.servos.values(), key=lambda s: s.get("id"))
            elif pid in self.servos:
                targets = [self.servos[pid]]
            else:
                return []
            if inst == P2.READ:
                self.refresh([s.get("id") for s in targets])
            replies = []
            for servo in targets:
                if servo.silent:
                    continue
                error, data, after = self._execute(servo, inst, params, broadcast=pid == P2.BROADCAST_ID)
                answer = inst == P2.PING if pid == P2.BROADCAST_ID else self._answers(servo, inst)
                if answer:
                    replies.append(self._status(servo, error, data))
                if after is not None:
                    after()
            return replies

    def _answers(self, servo: EmulatedServo, inst: int) -> bool:
        level = servo.get("status_return_level")
        return inst == P2.PING or level == 2 or (level == 1 and inst in READS)

    def _status(self, servo: EmulatedServo, error: int, data: bytes = b"") -> tuple[int, float, bytes]:
        servo_id = servo.get("id")
        alert = ct2.ALERT_BIT if servo.get("hardware_error_status") else 0
        return servo_id, servo.return_delay_s, P2.status(servo_id, error | alert, data)

    def _read(self, servo: EmulatedServo, address: int, length: int) -> tuple[int, bytes]:
        if length == 0 or address + length > len(servo.table):
            return _err("access"), b""
        return 0, bytes(servo.table[address:address + length])

    def _execute(self, servo: EmulatedServo, inst: int, params: bytes, broadcast: bool = False):
        """(error field, data, action after the status) of one instruction on one servo."""
        if inst == P2.PING:
            model = servo.get("model_number")
            return 0, bytes((model & 0xFF, model >> 8, servo.get("firmware_version"))), None
        if inst == P2.READ:
            if len(params) != 4:
                return _err("instruction"), b"", None
            return (*self._read(servo, params[0] | params[1] << 8, params[2] | params[3] << 8), None)
        if inst in (P2.WRITE, P2.REG_WRITE):
            if len(params) < 3:
                return _err("instruction"), b"", None
            if inst == P2.REG_WRITE:
                servo.pending = bytes(params)
                servo.set("registered_instruction", 1)
                return 0, b"", None
            return self._write(servo, params[0] | params[1] << 8, params[2:]), b"", None
        if inst == P2.ACTION:
            if servo.pending is None:
                return _err("instruction"), b"", None
            data, servo.pending = servo.pending, None
            servo.set("registered_instruction", 0)
            return self._write(servo, data[0] | data[1] << 8, data[2:]), b"", None
        if inst == P2.REBOOT:
            return 0, b"", lambda: self._reboot(servo)
        if inst == P2.FACTORY_RESET:
            option = params[0] if params else 0xFF
            if broadcast and option == 0xFF:  # "will NOT be executed" (X and MX(2.0) firmware 42+)
                return 0, b"", None
            return 0, b"", lambda: self._factory_reset(servo, option)
        if inst == P2.CLEAR:
            return (_err("result_fail") if servo.get("moving") else 0), b"", None
        return _err("instruction"), b"", None

    def _write(self, servo: EmulatedServo, address: int, data: bytes) -> int:
        """Write ``data`` at ``address``, all or nothing; the error number of the first check that fails."""
        spec = servo.spec
        end = address + len(data)
        touched = [r for r in spec.registers.values() if r.address < end and address < r.address + r.size]
        covered = sum(min(end, r.address + r.size) - max(address, r.address) for r in touched)
        if not touched or covered != len(data) or end > len(servo.table):
            return _err("access")  # a byte that belongs to no register
        torque_on = servo.get("torque_enable")
        for reg in touched:
            if not reg.writable or (reg.eeprom and torque_on):
                return _err("access")
        if any(reg.address < address or reg.address + reg.size > end for reg in touched):
            return _err("data_length")
        image = bytearray(servo.table)
        image[address:end] = data
        values = {reg.name: reg.decode(image[reg.address:reg.address + reg.size]) for reg in touched}
        probe = EmulatedServo(servo.joint, servo.model, image)
        for name, value in values.items():
            reg = spec.register(name)
            if not reg.lo <= value <= reg.hi:
                return _err("data_range")
            if name == "operating_mode" and value not in ct2.OPERATING_MODES[servo.model]:
                return _err("data_range")
            if name in _LIMITED and abs(value) > probe.get(_LIMITED[name]):
                return _err("data_limit")
            if name == "goal_position" and probe.get("operating_mode") == ct2.POSITION_MODE and not (
                    probe.get("min_position_limit") <= value <= probe.get("max_position_limit")):
                return _err("data_limit")
        if servo.alarm and values.get("torque_enable"):
            return 0  # latched hardware error: only a REBOOT lets torque on again (the alert is in the status)
        old_mode = servo.get("operating_mode")
        servo.table[:] = image
        names = set(values)
        if "operating_mode" in names and servo.get("operating_mode") != old_mode:
            servo.set("goal_pwm", servo.get("pwm_limit"))
            if spec.has("goal_current"):
                servo.set("goal_current", servo.get("current_limit"))
            servo.set("profile_velocity", 0)
            servo.set("profile_acceleration", 0)
            names |= {"goal_pwm", "goal_current", "profile_velocity", "profile_acceleration"}
        if "id" in names:
            self._rekey(servo)
        self._apply(servo, names)
        return 0

    def _apply(self, servo: EmulatedServo, names: set[str]) -> None:
        if servo.locked:
            return
        if "goal_position" in names:
            self.physics.set_goal_position(servo.joint, servo.get("goal_position"))
        if "goal_current" in names and servo.spec.has("goal_current"):
            self.physics.set_goal_current(servo.joint, servo.spec.goal_current_amps(servo.get("goal_current")))
        if names & set(_FIRMWARE_KEYS):
            self._sync_firmware(servo)

    def _sync_firmware(self, servo: EmulatedServo) -> None:
        if servo.locked:
            return
        self.physics.configure(servo.joint, **{f: servo.get(r) for f, r in zip(FIRMWARE_FIELDS, _FIRMWARE_KEYS)})

    def reboot(self, servo: EmulatedServo) -> None:
        """A brown-out and restart (the fault ``reboot``): as a REBOOT instruction leaves the servo."""
        with self.lock:
            self._reboot(servo)

    def _reboot(self, servo: EmulatedServo) -> None:
        """REBOOT: the error cleared, RAM back to its defaults (EEPROM kept), torque off."""
        eeprom = bytes(servo.table[:ct2.EEPROM_END])
        servo.table[:] = initial_table(servo.model, servo.get("id"), servo.get("baud_rate"),
                                       servo.get("return_delay_time"))
        servo.table[:ct2.EEPROM_END] = eeprom
        servo.set("goal_pwm", servo.get("pwm_limit"))
        if servo.spec.has("goal_current"):
            servo.set("goal_current", servo.get("current_limit"))
        servo.alarm = 0
        servo.pending = None
        self._sync_firmware(servo)

    def _factory_reset(self, servo: EmulatedServo, option: int) -> None:
        keep_id = option in (0x01, 0x02)
        keep_baud = option == 0x02
        servo.table[:] = initial_table(servo.model, servo.get("id") if keep_id else 1,
                                       servo.get("baud_rate") if keep_baud else 1, 250)
        servo.alarm = 0
        self._rekey(servo)
        self._sync_firmware(servo)

    def _sync_write(self, params: bytes) -> None:
        if len(params) < 4:
            return
        address, size = params[0] | params[1] << 8, params[2] | params[3] << 8
        body = params[4:]
        if size == 0 or len(body) % (size + 1):
            return
        for k in range(0, len(body), size + 1):
            servo = self.servos.get(body[k])
            if servo is not None and not servo.silent:
                self._write(servo, address, body[k + 1:k + 1 + size])

    def _bulk_write(self, params: bytes) -> None:
        k = 0
        while k + 5 <= len(params):
            servo_id, address, size = params[k], params[k + 1] | params[k + 2] << 8, params[k + 3] | params[k + 4] << 8
            servo = self.servos.get(servo_id)
            if servo is not None and not servo.silent:
                self._write(servo, address, params[k + 5:k + 5 + size])
            k += 5 + size

    def _group(self, blocks: list[tuple[int, int, int]]) -> list[tuple[EmulatedServo, int, bytes]]:
        """(servo, error, data) of each block in answer order, up to the first servo that does not answer."""
        self.refresh([b[0] for b in blocks])
        out = []
        for servo_id, address, length in blocks:
            servo = self.servos.get(servo_id)
            if servo is None or servo.silent or servo.get("status_return_level") < 1:
                break
            error, data = self._read(servo, address, length)
            out.append((servo, error, data))
        return out

    def _sync_read(self, params: bytes, fast: bool) -> list[tuple[int, float, bytes]]:
        if len(params) < 5:
            return []
        address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
        ids = list(params[4:])
        if fast:  # a servo without Fast Sync Read does not answer it, nor the servos after it
            able = []
            for sid in ids:
                servo = self.servos.get(sid)
                need = ct2.FAST_SYNC_READ_FIRMWARE.get(servo.model) if servo is not None else None
                if need is None or servo.get("firmware_version") < need:
                    break
                able.append(sid)
            ids = able
        answered = self._group([(sid, address, length) for sid in ids])
        if not fast:
            return [self._status(s, e, d) for s, e, d in answered]
        parts = [(s.get("id"), e | (ct2.ALERT_BIT if s.get("hardware_error_status") else 0),
                  d if d else bytes(length)) for s, e, d in answered]
        raws = P2.fast_sync_status_parts(parts, total=len(params) - 4)
        return [(s.get("id"), s.return_delay_s, raw) for (s, _, _), raw in zip(answered, raws)]

    def _bulk_read(self, params: bytes) -> list[tuple[int, float, bytes]]:
        if len(params) < 5 or len(params) % 5:
            return []
        blocks = [(params[k], params[k + 1] | params[k + 2] << 8, params[k + 3] | params[k + 4] << 8)
                  for k in range(0, len(params), 5)]
        return [self._status(s, e, d) for s, e, d in self._group(blocks)]
