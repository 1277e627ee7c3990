"""``idse model``: list the named configurations and export a configuration's model file."""

import argparse
from pathlib import Path

from models.arm_sdf import arm_sdf
from models.configurations import CONFIGURATIONS, active_joint_names, load_parameters
from models.errors import IdseError
from models.fileio import atomic_write_text

NAME = "model"
HELP = "list configurations or export a configuration's model as SDFormat"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The command-line options of this subcommand."""
    sub = p.add_subparsers(dest="model_command", required=True, metavar="ACTION")
    sub.add_parser("list", help="list the named configurations")
    e = sub.add_parser("export", help="write the model of a configuration as an .sdf file that Parser loads")
    e.add_argument("--config", default="spatial6", metavar="NAME",
                   help="named configuration (see 'idse model list'; default spatial6)")
    e.add_argument("--params", metavar="FILE", help="YAML parameter file overriding the configuration's parameters")
    e.add_argument("--out", required=True, metavar="FILE.sdf", help="output .sdf file (its folder must exist)")


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit status."""
    if args.model_command == "list":
        for name, (text, _) in CONFIGURATIONS.items():
            joints = ", ".join(active_joint_names(load_parameters(name)))
            print(f"{name:12s} {text}\n{'':12s} active: {joints}")
        return 0
    params = load_parameters(args.config, args.params)
    if not args.out.strip():
        raise IdseError("--out: empty path; give an .sdf file")
    out = Path(args.out)
    if out.is_dir():
        raise IdseError(f"--out: '{out}' is a folder; give an .sdf file")
    if out.suffix != ".sdf":
        raise IdseError(f"--out: the model file must end in .sdf, got '{out}'")
    if not out.parent.is_dir():
        raise IdseError(f"--out: folder '{out.parent}' does not exist")
    try:
        atomic_write_text(out, arm_sdf(params))
    except OSError as e:
        raise IdseError(f"--out: cannot write '{out}' ({e.strerror})") from None
    print(f"wrote {out} ({args.config}: {3 + len(active_joint_names(params))} degrees of freedom)")
    return 0
