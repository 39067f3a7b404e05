"""Making dataset versions: staging, the commit lock, the atomic rename and ``LATEST``.

A version is built in a hidden ``versions/.staging-PID-...`` folder, fsynced and renamed into
place under a lock (:mod:`enquery.datasets.versions` describes the layout); a killed writer
leaves at most a staging folder, which the next writer removes.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from enquery import __version__
from enquery.datasets.arrow import DatasetError
from enquery.datasets.versions import (
    LATEST,
    MANIFEST,
    VERSIONS,
    WRITTEN,
    Version,
    content_hash,
    file_records,
    fsync_dir,
    read_manifest,
    version_names,
)
from enquery.fileio import atomic_write, unwritable

# What tempfile.mkdtemp(prefix=".staging-PID-") names: nothing else is taken for a staging
# folder (a user's ``.staging-notes`` is theirs).
_STAGING = re.compile(r"\.staging-\d+-[a-z0-9_]{8}")


def remove_stale_staging(root: Path) -> list[Path]:
    """Delete staging folders a killed write left behind (never a version, never a link, never
    a name enquery did not make); returns them."""
    folder = Path(root) / VERSIONS
    stale = [p for p in sorted(folder.glob(".staging-*")) if _STAGING.fullmatch(p.name)
             and p.is_dir() and not p.is_symlink() and not _writer_alive(p.name)]
    for p in stale:
        shutil.rmtree(p, ignore_errors=True)
    return stale


def _writer_alive(staging_name: str) -> bool:
    """Whether the process that made ``.staging-PID-...`` still runs (unknown PID: no)."""
    pid = staging_name.removeprefix(".staging-").partition("-")[0]
    if not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def check_dataset_target(root: Path, kind: str) -> None:
    """A new version of ``kind`` may go only into a new or empty folder or a dataset of the same
    kind: a user's folder, or a dataset of another kind, is refused (and left as it is)."""
    root = Path(root)
    problem = unwritable(root)
    if problem:
        raise DatasetError(problem)
    if not root.exists() or (root.is_dir() and not any(root.iterdir())):
        return
    if not root.is_dir():
        raise DatasetError(f"{root}: exists and is not a folder; choose another output folder")
    names = version_names(root)
    if not names and _only_beginnings(root):
        return  # another writer is making its first version right now
    if not names:
        raise DatasetError(f"{root}: holds files that are not a versioned dataset; enquery "
                           "writes datasets only to a new or empty folder or a dataset of the "
                           "same kind")
    found = read_manifest(root, names[-1]).get("kind")
    if found != kind:
        raise DatasetError(f"{root}: a {found!r} dataset; refusing to add a {kind!r} version to "
                           "it; choose another output folder")


def _only_beginnings(root: Path) -> bool:
    """``root`` holds nothing but an empty ``versions/`` (or its staging folders and lock):
    the start of a dataset whose first version is being written."""
    entries = list(root.iterdir())
    return all(p.name == VERSIONS and p.is_dir() and not p.is_symlink() and
               all(q.name.startswith(".") for q in p.iterdir()) for p in entries)


@contextlib.contextmanager
def _commit_lock(root: Path) -> Iterator[None]:
    """One writer at a time numbers and renames its version and moves ``LATEST``: writers
    started at the same instant get v0001, v0002, ... instead of racing for one name."""
    import fcntl

    with (root / VERSIONS / ".lock").open("a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


@contextlib.contextmanager
def _staging(root: Path) -> Iterator[Path]:
    (root / VERSIONS).mkdir(parents=True, exist_ok=True)
    remove_stale_staging(root)
    tmp = Path(tempfile.mkdtemp(prefix=f".staging-{os.getpid()}-", dir=root / VERSIONS))
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_version(root: Path, build: Callable[[Path], dict[str, Any] | None], kind: str,
                  command: str = "", parent: str | None = "latest") -> Version:
    """Make a new version: ``build(folder)`` writes the files; its return joins the manifest.

    ``parent="latest"`` records the current latest version (if any) as the parent. When the
    files equal the newest version's (same content hash), no version is added: that one is
    returned (and named by ``LATEST``), so an identical rerun changes nothing.
    """
    root = Path(root)
    check_dataset_target(root, kind)
    with _staging(root) as tmp:
        extra = build(tmp) or {}
        files = file_records(tmp)
        if not files:
            raise DatasetError(f"{root}: refusing to write an empty version")
        with _commit_lock(root):
            check_dataset_target(root, kind)  # another writer may have made it another kind
            names = version_names(root)
            if names:  # an identical rerun adds no version: the newest one is the same data
                newest = read_manifest(root, names[-1])
                if newest.get("content_hash") == content_hash(files) and newest.get("kind") == kind:
                    atomic_write(root / LATEST, names[-1] + "\n")
                    return Version(root, names[-1], newest)
            number = int(names[-1][1:]) + 1 if names else 1
            name = f"v{number:04d}"
            manifest = _commit(root, tmp, name, names[-1] if names and parent == "latest"
                               else (None if parent == "latest" else parent),
                               kind, command, files, extra)
    return Version(root, name, manifest)


def _commit(root: Path, tmp: Path, name: str, parent: str | None, kind: str, command: str,
            files: dict[str, dict[str, Any]], extra: dict[str, Any]) -> dict[str, Any]:
    """Write the manifest into the staged version, fsync it, rename it to ``name`` and point
    ``LATEST`` at it (under the commit lock)."""
    manifest = {
        "version": name, "parent": parent, "kind": kind, "command": command,
        "enquery_version": __version__,
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "files": files, "content_hash": content_hash(files), **extra,
    }
    (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    for p in tmp.rglob("*"):
        if p.is_file():
            with p.open("rb") as f:
                os.fsync(f.fileno())
    tmp.chmod(0o755)
    final = root / VERSIONS / name
    tmp.rename(final)  # fails if another writer took the name: never overwrites
    WRITTEN.add(final.resolve())
    fsync_dir(root / VERSIONS)
    atomic_write(root / LATEST, name + "\n")
    return manifest
