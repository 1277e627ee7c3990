"""``idse simulate SCENARIO --out DIR``: run any scenario through the sim station and write its outputs."""

import argparse
import json

NAME = "simulate"
HELP = "simulate a scenario (YAML) and write summary, logs, plots, replay and block diagram into DIR"


def add_common_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output folder (created if needed)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field by its dotted path, e.g. --set duration_s=2 (repeatable)")
    p.add_argument("--meshcat", action="store_true", help="serve a live Meshcat view on localhost and print its URL")
    p.add_argument("--realtime", type=float, default=None, metavar="RATE",
                   help="pace the simulation at RATE x real time (default: 1 with --meshcat, else as fast as possible)")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.add_argument("--quiet", action="store_true", help="no progress line")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The command-line options of this subcommand."""
    p.add_argument("scenario", help="scenario YAML file (see scenarios/)")
    add_common_arguments(p)


def execute(scenario_path: str | None, args: argparse.Namespace) -> int:
    from diagrams.scenario import load_scenario
    from idse.run import execute_scenario
    from models.errors import IdseError
    from models.fileio import check_output_dir

    scenario = load_scenario(scenario_path, args.overrides)
    check_output_dir(args.out)
    realtime = args.realtime if args.realtime is not None else (1.0 if args.meshcat else 0.0)
    if realtime < 0:
        raise IdseError(f"--realtime: must be zero or positive, got {realtime}")
    summary, files = execute_scenario(scenario, args.out, live_meshcat=args.meshcat, progress=not args.quiet,
                                      realtime_rate=realtime)
    if args.json:
        print(json.dumps(summary, indent=2, default=float))
    else:
        print(format_summary(summary, args.out, files))
    return 0


def format_summary(summary: dict, out: str, files) -> str:
    lines = [f"{summary['scenario']}: {summary['config']}, joints {', '.join(summary['joints'])}, "
             f"{summary['scheme']}"]
    lines.append(f"  base rotation      {summary['base_rotation_deg']:8.2f} deg")
    lines.append(f"  base translation   {summary['base_translation_m'] * 100:8.2f} cm")
    lines.append(f"  EE travel          {summary['ee_travel_m'] * 100:8.2f} cm")
    lines.append(f"  EE tracking error  {summary['ee_tracking_error_rms_m'] * 1000:8.2f} mm rms, "
                 f"{summary['ee_tracking_error_max_m'] * 1000:.2f} mm max")
    lines.append(f"  joint error        {summary['joint_tracking_error_rms_deg']:8.3f} deg rms")
    lines.append(f"  min GJM sing. val. {summary['min_gjm_singular_value']:8.4f}")
    lines.append(f"  simulated {summary['duration_s']:.2f} s in {summary['sim_wall_time_s']:.2f} s "
                 f"(realtime x{summary['realtime_factor']:.1f})")
    for key, obs in summary.get("paper_observations", {}).items():
        lines.append(f"  paper: {key} {obs['paper']}: {'holds' if obs['holds'] else 'DOES NOT HOLD'}")
    lines.append(f"  wrote {len(files)} files to {out}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit status."""
    return execute(args.scenario, args)


