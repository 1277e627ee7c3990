"""``idse campaign CAMPAIGN.yaml --out DIR``: a robustness or scheme-comparison campaign (paper section 4)."""

import argparse
import json

NAME = "campaign"
HELP = ("run a campaign file (base scenario, factors and levels, trials per level, seeds) on local processes or a "
        "Dask cluster; one result file per trial (an interrupted campaign resumes), a table and a plot per metric")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The command-line options of this subcommand."""
    p.add_argument("campaign", metavar="CAMPAIGN.yaml", help="campaign YAML file (see scenarios/campaign_*.yaml)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder; rerun with the same folder to resume")
    p.add_argument("--workers", type=int, default=1, metavar="N", help="local worker processes (default 1)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run the trials on an existing Dask cluster, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a base-scenario field for every trial, e.g. --set duration_s=2 (repeatable; "
                        "part of the campaign, so a resume needs the same --set)")
    p.add_argument("--json", action="store_true",
                   help="print the result as JSON (counts, per-level summary, plots, comparison)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def format_report(result: dict) -> str:
    lines = [f"{result['name']}: {result['trials']} trials ({result['ran']} run now, {result['resumed']} "
             f"already done) in {result['wall_s']:.1f} s -> {result['out']}"]
    rows = result["summary"]
    factor_keys = [k for k in (rows[0] if rows else {}) if k not in
                   ("scheme", "metric", "n", "mean", "sd", "ci_low", "ci_high")]
    for r in rows:
        label = " ".join([r["scheme"]] * bool(r["scheme"]) + [", ".join(f"{k}={r[k]}" for k in factor_keys)])
        lines.append(f"  {label.strip():40s} {r['metric']:32s} n={r['n']:3d} mean {r['mean']:.4g} "
                     f"[{r['ci_low']:.4g}, {r['ci_high']:.4g}]")
    for c in result["comparison"]:
        lines.append(f"  {c['metric']}: {c['scheme_a']} {c['mean_a']:.4g} vs {c['scheme_b']} {c['mean_b']:.4g}: "
                     f"t = {c['t']:.3g}, t_crit = {c['t_crit']:.3g}: "
                     f"{'significant' if c['significant'] else 'not significant'}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit status."""
    from idse.campaign.runner import run_campaign

    result = run_campaign(args.campaign, args.out, workers=args.workers, scheduler=args.scheduler,
                          progress=not args.quiet, overrides=args.overrides)
    if args.json:
        print(json.dumps(result, indent=1, default=float))
    else:
        print(format_report(result))
    return 0
