"""``idse compare RUN_A [RUN_B]``: the paper's Table 2 between two run folders, or between the hardware and the
simulation series of one IDSE-mode (``--both``) run, with tracking and power metrics of each side."""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

NAME = "compare"
HELP = ("Table 2 (Eq. 7-8 t-statistic against the measurement error) between two run folders, or between the "
        "hardware and simulation series of one IDSE-mode run; terminal table, --json, --out DIR for CSV and figure")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The command-line options of this subcommand."""
    p.add_argument("run_a", metavar="RUN_A", help="run folder (log.csv, summary.json, scenario.yaml)")
    p.add_argument("run_b", metavar="RUN_B", nargs="?", default=None,
                   help="second run folder; omitted: RUN_A must be an IDSE-mode run holding both series")
    p.add_argument("--alpha", type=float, default=0.1, metavar="A",
                   help="significance level, in (0, 1) (default 0.1: the paper's 90 %% confidence)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--out", metavar="DIR", default=None, help="write table2.csv, table2.json and table2.png into DIR")


def _series(log, prefix: str) -> dict:
    n = len(prefix)
    return {name[n:]: v for name, v in log.columns.items() if name.startswith(prefix)} if prefix else {
        name: v for name, v in log.columns.items() if not name.startswith("sim_")}


def _scenario_of(*folders):
    from diagrams.scenario import load_scenario
    from models.errors import IdseError

    for f in folders:
        path = Path(f.path) / "scenario.yaml"
        if path.is_file():
            return load_scenario(path)
    raise IdseError(f"{folders[0].path}: no scenario.yaml: the measurement errors (delta) come from the run's "
                    "instrumentation parameters")


def build_report(run_a: str, run_b: str | None, alpha: float) -> dict:
    from idse.analysis.metrics import read_run_folder, run_metrics
    from idse.analysis.table2 import common_time_base, measurement_errors, table2
    from idse.analysis.ttest import check_alpha
    from models.configurations import load_parameters
    from models.errors import IdseError

    alpha = check_alpha(alpha)
    warnings: list[str] = []

    def warn(message: str) -> None:
        warnings.append(message)
        print(message, file=sys.stderr)

    fa = read_run_folder(run_a)
    if run_b is None:
        if fa.mode != "both" and not any(c.startswith("sim_") for c in fa.log.columns):
            raise IdseError(f"{run_a}: not an IDSE-mode run (no sim_ columns): give a second run folder RUN_B")
        log = fa.log
        joints = log.joint_names
        a, b = _series(log, ""), _series(log, "sim_")
        b["t"] = log.t
        label_a, label_b = f"{run_a} (hardware)", f"{run_a} (simulation)"
        metrics_a, metrics_b = run_metrics(log, "", fa.summary), run_metrics(log, "sim_")
        folders = (fa,)
    else:
        fb = read_run_folder(run_b)
        _, la, lb = common_time_base(fa.log, fb.log, warn)
        joints = [j for j in fa.log.joint_names if j in fb.log.joint_names]
        if not joints:
            raise IdseError(f"compare: the runs share no joint ({', '.join(fa.log.joint_names)} against "
                            f"{', '.join(fb.log.joint_names)})")
        a, b = la.columns, lb.columns
        label_a, label_b = run_a, run_b
        metrics_a, metrics_b = run_metrics(la, "", fa.summary), run_metrics(lb, "", fb.summary)
        folders = (fa, fb)
    scenario = _scenario_of(*folders)
    params = load_parameters(scenario.config, scenario.params_file or None)
    t = np.asarray(a["t"])
    deltas = measurement_errors(scenario, params, joints, float(t[-1] - t[0]))
    rows, diffs = table2(a, b, joints, deltas, alpha)
    if not rows:
        raise IdseError("compare: the two series share no Table 2 quantity with 2 or more measured samples")
    return {"a": label_a, "b": label_b, "alpha": alpha, "rows": [r.as_dict() for r in rows],
            "metrics_a": metrics_a, "metrics_b": metrics_b, "warnings": warnings,
            "_rows": rows, "_diffs": diffs}


def write_figure(report: dict, path: Path) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from models.fileio import atomic_write_bytes

    rows = report["_rows"]
    fig, axes = plt.subplots(len(rows), 1, figsize=(7.0, 1.6 * len(rows) + 0.6), sharex=False, squeeze=False)
    for ax, r in zip(axes[:, 0], rows):
        t, d = report["_diffs"][r.key]
        ax.plot(t, d, lw=0.8, label=f"A - B ({r.unit})")
        ax.axhline(r.delta, color="k", ls="--", lw=0.7)
        ax.axhline(-r.delta, color="k", ls="--", lw=0.7, label="+-delta")
        ax.axhline(r.mean, color="r", lw=0.8, label="mean")
        ax.set_ylabel(f"{r.label}\n{r.unit}", fontsize="small")
        ax.set_title(f"t = {r.t:.3g}, t_crit = {r.t_crit:.3g}: {'significant' if r.significant else 'not significant'}",
                     fontsize="small")
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].legend(fontsize="x-small", loc="upper right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def write_outputs(report: dict, out: str) -> None:
    import csv
    import io

    from models.fileio import atomic_write_text, staged_output

    public = {k: v for k, v in report.items() if not k.startswith("_")}
    with staged_output(Path(out), last="table2.json") as stage:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(report["rows"][0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(report["rows"])
        atomic_write_text(stage / "table2.csv", buf.getvalue())
        write_figure(report, stage / "table2.png")
        atomic_write_text(stage / "table2.json", json.dumps(public, indent=1, default=float))


def format_metrics(label: str, m: dict) -> str:
    """One line of the side's tracking, power and controller-time metrics (those it has)."""
    parts = []
    if "tracking_joint_deg_rms" in m:
        parts.append(f"joint error {m['tracking_joint_deg_rms']:.3g} deg rms")
    if "tracking_ee_m_rms" in m and np.isfinite(m["tracking_ee_m_rms"]):
        parts.append(f"EE error {m['tracking_ee_m_rms'] * 1000:.3g} mm rms")
    if "power_mean_w" in m:
        parts.append(f"power {m['power_mean_w']:.3g} W mean, chattering {m['chattering_power_w']:.3g} W")
    if "controller_step_time_mean_s" in m:
        parts.append(f"controller step {m['controller_step_time_mean_s'] * 1e6:.3g} us")
    return f"{label}: " + (", ".join(parts) if parts else "no tracking or power columns")


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit status."""
    from idse.analysis.table2 import format_table
    from models.fileio import check_output_dir

    if args.out:
        check_output_dir(args.out)
    report = build_report(args.run_a, args.run_b, args.alpha)
    if args.out:
        write_outputs(report, args.out)
    if args.json:
        print(json.dumps({k: v for k, v in report.items() if not k.startswith("_")}, indent=1, default=float))
    else:
        print(format_table(report["_rows"], report["alpha"], f"A = {report['a']}\nB = {report['b']}"))
        for side in ("a", "b"):
            print(format_metrics(side.upper(), report[f"metrics_{side}"]))
    return 0
