"""The base tracker for the hardware side: a frame source read on its own thread, each frame through the pipeline,
the newest base estimate kept for a station to poll without blocking (no Drake import).

``tracker = BaseMarkTracker(source, calibration, marks, config=None)`` then ``tracker.start()``;
``tracker.latest()`` returns ``{"base.mark_position": [x, y], "base.yaw_measured": [yaw], "t": t_s,
"frames": n}`` (SI; station port names) from the newest frame in which the first mark was found, or None before
that. The yaw is unwrapped from frame to frame and held while the second mark is hidden. ``close()`` stops the
thread and closes the source; a source that fails (device unplugged) ends the thread and ``error`` says why.
``marks``: ``pipeline.MarkSpec`` list, e.g. ``mark_specs(systems.camera.base_mark_offsets(params))``.
"""

import threading

import numpy as np

from hardware_interface.vision.pipeline import (
    BlobConfig,
    MarkSpec,
    find_blobs,
    identify_base_marks,
    mark_specs,
    wrap_angle,
)

__all__ = ["BaseMarkTracker", "mark_specs"]


class BaseMarkTracker:
    """Frames -> the newest base estimate (see the module docstring)."""

    def __init__(self, source, calibration, marks: list[MarkSpec], config: BlobConfig | None = None) -> None:
        self.source, self.calibration, self.marks = source, calibration, list(marks)
        self.config = config or BlobConfig()
        self.error: str | None = None
        self.frames = 0
        self._lock = threading.Lock()
        self._latest: dict | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._mark: np.ndarray | None = None
        self._yaw, self._yaw_known = 0.0, False

    def process(self, t: float, frame) -> dict | None:
        """One frame into the estimate (also what the thread calls); returns the new estimate or None."""
        blobs = find_blobs(frame, self.config)
        mark, yaw = identify_base_marks(blobs, self.calibration, self.marks, self._mark,
                                        self._yaw if self._yaw_known else None)
        self.frames += 1
        if mark is None:
            return None
        self._mark = np.asarray(mark, float)
        if yaw is not None:
            self._yaw += wrap_angle(yaw - self._yaw)
            self._yaw_known = True
        estimate = {"base.mark_position": [float(v) for v in self._mark], "base.yaw_measured": [self._yaw],
                    "t": float(t), "frames": self.frames, "yaw_fresh": yaw is not None}
        with self._lock:
            self._latest = estimate
        return estimate

    def latest(self) -> dict | None:
        """The newest estimate, or None before the first mark was seen (never blocks on the camera)."""
        with self._lock:
            return None if self._latest is None else dict(self._latest)

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                item = self.source.read()
                if item is None:
                    break
                self.process(item[0], item[1])
        except Exception as e:  # noqa: BLE001 - a failed camera must end the thread, not the control loop
            self.error = f"{type(e).__name__}: {e}"

    def start(self) -> "BaseMarkTracker":
        self._thread = threading.Thread(target=self._run, name="base-mark-tracker", daemon=True)
        self._thread.start()
        return self

    def join(self, timeout_s: float | None = None) -> None:
        """Wait for the source to end (a recording) or ``timeout_s``."""
        if self._thread is not None:
            self._thread.join(timeout_s)

    def close(self) -> None:
        self._stop.set()
        self.join(5.0)
        self.source.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()
