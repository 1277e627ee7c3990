"""One module per ``idse`` subcommand; each defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args)``."""

import argparse
import importlib


def add_subcommands(sub: argparse._SubParsersAction, modules: tuple[str, ...], run_attr: str) -> None:
    """A sub-parser for each module ``idse.commands.<name>`` that exists, its ``run`` stored as ``run_attr``."""
    for name in modules:
        try:
            module = importlib.import_module(f"idse.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"idse.commands.{name}":
                continue
            raise
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(**{run_attr: module.run})
