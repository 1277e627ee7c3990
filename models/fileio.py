"""Output files written atomically: a run either leaves complete files or none that look complete."""

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from models.errors import IdseError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename it into place."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def check_output_dir(out: Path) -> Path:
    """Check that ``out`` exists as a writable folder or could be created, without creating anything."""
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise IdseError(f"--out: '{out}' exists and is not a folder")
        if not os.access(out, os.W_OK | os.X_OK):
            raise IdseError(f"--out: output folder '{out}' is not writable")
        return out
    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise IdseError(f"--out: cannot create output folder '{out}' ('{parent}' is not a writable folder)")
    return out


def prepare_output_dir(out: Path) -> Path:
    """Create ``out`` if needed and check it is writable; an IdseError names it otherwise."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise IdseError(f"--out: cannot create output folder '{out}' ({e.strerror})") from None
    if not out.is_dir() or not os.access(out, os.W_OK | os.X_OK):
        raise IdseError(f"--out: output folder '{out}' is not writable")
    return out


@contextlib.contextmanager
def staged_output(out: Path, last: str = "summary.json") -> Iterator[Path]:
    """Yield a staging folder beside ``out``; on success move its files into ``out``, on failure drop them.

    Each file is moved with ``os.replace``, so a reader never sees a half-written file under its final name;
    ``last`` is moved after all others, so its presence marks a complete set.
    """
    out = prepare_output_dir(out)
    stage = Path(tempfile.mkdtemp(prefix=".staging-", dir=out))
    try:
        yield stage
        # An old marker must not vouch for a half-replaced set.
        with contextlib.suppress(FileNotFoundError):
            os.unlink(out / last)
        for item in sorted(stage.iterdir(), key=lambda p: (p.name == last, p.name)):
            target = out / item.name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            os.replace(item, target)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
