"""Run logs of a simulation or experiment as CSV and MATLAB files, and their summary metrics.

A run fills a :class:`models.runlog.RunLog` (re-exported here); this module writes it for spreadsheets (CSV) and
MATLAB labs (.mat), reads it back, and reduces it to the numbers the paper reports in section 5.
"""

from __future__ import annotations

import io
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io

from models.errors import IdseError
from models.fileio import atomic_write_bytes, atomic_write_text
from models.runlog import RunLog
from models.units import DEG_PER_RAD

CSV_MAGIC = "# idse-run-log "
"""First line of a run-log CSV: this prefix and a JSON object with joint names and metadata."""
MAT_RESERVED = ("column_names", "joint_names", "metadata")
"""Variable names of a .mat run log that are not columns."""


def _header_line(log: RunLog) -> str:
    return CSV_MAGIC + json.dumps({"joint_names": log.joint_names, "metadata": log.metadata}, default=str)


def write_csv(log: RunLog, path: Path, metadata_line: bool = False) -> Path:
    """Write ``log`` as CSV (header row first, one row per sample, exact %.17g) atomically.

    ``metadata_line`` puts a ``# idse-run-log {json}`` comment before the header (joint names and metadata);
    off by default, since spreadsheet and MATLAB ``readtable`` users expect the header on the first line.
    """
    path = Path(path)
    names = list(log.columns)
    for name in names:
        if "," in name or "\n" in name:
            raise IdseError(f"run log: column name '{name}' cannot go into a CSV header")
    data = np.column_stack([log.columns[n] for n in names]) if len(log) else np.zeros((0, len(names)))
    buf = io.StringIO()
    if metadata_line:
        buf.write(_header_line(log) + "\n")
    buf.write(",".join(names) + "\n")
    np.savetxt(buf, data, fmt="%.17g", delimiter=",")
    atomic_write_text(path, buf.getvalue())
    return path


def read_csv(path: Path) -> RunLog:
    """Read a CSV written by :func:`write_csv` (or any CSV whose header starts with 't') back into a RunLog."""
    from models.yamlio import read_text

    path = Path(path)
    lines = read_text(path, "run log").splitlines()  # unreadable, a folder or not UTF-8: one line
    joint_names: list[str] = []
    metadata: dict[str, Any] = {}
    if lines and lines[0].startswith(CSV_MAGIC):
        info = json.loads(lines[0][len(CSV_MAGIC):])
        joint_names = list(info.get("joint_names", []))
        metadata = dict(info.get("metadata", {}))
        lines = lines[1:]
    if not lines:
        raise IdseError(f"run log: '{path}' has no header row")
    names = lines[0].split(",")
    rows = [ln for ln in lines[1:] if ln.strip()]
    if rows:
        data = np.loadtxt(io.StringIO("\n".join(rows)), delimiter=",", ndmin=2)
    else:
        data = np.zeros((0, len(names)))
    if data.shape[1] != len(names):
        raise IdseError(f"run log: '{path}' has {data.shape[1]} values per row for {len(names)} columns")
    if not joint_names:
        joint_names = [n[2:] for n in names if n.startswith("q_") and not n.startswith("q_ref_")]
    return RunLog({n: data[:, i].copy() for i, n in enumerate(names)}, joint_names, metadata)


def _mat_metadata(metadata: dict[str, Any]) -> dict[str, Any]:
    """Metadata as a MATLAB struct: numbers and strings as they are, anything else as its JSON text.

    Keys become MATLAB field names: characters other than letters, digits and '_' turn into '_', and a key
    that does not start with a letter gets an 'm_' prefix.
    """
    out: dict[str, Any] = {}
    for key, value in metadata.items():
        field_name = re.sub(r"\W", "_", str(key), flags=re.ASCII)
        if not field_name[:1].isalpha():
            field_name = "m_" + field_name
        if isinstance(value, (int, float, str, bool)):
            out[field_name[:63]] = value
        else:
            out[field_name[:63]] = json.dumps(value, default=str)
    return out


def write_mat(log: RunLog, path: Path) -> Path:
    """Write ``log`` as a MATLAB .mat file atomically: one column vector per column, plus name cell arrays.

    Variables: every column (n x 1 double), ``column_names`` and ``joint_names`` (cell arrays of strings) and
    ``metadata`` (a struct). Column names must be valid MATLAB identifiers.
    """
    path = Path(path)
    mdict: dict[str, Any] = {}
    for name, values in log.columns.items():
        if name in MAT_RESERVED or not name.isidentifier() or not name[0].isalpha() or len(name) > 63:
            raise IdseError(f"run log: column name '{name}' is not usable as a MATLAB variable name")
        mdict[name] = values.reshape(-1, 1)
    mdict["column_names"] = np.array(list(log.columns), dtype=object).reshape(-1, 1)
    mdict["joint_names"] = np.array(log.joint_names, dtype=object).reshape(-1, 1)
    if log.metadata:
        mdict["metadata"] = _mat_metadata(log.metadata)
    buf = io.BytesIO()
    scipy.io.savemat(buf, mdict, do_compression=True, oned_as="column")
    atomic_write_bytes(path, buf.getvalue())
    return path


