"""Progress of long simulations: advance a Drake Simulator in chunks and keep one status line up to date.

The line (percent, simulated time, realtime factor) is shown on a terminal at once, and on any other stream
only once the run has taken longer than ``min_wall_s``, so short runs and test logs stay quiet.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from pydrake.systems.analysis import Simulator


def progress_line(fraction: float, sim_time: float, end_time: float, realtime_factor: float) -> str:
    """One status line, e.g. ``simulating  42% t = 4.20 / 10.00 s  realtime x3.1``."""
    return (
        f"simulating {100.0 * fraction:3.0f}% t = {sim_time:.2f} / {end_time:.2f} s  "
        f"realtime x{realtime_factor:.3g}"
    )


def _isatty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def simulate_with_progress(
    simulator: Simulator,
    end_time: float,
    stream: TextIO | None = None,
    min_wall_s: float = 2.0,
    chunks: int = 50,
) -> float:
    """``simulator.AdvanceTo(end_time)`` in ``chunks`` steps with a progress line on ``stream``; returns wall seconds.

    ``stream`` defaults to ``sys.stderr``. The line is rewritten in place with a carriage return and ended with
    a newline once the run completes (or is interrupted), so later output starts on a fresh line.
    """
    stream = sys.stderr if stream is None else stream
    tty = _isatty(stream)
    start_time = simulator.get_context().get_time()
    span = end_time - start_time
    wall0 = time.perf_counter()
    shown = False

    def show(fraction: float, final: bool) -> None:
        nonlocal shown
        wall = time.perf_counter() - wall0
        if not (shown or tty or wall > min_wall_s):
            return
        now = simulator.get_context().get_time()
        factor = (now - start_time) / wall if wall > 0 else float("inf")
        stream.write("\r" + progress_line(fraction, now, end_time, factor) + ("\n" if final else ""))
        stream.flush()
        shown = True

    if span <= 0 or chunks <= 1:
        simulator.AdvanceTo(end_time)
        show(1.0, final=True)
        return time.perf_counter() - wall0
    try:
        for k in range(1, chunks + 1):
            target = end_time if k == chunks else start_time + span * k / chunks
            simulator.AdvanceTo(target)
            show(k / chunks, final=k == chunks)
    except BaseException:
        if shown:
            stream.write("\n")
            stream.flush()
        raise
    return time.perf_counter() - wall0
