"""One module per ``idse`` subcommand; each defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args)``."""