def _cellstr(value: Any) -> list[str]:
    arr = np.asarray(value, dtype=object).reshape(-1)
    return [str(np.asarray(v).reshape(-1)[0]) if np.asarray(v).size else "" for v in arr]


def read_mat(path: Path) -> RunLog:
    """Read a .mat file written by :func:`write_mat` back into a RunLog (metadata values as loaded)."""
    path = Path(path)
    try:
        m = scipy.io.loadmat(path, simplify_cells=False)
    except (OSError, ValueError) as e:
        raise IdseError(f"run log: cannot read '{path}' ({e})") from None
    names = _cellstr(m["column_names"])
    joints = _cellstr(m["joint_names"]) if "joint_names" in m else []
    metadata: dict[str, Any] = {}
    if "metadata" in m:
        meta = m["metadata"]
        for key in meta.dtype.names or ():
            v = np.asarray(meta[key][0, 0])
            metadata[key] = str(v[0]) if v.dtype.kind == "U" else (v.item() if v.size == 1 else v)
    return RunLog({n: np.asarray(m[n], dtype=float).reshape(-1) for n in names}, joints, metadata)


def _max_displacement(*cols: np.ndarray) -> float:
    """Largest Euclidean distance of the sampled point (one coordinate per column) from its first sample."""
    pts = np.column_stack(cols)
    if len(pts) == 0:
        return 0.0
    return float(np.max(np.linalg.norm(pts - pts[0], axis=1)))


def summary_metrics(log: RunLog) -> dict[str, float]:
    """Section 5 numbers of a run, as a flat dict of floats (metrics whose columns are absent are left out).

    - ``duration_s``: last minus first sample time.
    - ``base_rotation_deg``: largest |yaw - yaw(0)| (yaw unwrapped), deg.
    - ``base_translation_m``: largest distance of (base_x, base_y) from its start.
    - ``ee_travel_m``: largest horizontal (x, y) distance of the EE from its start, the paper's "moves over
      60 cm" in the table plane (the same definition as the planner's preview).
    - ``ee_path_length_m``: length of the sampled EE path (x, y and z when logged).
    - ``ee_tracking_error_rms_m`` / ``ee_tracking_error_max_m``: RMS / max over samples of the xy distance
      between (ee_x, ee_y) and (ee_ref_x, ee_ref_y).
    - ``joint_tracking_error_rms_deg_<joint>`` per active joint, and ``joint_tracking_error_rms_deg`` over all
      active joints and samples (sqrt of the mean squared error); also ``joint_tracking_error_max_deg``.
    - ``com_drift_m``: largest distance of (com_x, com_y) from its start.
    """
    out: dict[str, float] = {}
    if len(log) == 0:
        return out
    out["duration_s"] = float(log.t[-1] - log.t[0])
    if log.has("base_yaw"):
        yaw = np.unwrap(log["base_yaw"])
        out["base_rotation_deg"] = float(np.max(np.abs(yaw - yaw[0])) * DEG_PER_RAD)
    if log.has("base_x", "base_y"):
        out["base_translation_m"] = _max_displacement(log["base_x"], log["base_y"])
    if log.has("ee_x", "ee_y"):
        ee = [log["ee_x"], log["ee_y"]] + ([log["ee_z"]] if log.has("ee_z") else [])
        out["ee_travel_m"] = _max_displacement(log["ee_x"], log["ee_y"])
        pts = np.column_stack(ee)
        out["ee_path_length_m"] = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    if log.has("ee_x", "ee_y", "ee_ref_x", "ee_ref_y"):
        err = np.hypot(log["ee_x"] - log["ee_ref_x"], log["ee_y"] - log["ee_ref_y"])
        out["ee_tracking_error_rms_m"] = float(np.sqrt(np.mean(err**2)))
        out["ee_tracking_error_max_m"] = float(np.max(err))
    squared: list[np.ndarray] = []
    for j in log.joint_names:
        if log.has(f"q_{j}", f"q_ref_{j}"):
            e = (log[f"q_{j}"] - log[f"q_ref_{j}"]) * DEG_PER_RAD
            out[f"joint_tracking_error_rms_deg_{j}"] = float(np.sqrt(np.mean(e**2)))
            out[f"joint_tracking_error_max_deg_{j}"] = float(np.max(np.abs(e)))
            squared.append(e**2)
    if squared:
        out["joint_tracking_error_rms_deg"] = float(np.sqrt(np.mean(np.concatenate(squared))))
        out["joint_tracking_error_max_deg"] = float(math.sqrt(max(float(np.max(s)) for s in squared)))
    if log.has("com_x", "com_y"):
        out["com_drift_m"] = _max_displacement(log["com_x"], log["com_y"])
    return out
