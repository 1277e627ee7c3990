"""Output files written atomically: a run either leaves complete files or none that look complete."""

import contextlib
import errno
import json
import os
import shutil
import sys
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


def _require_path(out) -> Path:
    if out is None or str(out).strip() == "":
        raise IdseError("--out: empty path; give an output folder")
    if "\x00" in str(out):
        raise IdseError("--out: the path contains a NUL character")
    return Path(out)


def _nearest_existing(path: Path) -> Path:
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    return parent


def check_output_dir(out: Path) -> Path:
    """Check that ``out`` exists as a writable folder or could be created, without creating anything."""
    out = _require_path(out)
    try:
        return _check_output_dir(out)
    except OSError as e:  # e.g. a name longer than the file system allows
        raise IdseError(f"--out: cannot use {_shown(out)} ({e.strerror or e})") from None


def _shown(out: Path) -> str:
    text = str(out)
    return f"'{text}'" if text.isprintable() and len(text) <= 200 else repr(text[:200]) + "..."


def _check_output_dir(out: Path) -> Path:
    if out.exists():
        if not out.is_dir():
            raise IdseError(f"--out: '{out}' exists and is not a folder")
        if not os.access(out, os.W_OK | os.X_OK):
            raise IdseError(f"--out: output folder '{out}' is not writable")
        return out
    parent = _nearest_existing(out)
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise IdseError(f"--out: cannot create output folder '{out}' ('{parent}' is not a writable folder)")
    return out


def prepare_output_dir(out: Path) -> Path:
    """Create ``out`` if needed and check it is writable; an IdseError names it otherwise."""
    out = _require_path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise IdseError(f"--out: cannot create output folder '{out}' ({e.strerror})") from None
    if not out.is_dir() or not os.access(out, os.W_OK | os.X_OK):
        raise IdseError(f"--out: output folder '{out}' is not writable")
    return out


MANIFEST = ".idse-manifest.json"
"""In an output folder: the names a run wrote there, so the next run replaces exactly those and nothing else."""


def read_manifest(out: Path) -> dict[str, str]:
    """{name: 'file' | 'dir'} of what the last run wrote into ``out`` (empty if none or unreadable)."""
    try:
        data = json.loads((Path(out) / MANIFEST).read_text())
        entries = data["entries"]
        return {str(k): v for k, v in entries.items() if v in ("file", "dir") and "/" not in str(k)}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}


def _kind(path: Path) -> str | None:
    if path.is_symlink():
        return "link"
    if path.is_dir():
        return "dir"
    return "file" if path.exists() else None


def _move(src: Path, dst: Path) -> None:
    try:
        os.replace(src, dst)
    except OSError as e:
        if e.errno != errno.EXDEV:
            raise
        shutil.move(str(src), str(dst))  # another file system: copy, then remove the source


def _remove(path: Path, kind: str) -> None:
    if kind == "dir":
        shutil.rmtree(path)
    else:
        os.unlink(path)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM while files move into place (main thread only), so Ctrl-C cannot leave half a set."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _stage_dir(out: Path) -> Path:
    """A fresh staging folder beside ``out`` (same file system, so moves are renames); inside ``out`` as a hidden
    folder only when ``out`` exists and its parent is not writable."""
    base = _nearest_existing(out) if not out.exists() else out.absolute().parent
    if not os.access(base, os.W_OK | os.X_OK):
        base = out
    try:
        return Path(tempfile.mkdtemp(prefix=f".{out.absolute().name or 'out'}.idse-staging-", dir=base))
    except OSError as e:
        raise IdseError(f"--out: cannot create a staging folder in '{base}' ({e.strerror})") from None


def _refuse_conflicts(out: Path, old: dict[str, str], names) -> None:
    """An IdseError if an entry of ``out`` named like one of ``names`` was not written there by an earlier run."""
    for name in names:
        have = _kind(out / name)
        if have is not None and old.get(name) != have:
            why = (f"it is a {'folder' if have == 'dir' else have} that an earlier run did not write"
                   if name not in old else f"it was written as a {old[name]} but is now a {have}")
            raise IdseError(f"--out: cannot write '{out / name}': {why} (nothing was changed; move it away or "
                            f"choose another folder)")


