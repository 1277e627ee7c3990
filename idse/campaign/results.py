"""Campaign results: one JSON file per trial written atomically as it finishes (the resume record), then a
table of every trial, a per-level summary with confidence bands, a plot per metric, and the scheme comparison."""

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
from scipy import stats

from models.errors import IdseError
from models.fileio import atomic_write_bytes, atomic_write_text

TRIALS_DIR = "trials"
MANIFEST = "campaign.json"


def trial_path(out: Path, trial_id: str) -> Path:
    return Path(out) / TRIALS_DIR / f"{trial_id}.json"


def write_trial(out: Path, record: dict) -> None:
    atomic_write_text(trial_path(out, record["id"]), json.dumps(record, indent=1, default=float))


def open_campaign_dir(out: Path, manifest: dict) -> None:
    """Create ``out`` (and its trials folder) or check that it holds trials of this same campaign."""
    out = Path(out)
    path = out / MANIFEST
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except ValueError:
            old = {}
        if old.get("fingerprint") != manifest["fingerprint"]:
            raise IdseError(f"--out: '{out}' holds results of a different campaign (or of an edited campaign "
                            "file); give a new folder")
    (out / TRIALS_DIR).mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(manifest, indent=2))


def finished_trials(out: Path, trials: list[dict], fingerprint: str) -> dict[str, dict]:
    """Records already written for ``trials`` (same id, seed and campaign fingerprint)."""
    done = {}
    for t in trials:
        path = trial_path(out, t["id"])
        if not path.is_file():
            continue
        try:
            record = json.loads(path.read_text())
        except ValueError:
            continue
        if record.get("fingerprint") == fingerprint and record.get("seed") == t["seed"]:
            done[t["id"]] = record
    return done


def _csv(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})
    return buf.getvalue()


def trial_rows(records: list[dict], factor_paths: list[str], metrics: list[str]) -> tuple[list[dict], list[str]]:
    """One flat row per trial (ordered by index) and the column names."""
    rows = []
    for r in sorted(records, key=lambda r: r["index"]):
        row = {"id": r["id"], "index": r["index"], "seed": r["seed"], "scheme": r["scheme"],
               "replicate": r["replicate"], "advance_s": r["advance_s"], "trial_s": r["trial_s"]}
        row.update({p: r["levels"].get(p) for p in factor_paths})
        row.update({m: r["metrics"].get(m, math.nan) for m in metrics})
        rows.append(row)
    columns = ["id", "index", "seed", "scheme", "replicate", *factor_paths, *metrics, "advance_s", "trial_s"]
    return rows, columns


def group_key(record: dict, factor_paths: list[str]) -> tuple:
    return (record["scheme"], *(record["levels"].get(p) for p in factor_paths))


