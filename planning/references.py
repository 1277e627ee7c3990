"""Reference paths in the world frame with a smooth timing law: lines, horizontal circles, waypoint polylines."""

import math
from dataclasses import dataclass

import numpy as np

from models.errors import IdseError
from planning.spec import PATH_KINDS, TIMINGS, PathSpec

MIN_LENGTH = 1e-4
"""m; a path shorter than this is rejected as zero-length."""


def timing_law(tau: np.ndarray | float, kind: str = "quintic") -> tuple[np.ndarray, np.ndarray]:
    """Normalised progress s(tau) and ds/dtau for tau in [0, 1] (clamped): minimum jerk or cubic."""
    tau = min(max(tau, 0.0), 1.0) if isinstance(tau, float) else np.clip(tau, 0.0, 1.0)
    if kind == "quintic":
        return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2), 30.0 * tau**2 * (1.0 - tau) ** 2
    return tau**2 * (3.0 - 2.0 * tau), 6.0 * tau * (1.0 - tau)


@dataclass
class _Segment:
    t0: float
    duration: float
    start: np.ndarray
    end: np.ndarray
    center: np.ndarray | None = None
    radius: float = 0.0
    phase: float = 0.0
    sweep: float = 0.0


class PathReference:
    """Position and velocity of a reference point along a path, each segment timed by the timing law."""

    def __init__(self, segments: list[_Segment], timing: str) -> None:
        self.segments = segments
        self.timing = timing
        self.duration = segments[-1].t0 + segments[-1].duration
        self.start = segments[0].start.copy()
        self.end = segments[-1].end.copy()

    def _segment(self, t: float) -> _Segment:
        for seg in self.segments:
            if t <= seg.t0 + seg.duration:
                return seg
        return self.segments[-1]

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) at time t; constant before 0 and after the end."""
        seg = self._segment(t)
        s, ds = timing_law((t - seg.t0) / seg.duration, self.timing)
        sd = ds / seg.duration if 0.0 <= t - seg.t0 <= seg.duration else 0.0
        if seg.center is None:
            d = seg.end - seg.start
            return seg.start + d * s, d * sd
        phi = seg.phase + seg.sweep * s
        c, sn = math.cos(phi), math.sin(phi)
        p = np.array([seg.center[0] + seg.radius * c, seg.center[1] + seg.radius * sn, seg.start[2]])
        w = seg.radius * seg.sweep * sd
        return p, np.array([-w * sn, w * c, 0.0])

    def positions(self, ts: np.ndarray) -> np.ndarray:
        """(N, 3) positions at the times ``ts`` (vectorised over each segment)."""
        ts = np.asarray(ts, dtype=float)
        out = np.empty((ts.size, 3))
        done = np.zeros(ts.size, dtype=bool)
        for i, seg in enumerate(self.segments):
            last = i == len(self.segments) - 1
            sel = ~done & ((ts <= seg.t0 + seg.duration) | last)
            done |= sel
            s, _ = timing_law((ts[sel] - seg.t0) / seg.duration, self.timing)
            if seg.center is None:
                out[sel] = seg.start + np.outer(s, seg.end - seg.start)
            else:
                phi = seg.phase + seg.sweep * s
                out[sel] = np.column_stack([seg.center[0] + seg.radius * np.cos(phi),
                                            seg.center[1] + seg.radius * np.sin(phi),
                                            np.full(phi.size, seg.start[2])])
        return out

    def length(self) -> float:
        """Geometric path length in m."""
        total = 0.0
        for seg in self.segments:
            total += abs(seg.radius * seg.sweep) if seg.center is not None else float(np.linalg.norm(seg.end
                                                                                                      - seg.start))
        return total


def _point(values: list[float], z: float, where: str) -> np.ndarray:
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise IdseError(f"{where}: expected finite [x, y] or [x, y, z], got {values!r}")
    return np.array([values[0], values[1], values[2] if len(values) == 3 else z], dtype=float)


def path_reference(path: PathSpec, start: np.ndarray, duration: float, timing: str,
                   where: str = "trajectory.path") -> PathReference:
    """Build the reference of ``path`` starting at the point ``start`` and lasting ``duration`` seconds."""
    if path.kind not in PATH_KINDS:
        raise IdseError(f"{where}.kind: unknown path kind '{path.kind}' (known: {', '.join(PATH_KINDS)})")
    if timing not in TIMINGS:
        raise IdseError(f"trajectory.timing: unknown timing law '{timing}' (known: {', '.join(TIMINGS)})")
    if not (math.isfinite(duration) and duration > 0):
        raise IdseError(f"trajectory.duration_s: must be a positive number of seconds, got {duration!r}")
    start = np.asarray(start, dtype=float)
    if path.kind == "line":
        if path.end:
            end = _point(path.end, start[2], f"{where}.end")
            if np.linalg.norm(end - start) < MIN_LENGTH:
                raise IdseError(f"{where}.end: the line has zero length (end equals the end-effector start)")
        else:
            d = _point(path.direction, 0.0, f"{where}.direction")
            norm = float(np.linalg.norm(d))
            if norm < 1e-12:
                raise IdseError(f"{where}.direction: must be a non-zero vector, got {path.direction!r}")
            if not (math.isfinite(path.length) and path.length >= MIN_LENGTH):
                raise IdseError(f"{where}.length: must be a positive length in m, got {path.length!r}")
            end = start + d / norm * path.length
        return PathReference([_Segment(0.0, duration, start, end)], timing)
    if path.kind == "circle":
        if len(path.center) != 2:
            raise IdseError(f"{where}.center: a circle needs a centre [x, y], got {path.center!r}")
        center = np.array(path.center, dtype=float)
        radius = float(np.hypot(*(start[:2] - center)))
        if radius < MIN_LENGTH:
            raise IdseError(f"{where}.center: the centre is at the end-effector start (zero radius)")
        if not (math.isfinite(path.sweep) and abs(path.sweep * radius) >= MIN_LENGTH):
            raise IdseError(f"{where}.sweep: must be a non-zero angle in rad, got {path.sweep!r}")
        phase = math.atan2(start[1] - center[1], start[0] - center[0])
        phi = phase + path.sweep
        end = np.array([center[0] + radius * math.cos(phi), center[1] + radius * math.sin(phi), start[2]])
        return PathReference([_Segment(0.0, duration, start, end, center, radius, phase, path.sweep)], timing)
    if not path.waypoints:
        raise IdseError(f"{where}.waypoints: a waypoint path needs at least one point")
    points = [start] + [_point(w, start[2], f"{where}.waypoints[{i}]") for i, w in enumerate(path.waypoints)]
    lengths = [float(np.linalg.norm(b - a)) for a, b in zip(points, points[1:])]
    for i, seg_len in enumerate(lengths):
        if seg_len < MIN_LENGTH:
            raise IdseError(f"{where}.waypoints[{i}]: zero-length segment (repeats the previous point)")
    total = sum(lengths)
    segments, t0 = [], 0.0
    for a, b, seg_len in zip(points, points[1:], lengths):
        seg_t = duration * seg_len / total
        segments.append(_Segment(t0, seg_t, a, b))
        t0 += seg_t
    return PathReference(segments, timing)


class BaseReference:
    """Base pose reference [x, y, yaw]: a straight displacement and a rotation with the path's timing law."""

    def __init__(self, start: np.ndarray, displacement: np.ndarray, rotation: float, duration: float,
                 timing: str) -> None:
        self.start = np.asarray(start, dtype=float)
        self.delta = np.array([displacement[0], displacement[1], rotation], dtype=float)
        self.duration = duration
        self.timing = timing

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(pose, velocity) at time t."""
        s, ds = timing_law(t / self.duration, self.timing)
        sd = ds / self.duration if 0.0 <= t <= self.duration else 0.0
        return self.start + self.delta * s, self.delta * sd
