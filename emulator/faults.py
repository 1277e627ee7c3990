"""Faults the emulator injects on demand (``idse emulate --fault SPEC``), parsed from their one-word specs.

| spec | effect |
|---|---|
| ``drop:P`` | each byte the servos send is lost with probability P |
| ``corrupt:P`` | each byte the servos send has random bits flipped with probability P |
| ``silent:ID@T`` | servo ID stops answering from T seconds on |
| ``reboot:ID@T`` | servo ID browns out and restarts at T: its EEPROM kept, its RAM at power-up values (torque off, on
  Protocol 1.0 torque control mode off) |
| ``error:ID:BIT@T`` | servo ID latches error BIT (``overload``, ``overheating``, ...) at T; overload and overheating
  (the factory shutdown mask) set its torque limit to 0; on Protocol 2.0 servos BIT is a Hardware Error Status bit
  (``overload``, ``overheating``, ``electrical_shock``, ``input_voltage``, ``motor_encoder``), set with the alert
  bit of every status packet, and one of the Shutdown mask (factory: overheating, electrical shock, overload)
  turns torque off |
| ``close@T`` | the bus port (pty and TCP) closes at T: the client sees the port vanish |
| ``imu-loss:P`` | each IMU frame is lost with probability P |
| ``camera-close@T`` | the camera's server closes its streams at T and refuses new connections (a camera that dies) |
| ``camera-freeze@T`` | the camera keeps its connections open but sends no frame from T on (a hung camera) |
| ``camera-cover@T`` | from T on the camera's frames are dark (the lens covered): frames without marks |
| ``mocap-stop@T`` | the motion-capture stream sends no frame from T on (Motive stopped, the network gone) |
| ``mocap-lost@T`` | from T on the motion-capture frames report the base's body untracked (its markers hidden) |

T is in seconds of emulated time since start.
"""

from dataclasses import dataclass

from models.control_table import ERROR_BITS
from models.control_table2 import HARDWARE_ERROR_BITS
from models.errors import IdseError

BITS = tuple(dict.fromkeys((*ERROR_BITS, *HARDWARE_ERROR_BITS.values())))
"""Error bits of either protocol: Protocol 1.0 status error bits, Protocol 2.0 hardware error bits."""
FAULT_HELP = ("drop:P, corrupt:P (fraction of bytes), silent:ID@T, reboot:ID@T, error:ID:BIT@T (BIT one of "
              + ", ".join(BITS) + "), close@T, imu-loss:P (fraction of frames), camera-close@T, "
              "camera-freeze@T, camera-cover@T, mocap-stop@T, mocap-lost@T; T in s")
CAMERA_FAULTS = ("camera-close", "camera-freeze", "camera-cover")
"""Faults of the emulated camera (``emulator.camera_server``); the bus and IMU ignore them."""
MOCAP_FAULTS = ("mocap-stop", "mocap-lost")
"""Faults of the emulated motion capture (``emulator.mocap_server``)."""


@dataclass(frozen=True)
class Fault:
    """One parsed fault: ``kind`` and its arguments (``probability``, ``servo_id``, ``bit``, ``at_s``)."""

    kind: str
    probability: float = 0.0
    servo_id: int = 0
    bit: str = ""
    at_s: float = 0.0


def _number(text: str, spec: str, what: str, cast=float):
    try:
        value = cast(text)
    except ValueError:
        raise IdseError(f"--fault {spec}: {what} must be a number, got '{text}'") from None
    if value < 0:
        raise IdseError(f"--fault {spec}: {what} must be zero or positive, got {text}")
    return value


def parse_fault(spec: str) -> Fault:
    """One fault spec (see the module table); a bad spec is a one-line IdseError."""
    kind, _, rest = spec.partition(":")
    at = 0.0
    if "@" in spec:
        head, _, when = spec.rpartition("@")
        at = _number(when, spec, "the time T")
        kind, _, rest = head.partition(":")
    if kind in ("drop", "corrupt", "imu-loss"):
        p = _number(rest, spec, "the fraction P")
        if p > 1:
            raise IdseError(f"--fault {spec}: the fraction P must lie in 0..1, got {rest}")
        return Fault(kind, probability=p)
    if kind in ("silent", "reboot"):
        return Fault(kind, servo_id=_number(rest, spec, "the servo ID", int), at_s=at)
    if kind == "error":
        sid, _, bit = rest.partition(":")
        if bit not in BITS:
            raise IdseError(f"--fault {spec}: unknown error bit '{bit}' (known: {', '.join(BITS)})")
        return Fault(kind, servo_id=_number(sid, spec, "the servo ID", int), bit=bit, at_s=at)
    if kind in ("close", *CAMERA_FAULTS, *MOCAP_FAULTS) and not rest:
        return Fault(kind, at_s=at)
    raise IdseError(f"--fault {spec}: unknown fault (known: {FAULT_HELP})")


def parse_faults(specs) -> list[Fault]:
    return [f if isinstance(f, Fault) else parse_fault(f) for f in specs]