def summarize_levels(records: list[dict], factor_paths: list[str], metrics: list[str], alpha: float) -> list[dict]:
    """Per (scheme, levels) and metric: n, mean, sd and the two-sided (1 - alpha) t confidence interval."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault(group_key(r, factor_paths), []).append(r)
    rows = []
    for key in sorted(groups, key=lambda k: tuple((x is None, str(x) if isinstance(x, str) else x) for x in k)):
        for m in metrics:
            values = np.array([g["metrics"].get(m, math.nan) for g in groups[key]], dtype=float)
            values = values[np.isfinite(values)]
            n = len(values)
            mean = float(values.mean()) if n else math.nan
            sd = float(values.std(ddof=1)) if n > 1 else math.nan
            half = float(stats.t.ppf(1 - alpha / 2, n - 1) * sd / math.sqrt(n)) if n > 1 else math.nan
            row = {"scheme": key[0], **dict(zip(factor_paths, key[1:])), "metric": m, "n": n, "mean": mean,
                   "sd": sd, "ci_low": mean - half, "ci_high": mean + half}
            rows.append(row)
    return rows


def compare_schemes(records: list[dict], factor_paths: list[str], metrics: list[str], alpha: float,
                    tolerances: dict[str, float]) -> list[dict]:
    """Eq. 7-8 between the first two schemes at every level combination, per metric."""
    from idse.analysis.ttest import tolerance_ttest

    schemes = list(dict.fromkeys(r["scheme"] for r in sorted(records, key=lambda r: r["index"])))
    if len(schemes) < 2:
        return []
    a_name, b_name = schemes[:2]
    levels = sorted({group_key(r, factor_paths)[1:] for r in records})
    rows = []
    for level in levels:
        for m in metrics:
            a, b = (np.array([r["metrics"].get(m, math.nan) for r in records
                              if r["scheme"] == s and group_key(r, factor_paths)[1:] == level], dtype=float)
                    for s in (a_name, b_name))
            if np.sum(np.isfinite(a)) < 2 or np.sum(np.isfinite(b)) < 2:
                continue
            res = tolerance_ttest(a, b, tolerances.get(m, 0.0), alpha, names=(a_name, b_name))
            rows.append({"metric": m, **dict(zip(factor_paths, level)), "scheme_a": a_name, "scheme_b": b_name,
                         **res.as_dict()})
    return rows


def plot_metric(summary: list[dict], metric: str, factor_paths: list[str], path: Path, alpha: float) -> bool:
    """Metric mean against the first factor's level, one line per scheme (and other factors' levels), with the
    confidence band; False (nothing written) without a factor or finite values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in summary if r["metric"] == metric and math.isfinite(r["mean"])]
    if not factor_paths or not rows:
        return False
    x_name = factor_paths[0]
    lines: dict[tuple, list[dict]] = {}
    for r in rows:
        lines.setdefault((r["scheme"], *(r[p] for p in factor_paths[1:])), []).append(r)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for key, pts in sorted(lines.items(), key=lambda kv: str(kv[0])):
        pts.sort(key=lambda r: r[x_name])
        x = [r[x_name] for r in pts]
        label = ", ".join(str(k) for k in key if k not in ("", None)) or metric
        ax.plot(x, [r["mean"] for r in pts], "o-", label=label)
        lo, hi = [r["ci_low"] for r in pts], [r["ci_high"] for r in pts]
        if all(math.isfinite(v) for v in lo + hi):
            ax.fill_between(x, lo, hi, alpha=0.25)
    ax.set_xlabel(x_name)
    ax.set_ylabel(metric)
    ax.set_title(f"{metric}: mean and {100 * (1 - alpha):.0f} % confidence band")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return True


def write_reports(out: Path, records: list[dict], spec) -> dict:
    """results.csv, summary.csv/json, plot_<metric>.png and (two schemes) scheme_comparison.csv/json."""
    out = Path(out)
    factor_paths = [f.path for f in spec.factors]
    rows, columns = trial_rows(records, factor_paths, spec.metrics)
    atomic_write_text(out / "results.csv", _csv(rows, columns))
    summary = summarize_levels(records, factor_paths, spec.metrics, spec.alpha)
    s_cols = ["scheme", *factor_paths, "metric", "n", "mean", "sd", "ci_low", "ci_high"]
    atomic_write_text(out / "summary.csv", _csv(summary, s_cols))
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1, default=float))
    plots = [m for m in spec.metrics if plot_metric(summary, m, factor_paths, out / f"plot_{m}.png", spec.alpha)]
    comparison = compare_schemes(records, factor_paths, spec.metrics, spec.alpha, dict(spec.tolerances))
    if comparison:
        c_cols = ["metric", *factor_paths, "scheme_a", "scheme_b", "mean_a", "mean_b", "sd_a", "sd_b", "n_a", "n_b",
                  "delta", "t", "t_crit", "df", "p_value", "significant"]
        atomic_write_text(out / "scheme_comparison.csv", _csv(comparison, c_cols))
        atomic_write_text(out / "scheme_comparison.json", json.dumps(comparison, indent=1, default=float))
    return {"summary": summary, "plots": plots, "comparison": comparison}
