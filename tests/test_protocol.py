"""Protocol 1.0 packets: the e-manual's example bytes, and the streaming parser fuzzed with hypothesis.

Fuzzing counts (default suite): 4000 random streams + 3000 packet streams with FF-free garbage + 3000 streams of
garbage then packets = 10,000 examples of this project's parser (the emulator's), ``-m slow`` 10x as many; and
2000 + 2000 examples of dynamixel-sdk's receive loop, the status parser the bus client runs.
"""

import pytest
from dynamixel_sdk import COMM_SUCCESS, PacketHandler
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hardware_interface import protocol as P


def test_packets_match_the_e_manual_examples():
    assert P.instruction(1, P.PING) == bytes.fromhex("ffff010201fb")
    assert P.read_packet(1, 0x2B, 1) == bytes.fromhex("ffff0104022b01cc")  # read the temperature of ID 1
    assert P.status(1, 0, b"\x20") == bytes.fromhex("ffff01030020db")  # ... it is 32 deg C
    data = {0: "10005001", 1: "20026003", 2: "30007001", 3: "20028003"}
    sync = P.sync_write_packet(0x1E, 4, {k: bytes.fromhex(v) for k, v in data.items()})
    assert sync == bytes.fromhex("fffffe18831e04001000500101200260030230007001032002800312")


def test_bulk_read_lists_length_id_address_per_block():
    pkt = P.bulk_read_packet([(1, 36, 2), (2, 30, 4)])
    assert pkt[:5] == bytes((0xFF, 0xFF, 0xFE, 9, 0x92)) and pkt[5:-1] == bytes((0, 2, 1, 36, 4, 2, 30))
    assert pkt[-1] == ~sum(pkt[2:-1]) & 0xFF


def test_wire_time_is_ten_bits_a_byte():
    assert P.wire_time_s(100, 1_000_000) == pytest.approx(1e-3)
    assert P.wire_time_s(6, 57600) == pytest.approx(60 / 57600)


def test_parser_resynchronizes_after_garbage_and_a_corrupted_packet():
    good = [P.status(3, 0, b"\x01\x02"), P.status(4, 0x20, b"")]
    bad = bytearray(P.status(5, 0, b"\x07"))
    bad[-1] ^= 0xFF
    parser = P.PacketParser()
    out = parser.feed(b"\x00\xff\x13" + bytes(bad) + good[0] + b"\xff" + good[1])
    assert [p.raw for p in out] == good and out[1].error == 0x20 and parser.bad_checksum == 1


def _packet_bodies(max_params: int = 8):
    return st.tuples(st.integers(0, 253), st.integers(0, 0x7F), st.binary(max_size=max_params))


def _ff_free(packet: bytes) -> bool:
    return 0xFF not in packet[2:]


def _feed_in_chunks(parser, stream: bytes, cuts: list[int]):
    out, last = [], 0
    for cut in sorted(c % (len(stream) + 1) for c in cuts) + [len(stream)]:
        out += parser.feed(stream[last:cut])
        last = cut
    return out


def _check_random_stream(stream: bytes, cuts: list[int]) -> None:
    """Never crashes, and every packet it yields is a valid packet present in the stream."""
    for packet in _feed_in_chunks(P.PacketParser(), stream, cuts):
        assert packet.raw in stream
        assert packet.raw == P.status(packet.id, packet.error, packet.params)


def _check_clean_stream(bodies, garbage: list[bytes], cuts: list[int]) -> None:
    """Packets separated by garbage without 0xFF come out exactly, in order, however the stream is cut."""
    packets = [p for p in (P.status(*b) for b in bodies) if _ff_free(p)]
    stream = b"".join(g.replace(b"\xff", b"") + p for g, p in zip(garbage, packets))
    got = _feed_in_chunks(P.PacketParser(), stream, cuts)
    assert [p.raw for p in got] == packets[:len(garbage)]


def _check_resync(garbage: bytes, bodies) -> None:
    """After any garbage, every packet starting beyond the longest packet a false header could claim is found."""
    packets = [p for p in (P.status(*b) for b in bodies) if _ff_free(p)]
    stream = garbage + b"".join(packets)
    got = [p.raw for p in P.PacketParser().feed(stream)]
    offset, horizon = len(garbage), len(garbage) + 259
    for p in packets:
        if offset >= horizon:
            assert p in got
        offset += len(p)


_RANDOM = dict(stream=st.binary(max_size=200), cuts=st.lists(st.integers(0, 400), max_size=4))
_CLEAN = dict(bodies=st.lists(_packet_bodies(), min_size=1, max_size=6),
              garbage=st.lists(st.binary(max_size=12), min_size=6, max_size=6),
              cuts=st.lists(st.integers(0, 400), max_size=4))
_RESYNC = dict(garbage=st.binary(max_size=60), bodies=st.lists(_packet_bodies(60), min_size=1, max_size=12))
_FAST = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)


@settings(max_examples=4000, **_FAST)
@given(**_RANDOM)
def test_fuzz_random_bytes_never_yield_a_packet_that_was_not_sent(stream, cuts):
    _check_random_stream(stream, cuts)


@settings(max_examples=3000, **_FAST)
@given(**_CLEAN)
def test_fuzz_packets_between_garbage_come_out_exactly(bodies, garbage, cuts):
    _check_clean_stream(bodies, garbage, cuts)


@settings(max_examples=3000, **_FAST)
@given(**_RESYNC)
def test_fuzz_parser_resynchronizes_on_the_packets_after_garbage(garbage, bodies):
    _check_resync(garbage, bodies)


@pytest.mark.slow
@settings(max_examples=40000, **_FAST)
@given(**_RANDOM)
def test_fuzz_slow_random_bytes(stream, cuts):
    _check_random_stream(stream, cuts)


@pytest.mark.slow
@settings(max_examples=30000, **_FAST)
@given(**_CLEAN)
def test_fuzz_slow_packets_between_garbage(bodies, garbage, cuts):
    _check_clean_stream(bodies, garbage, cuts)


@pytest.mark.slow
@settings(max_examples=30000, **_FAST)
@given(**_RESYNC)
def test_fuzz_slow_resynchronization(garbage, bodies):
    _check_resync(garbage, bodies)


class _BytesPort:
    """Feeds dynamixel-sdk's receive loop from a byte string: it reads only through ``readPort`` and asks
    ``isPacketTimeout``, which here means 'the bytes are used up'."""

    def __init__(self, data: bytes) -> None:
        self.data, self.is_using = bytearray(data), True

    def readPort(self, n):  # noqa: N802 - the SDK's name
        out = bytes(self.data[:n])
        del self.data[:n]
        return list(out)

    def isPacketTimeout(self):  # noqa: N802 - the SDK's name
        return not self.data


@settings(max_examples=2000, **_FAST)
@given(stream=st.binary(max_size=80))
def test_fuzz_the_clients_sdk_parser_never_yields_a_packet_that_was_not_sent(stream):
    packet, result = PacketHandler(1.0).rxPacket(_BytesPort(stream))
    if result == COMM_SUCCESS:
        assert bytes(packet) in stream and P.PacketParser().feed(bytes(packet))


@settings(max_examples=2000, **_FAST)
@given(garbage=st.binary(max_size=20), body=_packet_bodies())
def test_fuzz_the_clients_sdk_parser_finds_the_packet_after_ff_free_garbage(garbage, body):
    packet = P.status(*body)
    got, result = PacketHandler(1.0).rxPacket(_BytesPort(garbage.replace(b"\xff", b"") + packet))
    assert result == COMM_SUCCESS and bytes(got) == packet
