"""Run ``idse`` in this process (``idse.cli.main``) with captured stdout and stderr, in a given working folder.

Much faster than a subprocess per call (pydrake is imported once), so the contract tests and the fuzzer use it
for the bulk of their examples; a few real subprocesses check that nothing differs.
"""

import contextlib
import io
import os
import signal
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str


def call_idse(*argv: str, cwd: Path | None = None) -> Result:
    """``idse ARGV...`` in-process; argparse's exits are returned as status codes."""
    from idse.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    term = signal.getsignal(signal.SIGTERM)
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(argv))
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    finally:
        os.chdir(here)
        signal.signal(signal.SIGTERM, term)
    return Result(code, out.getvalue(), err.getvalue())


def error_line(result: Result, *needles: str, status: int = 2) -> str:
    """Assert the error contract on ``result`` and return its one stderr line: exit ``status``, exactly one
    non-empty stderr line naming every needle, no traceback."""
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == status, (result.returncode, result.stderr[-2000:])
    assert len(lines) == 1, result.stderr[-2000:]
    assert "Traceback" not in result.stderr and "np.float64" not in lines[0]
    assert lines[0].startswith("idse "), lines[0]
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]
