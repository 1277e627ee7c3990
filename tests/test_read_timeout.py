"""The bus client's read timeout (``sdk_adapter.UrlPortHandler.setPacketTimeout``) against the byte counts of the
e-manual's Protocol 2.0 packets and the USB adapter's latency timer, on a real pty: what is still to go out on the
half-duplex line, the status bytes, the adapter's timer, then the client's own timeout."""

import os
import threading
import time
import tty

import pytest

from hardware_interface import protocol2 as P
from hardware_interface.dynamixel_bus import DynamixelBus
from hardware_interface.errors import BusTimeout
from hardware_interface.sdk_adapter import Protocol2Handler, SyncRead, UrlPortHandler

MS_PER_BYTE = 10 * 1000 / 1_000_000
"""ms per byte at 1 Mbps: a start bit, 8 data bits and a stop bit."""


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    yield master, os.ttyname(slave)
    for fd in (master, slave):
        os.close(fd)


class FrozenClock:
    """The port handler's ms clock, stopped: the deadline is then exact arithmetic."""

    def __init__(self, ms: float) -> None:
        self.ms = ms

    def __call__(self) -> float:
        return self.ms


def test_sync_read_deadline_counts_the_sync_write_ahead_the_instruction_six_status_packets_and_the_latency_timer(
        pty_pair):
    # e-manual (Protocol 2.0): Sync Write = header 4, ID, LEN 2, INST, address 2, size 2, n x (ID + data), CRC 2;
    # Sync Read = the same 14 bytes around n IDs; each status packet 11 bytes around its data.
    n, size, length = 6, 2, 23
    sync_write, sync_read, status = 14 + n * (1 + size), 14 + n, n * (11 + length)
    assert (sync_write, sync_read, status) == (32, 20, 204)
    master, path = pty_pair
    port = UrlPortHandler(path, 0.002)
    assert port.setBaudRate(1_000_000)
    try:
        port.latency_ms = 1.0
        port.getCurrentTime = FrozenClock(1000.0)
        ph = Protocol2Handler()
        from dynamixel_sdk import GroupSyncWrite

        writer = GroupSyncWrite(port, ph, 102, size)
        for sid in range(1, n + 1):
            writer.addParam(sid, [0, 0])
        writer.txPacket()
        reader = SyncRead(port, ph, 124, length)
        for sid in range(1, n + 1):
            reader.addParam(sid)
        reader.txPacket()
        assert len(_read_all(master, sync_write + sync_read)) == sync_write + sync_read  # the e-manual's layout
        expected = (sync_write + sync_read + status) * MS_PER_BYTE + 1.0 + 2.0
        assert port.packet_timeout == pytest.approx(expected)  # 5.56 ms
        # Later, once the line is idle: only the status bytes, the timer and the client's timeout remain.
        port.getCurrentTime = FrozenClock(1100.0)
        port.is_using = False  # the first Sync Read's answer is not awaited here
        reader.txPacket()
        assert port.packet_timeout == pytest.approx((sync_read + status) * MS_PER_BYTE + 1.0 + 2.0)
    finally:
        port.closePort()


def _read_all(master: int, want: int, timeout_s: float = 1.0) -> bytes:
    """What the client wrote, read until ``want`` bytes came (two writes may reach the pty's master apart) or
    ``timeout_s``, then whatever else is already there."""
    import select

    data, end = b"", time.monotonic() + timeout_s
    while len(data) < want and time.monotonic() < end:
        if select.select([master], [], [], 0.01)[0]:
            data += os.read(master, 4096)
    while select.select([master], [], [], 0.01)[0]:
        data += os.read(master, 4096)
    return data


