"""Small output helpers: atomic file writes (an interrupted run leaves the old file whole)."""

from __future__ import annotations

import csv
import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["atomic_write_csv", "atomic_write_text", "check_writable"]


def _umask_mode() -> int:
    # mkstemp creates 0600 files; give the result the mode a plain open() would.
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and an atomic rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as f:
            f.write(text)
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """Write a CSV with ``header`` atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            w.writerows(rows)
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_writable(path: Path | str, flag: str, *, directory: bool) -> None:
    """Fail now, not after the work, if ``path`` cannot be written: a ``ValueError``
    naming ``flag`` (the command line's option) and the reason. ``directory``: ``path``
    is a folder to write into (it may not exist yet). An empty string is refused (as a
    ``Path`` it would be the current folder)."""
    if isinstance(path, str):
        if not path.strip():
            raise ValueError(f"{flag} must not be empty")
        path = Path(path)
    if directory:
        if path.exists() and not path.is_dir():
            raise ValueError(f"{flag} {path}: exists and is not a folder")
        probe = path if path.is_dir() else path.parent
    else:
        if path.is_dir():
            raise ValueError(f"{flag} {path}: is a folder, not a file")
        probe = path.parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:  # a real write: permission bits say nothing for root, or on /proc
        if not probe.is_dir():
            raise OSError(f"{probe} is not a folder")
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as err:
        # The reason without the probe file's own name (a temporary file of ours).
        why = err.strerror or str(err)
        raise ValueError(
            f"{flag} {path}: cannot create a file in {probe} (the system says: {why})"
        ) from None
    if not directory and path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{flag} {path}: the file exists and is not writable")
