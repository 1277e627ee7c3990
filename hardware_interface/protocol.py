"""Dynamixel Protocol 1.0 packets: encode, decode, a streaming parser that resynchronizes, wire time.

Layout (ROBOTIS e-manual, "Protocol 1.0"): instruction ``FF FF ID LEN INST P1..Pn CHK`` and status
``FF FF ID LEN ERR P1..Pn CHK`` with LEN = n + 2 and CHK = ~(ID + LEN + INST/ERR + sum(P)) & 0xFF. ID 254 is
the broadcast ID (no status packet). The bus client sends through dynamixel-sdk; this module is what the
emulator parses with, what the tests check the bytes against, and what the benchmark sizes the wire with.
"""

from dataclasses import dataclass

PING = 0x01
READ = 0x02
WRITE = 0x03
REG_WRITE = 0x04
ACTION = 0x05
RESET = 0x06
SYNC_WRITE = 0x83
BULK_READ = 0x92
INSTRUCTIONS: dict[int, str] = {PING: "PING", READ: "READ", WRITE: "WRITE", REG_WRITE: "REG_WRITE",
                                ACTION: "ACTION", RESET: "RESET", SYNC_WRITE: "SYNC_WRITE", BULK_READ: "BULK_READ"}
BROADCAST_ID = 0xFE
MAX_ID = 0xFD
"""Largest ID a servo can have (253)."""
HEADER = b"\xff\xff"
OVERHEAD = 6
"""Bytes of a packet besides its parameters: 2 header, ID, LEN, INST/ERR, CHK."""
BITS_PER_BYTE = 10
"""UART frame of one byte: start bit, 8 data bits, stop bit (8N1)."""


def checksum(body: bytes) -> int:
    """Protocol 1.0 checksum of ID, LEN, INST/ERR and the parameters."""
    return ~sum(body) & 0xFF


def encode(packet_id: int, code: int, params: bytes = b"") -> bytes:
    """One packet: ``code`` is the instruction (instruction packet) or the error byte (status packet)."""
    if not 0 <= packet_id <= 0xFE:
        raise ValueError(f"packet id must lie in 0..254, got {packet_id}")
    params = bytes(params)
    if len(params) > 253:
        raise ValueError(f"at most 253 parameter bytes, got {len(params)}")
    body = bytes((packet_id, len(params) + 2, code & 0xFF)) + params
    return HEADER + body + bytes((checksum(body),))


def instruction(packet_id: int, inst: int, params: bytes = b"") -> bytes:
    """An instruction packet."""
    return encode(packet_id, inst, params)


def status(packet_id: int, error: int = 0, params: bytes = b"") -> bytes:
    """A status packet (error byte 0..0x7F)."""
    return encode(packet_id, error & 0x7F, params)


def read_packet(packet_id: int, address: int, length: int) -> bytes:
    return instruction(packet_id, READ, bytes((address, length)))


def write_packet(packet_id: int, address: int, data: bytes) -> bytes:
    return instruction(packet_id, WRITE, bytes((address,)) + bytes(data))


def sync_write_packet(address: int, size: int, data: dict[int, bytes]) -> bytes:
    """SYNC_WRITE of ``size`` bytes at ``address`` to each ID of ``data`` (broadcast, no reply)."""
    params = bytearray((address, size))
    for servo_id, raw in data.items():
        if len(raw) != size:
            raise ValueError(f"sync write: {size} bytes per servo, got {len(raw)} for ID {servo_id}")
        params += bytes((servo_id,)) + bytes(raw)
    return instruction(BROADCAST_ID, SYNC_WRITE, bytes(params))


def bulk_read_packet(blocks: list[tuple[int, int, int]]) -> bytes:
    """BULK_READ of (id, address, length) blocks: parameters 0x00 then (length, id, address) per block."""
    params = bytearray((0x00,))
    for servo_id, address, length in blocks:
        params += bytes((length, servo_id, address))
    return instruction(BROADCAST_ID, BULK_READ, bytes(params))


def le_bytes(value: int, size: int) -> bytes:
    """``value`` as ``size`` little-endian bytes (the control table's byte order)."""
    return int(value).to_bytes(size, "little")


def wire_time_s(n_bytes: int, baud: float) -> float:
    """Seconds ``n_bytes`` take on a UART at ``baud`` (10 bits a byte)."""
    return n_bytes * BITS_PER_BYTE / float(baud)


def status_length(n_params: int) -> int:
    """Bytes of a status packet with ``n_params`` parameter bytes."""
    return OVERHEAD + n_params


@dataclass(frozen=True)
class Packet:
    """A decoded packet: ``code`` is the instruction or the error byte; ``raw`` the bytes it came from."""

    id: int
    code: int
    params: bytes
    raw: bytes

    @property
    def error(self) -> int:
        return self.code


class PacketParser:
    """Streaming Protocol 1.0 parser: feed bytes as they arrive, get the complete valid packets back.

    ``kind`` "status" (error byte must be 0..0x7F) or "instruction" (a known instruction code). After garbage,
    a bad checksum or an impossible header (ID above 254, LEN below 2 or above ``max_length``) it drops one byte
    and searches for the next ``FF FF``, so it resynchronizes on the next valid packet. Counters: ``discarded``
    (bytes skipped), ``bad_checksum`` (candidate packets whose checksum failed).
    """

    def __init__(self, kind: str = "status", max_length: int = 255) -> None:
        if kind not in ("status", "instruction"):
            raise ValueError(f"kind must be 'status' or 'instruction', got '{kind}'")
        self.kind = kind
        self.max_length = max_length
        self.buffer = bytearray()
        self.discarded = 0
        self.bad_checksum = 0

    def reset(self) -> None:
        """Forget buffered bytes (e.g. after a timeout)."""
        self.discarded += len(self.buffer)
        self.buffer.clear()

    def _plausible(self, packet_id: int, length: int, code: int) -> bool:
        if packet_id > BROADCAST_ID or length < 2 or length > self.max_length:
            return False
        if self.kind == "status":
            return code <= 0x7F and packet_id <= MAX_ID
        return code in INSTRUCTIONS

    def feed(self, data: bytes) -> list[Packet]:
        """Append ``data``; return every complete valid packet now in the buffer, in order."""
        buf = self.buffer
        buf += data
        out: list[Packet] = []
        while True:
            start = buf.find(HEADER)
            if start < 0:
                keep = 1 if buf[-1:] == b"\xff" else 0  # a header may straddle two reads
                self.discarded += len(buf) - keep
                del buf[:len(buf) - keep]
                return out
            if start:
                self.discarded += start
                del buf[:start]
            if len(buf) < 5:
                return out
            packet_id, length, code = buf[2], buf[3], buf[4]
            if not self._plausible(packet_id, length, code):
                self.discarded += 1
                del buf[:1]
                continue
            total = length + 4
            if len(buf) < total:
                return out
            if buf[total - 1] != checksum(buf[2:total - 1]):
                self.bad_checksum += 1
                self.discarded += 1
                del buf[:1]
                continue
            raw = bytes(buf[:total])
            out.append(Packet(packet_id, code, raw[5:total - 1], raw))
            del buf[:total]
