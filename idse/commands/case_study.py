"""``idse case-study --out DIR``: the paper's section 5 end to end (the main job)."""

import argparse

from idse.commands.simulate import add_common_arguments, execute

NAME = "case-study"
HELP = ("the paper's case study: joints 1 and 3 under the tuned PID along the searched straight line, free base, "
        "all instrumentation; writes summary, logs, Figs. 10-15, replay and block diagram into DIR")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The command-line options of this subcommand."""
    add_common_arguments(p)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit status."""
    return execute(None, args)
