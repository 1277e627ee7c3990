"""The heap frozen while the arm is energized and while an emulator runs (``hardware_interface.realtime``): the
collector's passes skip what was alive before, nothing is leaked after, and overlapping users keep it frozen until
the last one leaves. Checked on a real session over a real pty, with objects the collector can only free once
thawed (a reference cycle, seen through a weak reference)."""

import gc
import weakref

from hardware_interface.dynamixel_bus import DynamixelBus
from hardware_interface.session import ArmSession
from tests.emulator_fixtures import emulator_factory  # noqa: F401 - a fixture


class _Node:
    pass


def _cyclic_garbage() -> weakref.ref:
    """A reference cycle nobody holds: only the cyclic collector frees it."""
    node = _Node()
    node.me = node
    return weakref.ref(node)


def test_the_heap_stays_frozen_from_the_emulators_start_through_a_session_until_the_emulator_stops(
        emulator_factory):  # noqa: F811
    enabled = gc.isenabled()
    gc.disable()  # no automatic pass may free the garbage before it is frozen
    try:
        gc.collect()
        assert gc.get_freeze_count() == 0
        before_emulator = _cyclic_garbage()
        emu = emulator_factory()
        assert gc.get_freeze_count() > 0
        with DynamixelBus(emu.ports.bus, timeout_s=0.2) as bus:
            before_session = _cyclic_garbage()
            with ArmSession(bus, [1, 3]):
                gc.collect()
                assert before_emulator() is not None and before_session() is not None  # frozen: not scanned
                during = _cyclic_garbage()
                gc.collect()
                assert during() is None  # the session's own garbage is collected as usual
            gc.collect()
            assert before_session() is not None and gc.get_freeze_count() > 0  # the emulator still runs
        emu.stop()
        assert gc.get_freeze_count() == 0
        gc.collect()
        assert before_emulator() is None and before_session() is None  # thawed: nothing leaked
    finally:
        if enabled:
            gc.enable()
