"""The IMU link: the binary frame the Arduino relay sends over XBee, a streaming parser, and the serial reader.

Frame (24 bytes, little-endian; ``docs/imu_link.md`` and ``hardware_interface/firmware/imu_relay.ino``):

| offset | size | field |
|---|---|---|
| 0 | 2 | sync ``0xA5 0x5A`` |
| 2 | 1 | IMU id (1 base, 2 end effector) |
| 3 | 2 | sequence number, per IMU, wraps at 65536 |
| 5 | 4 | Arduino ``micros()`` at the sample, wraps at 2^32 |
| 9 | 6 | gyro x, y, z, int16 LSB (131 LSB/(deg/s) at +-250 deg/s) |
| 15 | 6 | accel x, y, z, int16 LSB (16384 LSB/g at +-2 g) |
| 21 | 1 | flags: bit 0 a sample at the int16 limit (saturated) |
| 22 | 2 | CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of bytes 2..21 |

XBee transparent mode is a serial cable without message boundaries that loses bytes: the parser searches for the
sync word, checks the CRC, and counts ``corrupted`` (CRC failed), ``dropped`` (sequence numbers skipped) and
``out_of_order`` (a sequence number at or behind the last one) frames.
"""

import struct
from dataclasses import dataclass

import numpy as np

from models.parameters import ImuParameters
from systems import imu as imu_model

SYNC = b"\xa5\x5a"
FRAME_SIZE = 24
_BODY = struct.Struct("<BHI3h3hB")
RAW_LIMIT = int(imu_model.RAW_LIMIT)


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


@dataclass(frozen=True)
class ImuFrame:
    """One decoded IMU sample (raw LSB as the MPU-6000 gives them)."""

    imu_id: int
    seq: int
    t_us: int
    gyro_raw: tuple[int, int, int]
    accel_raw: tuple[int, int, int]
    saturated: bool

    def gyro(self, params: ImuParameters | None = None) -> np.ndarray:
        """Angular rate in rad/s."""
        p = params or ImuParameters()
        return np.asarray(self.gyro_raw, dtype=float) / imu_model.gyro_lsb_per_rad_s(p)

    def accel(self, params: ImuParameters | None = None) -> np.ndarray:
        """Specific force in m/s^2."""
        p = params or ImuParameters()
        return np.asarray(self.accel_raw, dtype=float) / imu_model.accel_lsb_per_m_s2(p)


def encode_frame(imu_id: int, seq: int, t_us: int, gyro_raw, accel_raw, saturated: bool | None = None) -> bytes:
    """The 24-byte frame; raw values are clipped to int16 and ``saturated`` defaults to 'any at the limit'."""
    g = [min(max(int(v), -RAW_LIMIT - 1), RAW_LIMIT) for v in gyro_raw]
    a = [min(max(int(v), -RAW_LIMIT - 1), RAW_LIMIT) for v in accel_raw]
    if saturated is None:
        saturated = any(abs(v) >= RAW_LIMIT for v in g + a)
    body = _BODY.pack(imu_id & 0xFF, seq & 0xFFFF, t_us & 0xFFFFFFFF, *g, *a, 1 if saturated else 0)
    return SYNC + body + crc16(body).to_bytes(2, "little")


def decode_frame(frame: bytes) -> ImuFrame | None:
    """One frame of exactly ``FRAME_SIZE`` bytes, or None if its sync word or CRC is wrong."""
    if len(frame) != FRAME_SIZE or frame[:2] != SYNC:
        return None
    body = frame[2:22]
    if crc16(body) != int.from_bytes(frame[22:24], "little"):
        return None
    imu_id, seq, t_us, gx, gy, gz, ax, ay, az, flags = _BODY.unpack(body)
    return ImuFrame(imu_id, seq, t_us, (gx, gy, gz), (ax, ay, az), bool(flags & 1))


class ImuFrameParser:
    """Streaming frame parser: ``feed(bytes) -> [ImuFrame]``, resynchronizing on the sync word after garbage.

    Counters: ``corrupted`` (a sync word followed by a bad CRC), ``dropped`` (frames missing between two
    sequence numbers of one IMU), ``out_of_order`` (a frame whose sequence number is at or behind the last one
    of its IMU, within half the wrap; it is still returned), ``discarded`` (bytes skipped).
    """

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.last_seq: dict[int, int] = {}
        self.corrupted = 0
        self.dropped = 0
        self.out_of_order = 0
        self.discarded = 0

    def feed(self, data: bytes) -> list[ImuFrame]:
        buf = self.buffer
        buf += data
        frames = []
        while True:
            start = buf.find(SYNC)
            if start < 0:
                keep = 1 if buf[-1:] == SYNC[:1] else 0
                self.discarded += len(buf) - keep
                del buf[:len(buf) - keep]
                return frames
            if start:
                self.discarded += start
                del buf[:start]
            if len(buf) < FRAME_SIZE:
                return frames
            frame = decode_frame(bytes(buf[:FRAME_SIZE]))
            if frame is None:
                self.corrupted += 1
                self.discarded += 1
                del buf[:1]
                continue
            del buf[:FRAME_SIZE]
            self._count(frame)
            frames.append(frame)

    def _count(self, frame: ImuFrame) -> None:
        last = self.last_seq.get(frame.imu_id)
        if last is not None:
            step = (frame.seq - last) & 0xFFFF
            if step == 0 or step >= 0x8000:
                self.out_of_order += 1
                return
            self.dropped += step - 1
        self.last_seq[frame.imu_id] = frame.seq


class ImuLink:
    """The IMU relay's serial port: ``poll()`` returns the frames that arrived (non-blocking), ``close()``.

    ``port`` a device path or pyserial URL; errors opening or reading it are ``PortGone``.
    """

    def __init__(self, port: str, baud: int = 57600, timeout_s: float = 0.0) -> None:
        import serial

        from hardware_interface.errors import PortGone

        self.port_name = port
        self.parser = ImuFrameParser()
        try:
            self.ser = serial.serial_for_url(port, baudrate=baud, timeout=timeout_s)
        except (serial.SerialException, OSError, ValueError) as e:
            raise PortGone(port, f"cannot open ({str(e).splitlines()[0] if str(e) else type(e).__name__})") from None

    def poll(self) -> list[ImuFrame]:
        """The complete frames received since the last call (reads only what is there)."""
        import termios

        import serial

        from hardware_interface.errors import PortGone

        try:
            waiting = self.ser.in_waiting
            data = self.ser.read(waiting) if waiting else b""
        except (serial.SerialException, OSError, termios.error) as e:
            raise PortGone(self.port_name, f"vanished ({e})") from None
        return self.parser.feed(data) if data else []

    def close(self) -> None:
        try:
            self.ser.close()
        except Exception:  # noqa: BLE001 - closing is best effort
            pass

    def __enter__(self) -> "ImuLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
