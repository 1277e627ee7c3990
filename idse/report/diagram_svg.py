"""SVG picture of a Drake block diagram: ``GetGraphvizString`` rendered by Graphviz ``dot``, written atomically."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from pydrake.systems.framework import Diagram

from models.errors import IdseError
from models.fileio import atomic_write_bytes

DOT_TIMEOUT_S = 60.0


def diagram_svg(diagram: Diagram, max_depth: int | None = 2, dot: str = "dot") -> bytes:
    """The SVG bytes of ``diagram`` down to ``max_depth`` levels of nested diagrams (None: all levels)."""
    exe = shutil.which(dot)
    if exe is None:
        raise IdseError(f"diagram: Graphviz '{dot}' not found on PATH (install it, e.g. apt-get install graphviz)")
    graph = diagram.GetGraphvizString() if max_depth is None else diagram.GetGraphvizString(max_depth=max_depth)
    try:
        proc = subprocess.run([exe, "-Tsvg"], input=graph.encode(), capture_output=True, timeout=DOT_TIMEOUT_S,
                              check=False)
    except subprocess.TimeoutExpired:
        raise IdseError(f"diagram: Graphviz '{dot}' took longer than {DOT_TIMEOUT_S:g} s") from None
    if proc.returncode != 0 or not proc.stdout:
        lines = proc.stderr.decode(errors="replace").strip().splitlines()
        first = lines[0] if lines else f"exit status {proc.returncode}"
        raise IdseError(f"diagram: Graphviz '{dot}' failed: {first}")
    return proc.stdout


def write_diagram_svg(diagram: Diagram, path: Path, max_depth: int | None = 2, dot: str = "dot") -> Path:
    """Render ``diagram`` to SVG with Graphviz and write it to ``path`` atomically; returns ``path``."""
    path = Path(path)
    atomic_write_bytes(path, diagram_svg(diagram, max_depth=max_depth, dot=dot))
    return path
