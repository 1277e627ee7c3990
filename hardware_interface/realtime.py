"""What a real-time loop in CPython needs from the interpreter: no full garbage-collector pass over the whole heap.

CPython's cyclic collector, when its oldest generation fills, scans every tracked object of the process. With
pydrake and the run's diagrams loaded that pass takes about 40 ms on this kind of machine: eight periods of a 5 ms
bus loop, which the overrun guard stops (``hardware.max_overrun_periods``) and which a BULK_READ in flight sees as a
40 ms read. ``frozen_heap`` moves the objects alive when it is entered into the collector's permanent generation
(``gc.freeze``, Python docs "gc"), which no pass scans: the loop's collections then see only what the loop made
(well under a millisecond). Nothing is leaked: on leaving, the objects go back to the oldest generation
(``gc.unfreeze``) and are collected as usual.

Entered by ``ArmSession`` (the energized part of a hardware run) and by the emulator while it runs (virtual
hardware keeps its reply timing), so both sides of a bench or test are covered; nested or overlapping uses keep the
heap frozen until the last one leaves.
"""

import contextlib
import gc
import threading

_DEPTH = [0]
_LOCK = threading.Lock()


def freeze() -> None:
    """Enter: freeze what is alive now (again, if already frozen: what was made since is frozen too)."""
    with _LOCK:
        _DEPTH[0] += 1
        gc.freeze()


def thaw() -> None:
    """Leave: the last one out returns the frozen objects to the collector."""
    with _LOCK:
        _DEPTH[0] = max(0, _DEPTH[0] - 1)
        if _DEPTH[0] == 0:
            gc.unfreeze()


@contextlib.contextmanager
def frozen_heap():
    """``freeze`` for the block, ``thaw`` after it however it ends."""
    freeze()
    try:
        yield
    finally:
        thaw()