def check_output_names(out: Path, names) -> None:
    """Before a long run: refuse at once if ``out`` holds an entry named like an output the run may write (any of
    ``names``) that an earlier run did not write, rather than finding it after the run."""
    out = Path(out)
    if out.is_dir():
        _refuse_conflicts(out, read_manifest(out), names)


def commit_stage(stage: Path, out: Path, last: str = "summary.json") -> str:
    """Move every entry of ``stage`` into ``out`` (``last`` after all others) and return a one-line note of
    what was replaced or left alone ('' when ``out`` held nothing before).

    Nothing is deleted that an earlier run did not write (its names are in ``out``'s manifest): an entry of the
    same name that is not in the manifest, or is not of the recorded kind (a folder named ``log.csv``), stops the
    commit before anything moves, with an IdseError saying why.
    """
    out = Path(out)
    names = sorted((p.name for p in stage.iterdir()), key=lambda n: (n == last, n))
    kinds = {n: ("dir" if (stage / n).is_dir() and not (stage / n).is_symlink() else "file") for n in names}
    old = read_manifest(out) if out.is_dir() else {}
    _refuse_conflicts(out, old, names)
    stale = [n for n, kind in old.items() if n not in kinds and _kind(out / n) == kind]
    others = [p.name for p in out.iterdir() if p.name not in kinds and p.name not in old and p.name != MANIFEST] \
        if out.is_dir() else []
    replaced = [n for n in names if _kind(out / n) is not None]
    with _signals_deferred():
        created = not out.exists()
        out.mkdir(parents=True, exist_ok=True)
        try:
            if last in old and _kind(out / last) == old[last]:
                _remove(out / last, old[last])  # an old marker must not vouch for a half-replaced set
            manifest = json.dumps({"written_by": "idse", "entries": kinds}, indent=1, sort_keys=True) + "\n"
            atomic_write_text(out / MANIFEST, manifest)
            for name in names:
                target = out / name
                if kinds[name] == "dir" and _kind(target) == "dir":
                    shutil.rmtree(target)  # the earlier run's folder of the same name (checked above)
                _move(stage / name, target)
            for name in stale:
                _remove(out / name, old[name])
        except BaseException:
            if created:
                shutil.rmtree(out, ignore_errors=True)
            raise
    parts = []
    if replaced or stale:
        parts.append(f"replaced {len(replaced)} file(s) of the previous run"
                     + (f" and removed {len(stale)} it wrote that this run does not ({', '.join(stale[:5])})"
                        if stale else ""))
    if others:
        parts.append(f"left {len(others)} other entr{'y' if len(others) == 1 else 'ies'} alone "
                     f"({', '.join(sorted(others)[:5])}{', ...' if len(others) > 5 else ''})")
    return f"{out}: " + "; ".join(parts) if parts else ""


@contextlib.contextmanager
def staged_output(out: Path, last: str = "summary.json", note: bool = True) -> Iterator[Path]:
    """Yield a staging folder beside ``out``; on success move its entries into ``out``, on failure drop them.

    ``out`` is created only at the end, so a failed or interrupted run leaves neither a partial nor an empty
    folder. Each entry moves with ``os.replace``, so a reader never sees a half-written file under its final name;
    ``last`` moves after all others, so its presence marks a complete set. A manifest (``MANIFEST``) records the
    names written: the next run into ``out`` replaces exactly those and leaves everything else alone; with
    ``note`` a line on stderr says what it replaced and what it left.
    """
    out = check_output_dir(out)
    stage = _stage_dir(out)
    try:
        yield stage
        message = commit_stage(stage, out, last)
        if note and message:
            print(f"note: {message}", file=sys.stderr)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
