"""Atomic file writes: a reader (or a crash) sees the old file or the new one, never half."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from enquery.errors import InvalidInputError


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a hidden temporary path beside ``path`` (same suffix, for writers that read it);
    when the block ends normally it is fsynced and renamed onto ``path``, else removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        yield tmp
        with tmp.open("rb") as f:
            os.fsync(f.fileno())
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write(path: Path, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    return Path(path)


def unwritable(target: Path) -> str | None:
    """Why ``target`` (a file or folder to create or replace) cannot be written, or None.

    Checked before the work starts, so a long job does not fail at its last step: the nearest
    existing folder on the way must be a writable folder (a file there is an error too)."""
    target = Path(target).absolute()
    for folder in (target, *target.parents):
        if folder.exists():
            if folder != target and not folder.is_dir():
                return f"{target}: cannot be created, {folder} is a file"
            where = folder if folder.is_dir() else folder.parent
            if not os.access(where, os.W_OK | os.X_OK):
                return f"{target}: {where} is not writable"
            return None
    return None


def check_output_file(path: Path) -> None:
    """Refuse, before the work, an output *file* that cannot be written or names a folder."""
    problem = unwritable(path) or (f"{path}: is a folder; name the file to write"
                                   if Path(path).is_dir() else None)
    if problem:
        raise InvalidInputError(problem)

