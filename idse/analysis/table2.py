"""Table 2 of Zhong & Emami: simulation against experiment (or any two runs), quantity by quantity.

Per quantity, y_A is the difference series (A - B, sample by sample on one time base), y_B = 0 with as many
samples, delta the quantity's measurement error, and Eq. 7-8 decides whether |mean difference| > delta at
significance alpha. The deltas come from the instrumentation parameters of the run's scenario, never typed:

- joint angle: one encoder count, 360 deg / ``encoder_counts`` of that joint's servo (0.088 deg for 4096);
- base orientation: the gyro's integrated error over the run, sqrt((N sqrt(T))^2 + (B T^1.5 / sqrt(3))^2) with
  N the rate noise density, B the bias random walk and T the run's duration (angle random walk plus the angle
  of a random-walking bias);
- base x, y: one camera pixel on the table plane (``CameraParameters.pixel_size``);
- end effector x, y: one pixel plus the reach of the arm (sum of link lengths) times the base-orientation and
  the summed encoder errors in radians (the end effector is located from the base pose and the joint angles).
"""

import math
import sys
from dataclasses import asdict, dataclass

import numpy as np

from idse.analysis.ttest import DEFAULT_ALPHA, difference_ttest
from models.errors import IdseError
from models.runlog import RunLog
from models.units import DEG_PER_RAD, rad

MM_PER_M = 1000.0


@dataclass
class Quantity:
    key: str
    label: str
    column: str
    unit: str
    scale: float
    """From SI to the table's unit."""


def quantities(joint_names: list[str]) -> list[Quantity]:
    rows = [Quantity(f"joint_{j}", f"Joint {j.removeprefix('joint')}", f"q_{j}", "deg", DEG_PER_RAD)
            for j in joint_names]
    rows += [Quantity("base_yaw", "Base orientation", "base_yaw", "deg", DEG_PER_RAD),
             Quantity("base_x", "Base X", "base_x", "mm", MM_PER_M),
             Quantity("base_y", "Base Y", "base_y", "mm", MM_PER_M),
             Quantity("ee_x", "End-effector X", "ee_x", "mm", MM_PER_M),
             Quantity("ee_y", "End-effector Y", "ee_y", "mm", MM_PER_M)]
    return rows


def measurement_errors(scenario, params, joint_names: list[str], duration_s: float) -> dict[str, float]:
    """delta of each Table 2 quantity in SI (rad or m), from the scenario's instrumentation and the parameters."""
    from systems.motor import servos_for_joints

    inst = scenario.instrumentation
    servos = servos_for_joints(params, joint_names)
    deltas = {f"joint_{j}": 2.0 * math.pi / s.encoder_counts for j, s in zip(joint_names, servos)}
    imu = inst.imu
    arw = imu.gyro_noise_density_dps * math.sqrt(duration_s)
    bias = imu.gyro_bias_walk_dps * duration_s**1.5 / math.sqrt(3.0)
    deltas["base_yaw"] = rad(math.hypot(arw, bias))
    pixel = inst.camera.pixel_size
    deltas["base_x"] = deltas["base_y"] = pixel
    reach = sum(link.length for link in params.links)
    angle = deltas["base_yaw"] + sum(deltas[f"joint_{j}"] for j in joint_names)
    deltas["ee_x"] = deltas["ee_y"] = pixel + reach * angle
    return deltas


def common_time_base(log_a: RunLog, log_b: RunLog, warn=None) -> tuple[np.ndarray, RunLog, RunLog]:
    """The two logs on one time base: as they are when their times agree, else B resampled (linear) onto A's
    times within their overlap, with a warning; refused when they hardly overlap."""
    ta, tb = log_a.t, log_b.t
    if len(ta) == len(tb) and np.allclose(ta, tb, rtol=0, atol=1e-9):
        return ta, log_a, log_b
    if len(ta) < 2 or len(tb) < 2:
        raise IdseError(f"compare: a log has fewer than 2 samples ({len(ta)} and {len(tb)})")
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    span = max(ta[-1] - ta[0], tb[-1] - tb[0])
    if hi <= lo or (hi - lo) < 0.5 * span:
        raise IdseError(f"compare: the logs hardly overlap in time (A {ta[0]:.3g}..{ta[-1]:.3g} s, B "
                        f"{tb[0]:.3g}..{tb[-1]:.3g} s): refusing to resample")
    keep = (ta >= lo) & (ta <= hi)
    t = ta[keep]
    ra = 1.0 / np.median(np.diff(ta)), 1.0 / np.median(np.diff(tb))
    (warn or _warn)(f"warning: logs differ in length or rate (A {len(ta)} samples at {ra[0]:.4g} Hz, B {len(tb)} at "
                    f"{ra[1]:.4g} Hz): B resampled onto A's times over {lo:.3g}..{hi:.3g} s")
    cols_a = {n: v[keep] for n, v in log_a.columns.items()}
    cols_b = {"t": t}
    for n, v in log_b.columns.items():
        if n != "t":
            cols_b[n] = np.interp(t, tb, v)
    return t, RunLog(cols_a, log_a.joint_names, log_a.metadata), RunLog(cols_b, log_b.joint_names, log_b.metadata)


def _warn(message: str) -> None:
    print(message, file=sys.stderr)


@dataclass
class Table2Row:
    key: str
    label: str
    unit: str
    n: int
    mean: float
    """Mean of the difference series (A - B), in ``unit``."""
    sd: float
    """Standard deviation of the difference series, in ``unit``."""
    delta: float
    pooled_sd: float
    t: float
    t_crit: float
    df: int
    p_value: float
    significant: bool

    def as_dict(self) -> dict:
        return asdict(self)


def table2(a: dict[str, np.ndarray], b: dict[str, np.ndarray], joint_names: list[str], deltas: dict[str, float],
           alpha: float = DEFAULT_ALPHA) -> tuple[list[Table2Row], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Rows for every quantity both series have (columns given as dicts name -> array on one time base), and
    the difference series in table units as (t, A - B). Samples where either series is NaN (not measured) are
    left out."""
    rows, diffs = [], {}
    t = np.asarray(a["t"]) if "t" in a else None
    for q in quantities(joint_names):
        if q.column not in a or q.column not in b:
            continue
        d = (np.asarray(a[q.column]) - np.asarray(b[q.column])) * q.scale
        keep = np.isfinite(d)
        d = d[keep]
        if len(d) < 2:
            continue
        res = difference_ttest(d, deltas[q.key] * q.scale, alpha)
        rows.append(Table2Row(q.key, q.label, q.unit, res.n_a, res.mean_a, res.sd_a, res.delta, res.pooled_sd,
                              res.t, res.t_crit, res.df, res.p_value, res.significant))
        diffs[q.key] = (t[keep] if t is not None else np.arange(len(d), dtype=float), d)
    return rows, diffs


def format_table(rows: list[Table2Row], alpha: float, title: str) -> str:
    lines = [title, f"Eq. 7-8, one-sided at alpha = {alpha:g} ({100 * (1 - alpha):.0f} % confidence); y_A = A - B, "
             "y_B = 0, delta = measurement error",
             f"{'quantity':18s} {'unit':4s} {'mean':>10s} {'sd':>10s} {'delta':>9s} {'t':>10s} {'t_crit':>7s} "
             f"{'n':>6s}  significant"]
    for r in rows:
        lines.append(f"{r.label:18s} {r.unit:4s} {r.mean:10.4g} {r.sd:10.4g} {r.delta:9.4g} {r.t:10.4g} "
                     f"{r.t_crit:7.3f} {r.n:6d}  {'yes' if r.significant else 'no'}")
    return "\n".join(lines)
