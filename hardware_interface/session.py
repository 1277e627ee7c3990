"""The arm session: the one owner of energizing and de-energizing the servos, as ros2_control's activate and
deactivate or ROBOTIS's ``start()``/``stop()``.

A hardware run enters two guards, outermost first:

- ``SignalGuard`` (entered before any port opens): every asynchronous signal whose default action would end the
  process (SIGINT, SIGTERM, SIGHUP from a closed terminal, SIGQUIT, ...) becomes ``RunInterrupted``. While nothing
  can be energized it is raised at once, wherever the main thread is; once deferred, it is only recorded, and
  raised at the next *checkpoint*: before a packet goes out on the bus, between simulator steps. So an exception
  from a signal can never land inside a torque-off, and a signal never stops a start-up half way through a packet.
  SIGXFSZ (a file past the process's size limit) is ignored, so such a write fails with an ``OSError`` that the
  session turns into torque off instead of killing the process with the servos on.
- ``ArmSession`` (entered before the first packet that can energize a servo, i.e. before start-up writes
  anything): defers the signals, hooks the guard's checkpoint into the bus client, and on exit, however the block
  ended (an exception of any kind, a signal, or normally), turns torque off on every servo of the bus with the
  checkpoint unhooked: the bus client waits for the line to be idle, broadcasts torque off twice (a broadcast has no
  status packet to confirm it), then writes torque off to each ID with an acknowledgement, reopening the port first
  if it vanished. It records when torque went off and which IDs did not acknowledge; it never swallows the
  exception. Torque-off is idempotent: a guard that trips inside the loop switches torque off itself, and the
  session's exit is the backstop.

What no software can catch (SIGKILL, a power cut of the PC) leaves the servos holding their last goal: their own
angle limits and a switch that cuts servo power are what remain (``docs/hardware_run.md``).
"""

import signal
import threading
import time

from hardware_interface import realtime
from hardware_interface.errors import RunInterrupted

CATCHABLE_TERMINATING = tuple(getattr(signal, name) for name in (
    "SIGHUP", "SIGINT", "SIGQUIT", "SIGTERM", "SIGUSR1", "SIGUSR2", "SIGALRM", "SIGXCPU", "SIGVTALRM", "SIGPROF",
    "SIGIO", "SIGPWR") if hasattr(signal, name))
"""Asynchronous signals whose default action ends the process (signal(7)); SIGKILL and SIGSTOP cannot be caught,
and the synchronous ones (SIGSEGV, SIGBUS, SIGFPE, SIGILL) are faults of the interpreter, not requests to stop."""
IGNORED = tuple(getattr(signal, name) for name in ("SIGXFSZ",) if hasattr(signal, name))
"""Signals ignored while guarded: a write past RLIMIT_FSIZE then fails with EFBIG (an OSError) instead."""


class SignalGuard:
    """See the module docstring. Main thread only (Python runs signal handlers there)."""

    def __init__(self) -> None:
        self.received: str | None = None
        """Name of the first signal received (None: none)."""
        self.deferred = False
        self._raised = False
        self._saved: dict[int, object] = {}

    def __enter__(self) -> "SignalGuard":
        if threading.current_thread() is not threading.main_thread():
            raise RuntimeError("a hardware run's signal guard must be entered in the main thread")
        try:
            for s in (*CATCHABLE_TERMINATING, *IGNORED):
                self._saved[s] = signal.signal(s, signal.SIG_IGN if s in IGNORED else self._handle)
        except BaseException:
            self._restore()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self._restore()

    def _restore(self) -> None:
        for s, handler in self._saved.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        self._saved.clear()

    def _handle(self, signum, frame) -> None:
        if self.received is None:
            self.received = signal.Signals(signum).name
        if not self.deferred and not self._raised:
            self._raised = True
            raise RunInterrupted(self.received)

    def defer(self) -> None:
        """From now on a signal is only recorded, and raised at the next ``checkpoint``."""
        self.deferred = True

    def checkpoint(self) -> None:
        """Raise ``RunInterrupted`` once if a signal was recorded and not raised yet."""
        if self.received is not None and not self._raised:
            self._raised = True
            raise RunInterrupted(self.received)


class ArmSession:
    """Torque off on every ID of ``ids`` when the block ends, however it ends; see the module docstring.

    ``bus`` is the bus client (``hardware_interface.dynamixel_bus.DynamixelBus``: ``checkpoint``,
    ``torque_off_all``); ``signals`` the run's ``SignalGuard`` (None: signals are not handled here, e.g. in a test
    that drives the session from another thread)."""

    def __init__(self, bus, ids, signals: SignalGuard | None = None) -> None:
        self.bus, self.ids, self.signals = bus, list(ids), signals
        self.entered_monotonic: float | None = None
        self.torque_off_monotonic: float | None = None
        """time.monotonic() when the session's torque-off had been sent (acknowledged or not)."""
        self.unacknowledged: list[int] = []
        """IDs whose torque-off write got no acknowledgement."""
        self.closed = False
        self._frozen = False

    def __enter__(self) -> "ArmSession":
        if not self._frozen:  # no full collector pass while energized (hardware_interface.realtime)
            realtime.freeze()
            self._frozen = True
        if self.signals is not None:
            self.signals.defer()
            self.bus.checkpoint = self.signals.checkpoint
        self.entered_monotonic = time.monotonic()
        return self

    def checkpoint(self) -> None:
        """Raise a recorded signal now (a safe point between packets or simulator steps)."""
        if self.signals is not None:
            self.signals.checkpoint()

    def __exit__(self, *exc) -> bool:
        self.bus.checkpoint = None
        try:
            self.unacknowledged = self.bus.torque_off_all(self.ids)
        finally:
            self.torque_off_monotonic = time.monotonic()
            self.closed = True
            if self._frozen:
                self._frozen = False
                realtime.thaw()
        return False
