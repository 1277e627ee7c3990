"""The ``idse`` console command: dispatches to one module per subcommand in ``idse.commands``."""

import argparse
import importlib
import logging
import os
import sys

from models.errors import IdseError

COMMAND_MODULES = (
    "model", "design", "plan", "tune", "simulate", "case_study", "hardware", "emulate", "vision", "compare", "stats",
    "campaign",
)
"""Subcommand modules in `idse.commands`, in --help order; a module that does not exist is skipped."""


class OneLineParser(argparse.ArgumentParser):
    """argparse with usage errors on one line (and ``--help`` for the rest), exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``idse`` parser with one subcommand per module in ``COMMAND_MODULES``."""
    parser = OneLineParser(prog="idse", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"idse.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"idse.commands.{name}":
                continue
            raise
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser




def main(argv: list[str] | None = None) -> int:
    """Run ``idse`` with ``argv``; user errors are one line on stderr and exit status 2."""
    parser = build_parser()
    # Drake's INFO lines (e.g. "Meshcat listening ...") are not for users; the command prints what matters.
    # After build_parser: importing pydrake resets the "drake" logger's level.
    logging.getLogger("drake").setLevel(logging.WARNING)
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except IdseError as e:
        print(f"idse {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader went away (e.g. `idse ... | head`): stop quietly, as Unix tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:
        print(f"idse {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