def _answer_after(master: int, delay_s: float, stop: threading.Event) -> threading.Thread:
    """A servo 1 that answers each READ of 4 bytes ``delay_s`` after the instruction arrives (as a status held in
    the adapter until its latency timer ticks would arrive)."""
    parser = P.PacketParser("instruction")

    def serve():
        while not stop.is_set():
            import select

            if not select.select([master], [], [], 0.01)[0]:
                continue
            for packet in parser.feed(os.read(master, 4096)):
                stop.wait(delay_s)
                if packet.code == P.READ:
                    os.write(master, P.status(1, 0, P.le(2048, 4)))

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return thread


def test_a_status_held_by_a_5_ms_latency_timer_is_received_once_start_up_gave_the_timer_and_not_before(pty_pair):
    master, path = pty_pair
    stop = threading.Event()
    thread = _answer_after(master, 0.0045, stop)  # beyond 2 ms of client timeout, within 5 ms of timer + 2 ms
    try:
        with DynamixelBus(path, 1_000_000, timeout_s=0.002, retries=0, protocol=2) as bus:
            with pytest.raises(BusTimeout):
                bus.read(1, "present_position")  # no allowance for the adapter: taken for a silent servo
            stop.wait(0.01)  # the late answer arrives and is flushed by the next instruction
            bus.set_usb_latency(5)
            assert bus.read(1, "present_position") == 2048
    finally:
        stop.set()
        thread.join(1.0)


def _late_once_sync_read_server(master: int, late_s: float, stop: threading.Event) -> threading.Thread:
    """Six X-series servos answering each Sync Read with Present Position 1000 + the request's number; the first
    request's answers leave ``late_s`` after it (after the client gave up), the others at once."""
    import select

    parser = P.PacketParser("instruction")

    def serve():
        count = 0
        while not stop.is_set():
            if not select.select([master], [], [], 0.005)[0]:
                continue
            for packet in parser.feed(os.read(master, 4096)):
                if packet.code != P.SYNC_READ:
                    continue
                count += 1
                params = bytes(packet.params)
                address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
                block = bytearray(length)
                block[132 - address:136 - address] = P.le(1000 + count, 4)  # Present Position (132)
                if count == 1:
                    stop.wait(late_s)
                os.write(master, b"".join(P.status(sid, 0, bytes(block)) for sid in params[4:]))

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return thread


def test_the_next_read_after_a_timed_out_one_gets_its_own_answers_not_the_late_ones():
    """A read that timed out may still be answered (a loaded PC, a slow adapter): those status packets carry the
    right IDs and lengths, so a read sent while they arrive would take them for its own, a cycle old. The bus
    cycle lets the line fall quiet after a failed read. The first read gives up 5.2 ms in and its answers leave at
    6.5 ms; a client the machine held up past 6.5 ms gets them in time, which tests nothing: that try is run again
    (up to four tries)."""
    from hardware_interface.bus_system import ServoBusSystem, servo_layout
    from hardware_interface.safety import HardwareSettings
    from models.configurations import load_parameters
    from tests.conftest import REPO

    params = load_parameters("case_study", str(REPO / "scenarios" / "params" / "xseries.yaml"))
    layout = servo_layout(params, list(params.joints))
    for _ in range(4):
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        stop = threading.Event()
        thread = _late_once_sync_read_server(master, 0.0065, stop)
        try:
            with DynamixelBus(os.ttyname(slave), 1_000_000, timeout_s=0.002, retries=0, protocol=2) as bus:
                bus.set_usb_latency(1)
                system = ServoBusSystem(bus, layout, "current", 0.005,
                                        HardwareSettings(retries=0, bus_timeout_s=0.002), 120.0)
                try:
                    system._bulk_read(time.monotonic())
                    continue  # answered in time: the client was held up past the late answers
                except BusTimeout:
                    pass
                raw = system._bulk_read(time.monotonic())
                assert {raw[sid]["present_position"] for sid in layout.ids} == {1002}
                return
        finally:
            stop.set()
            thread.join(1.0)
            for fd in (master, slave):
                os.close(fd)
    pytest.fail("the first read was answered in time in all four tries: the machine is too loaded to time it out")
