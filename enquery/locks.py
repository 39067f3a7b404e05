"""One writer per run folder, experiment folder and labelling journal: an exclusive ``flock``
held until the process ends.

A second enquery command on the same folder or journal is refused at once with one line that
names the holder's PID; nothing of the first is touched. The lock is the kernel's, so a
holder killed with SIGKILL releases it, and nothing stale is left to clean up. Within one
process the lock is re-entrant (a resumed run in the same interpreter takes it again).
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from typing import IO

from enquery.errors import InvalidInputError

LOCK_FILE = ".enquery.lock"  # inside a run or experiment folder
# lock path -> (its open file, what it guards), for the life of the process
_HELD: dict[str, tuple[IO[str], Path]] = {}


def hold(lock_path: Path, subject: Path, what: str) -> None:
    """Take the exclusive lock at ``lock_path`` for ``subject`` (a folder or a journal) until
    the process ends; another process holding it: :class:`InvalidInputError` naming its PID."""
    lock_path = Path(lock_path)
    key = str(lock_path.absolute())
    if key in _HELD:
        return
    if lock_path.is_symlink():
        raise InvalidInputError(f"{lock_path}: is a symbolic link, not enquery's lock file")
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    handle = lock_path.open("a+")
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "unknown"
        handle.close()
        raise InvalidInputError(
            f"{subject}: {what} is in use by another enquery command (PID {holder}); wait "
            "for it to finish, or choose another output") from None
    try:
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
    except OSError:  # a full disk: give the lock back, leave no lock file, say why
        fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
        handle.close()
        lock_path.unlink(missing_ok=True)
        raise
    _HELD[key] = (handle, Path(subject))


def hold_folder(folder: Path, what: str = "this run folder") -> None:
    """:func:`hold` on ``FOLDER/.enquery.lock``."""
    hold(Path(folder) / LOCK_FILE, Path(folder), what)


def hold_journal(journal: Path) -> None:
    """:func:`hold` on ``.JOURNAL.lock`` beside a labelling journal."""
    journal = Path(journal)
    hold(journal.with_name(f".{journal.name}.lock"), journal, "this labelling journal")


def _locked_by_another(lock_path: Path) -> bool:
    if str(lock_path.absolute()) in _HELD or not lock_path.is_file() or lock_path.is_symlink():
        return False
    with lock_path.open("a+") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
    return False


def held_elsewhere(path: Path) -> bool:
    """Whether another process holds a lock of enquery's on ``path`` now: a folder's (at its
    top: a run folder's, or a journal's in it) or a journal file's (beside it). A clean-up
    after a failed start must not remove what a concurrent command is writing."""
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        return any(_locked_by_another(lock) for lock in path.glob(".*.lock"))
    return _locked_by_another(path.with_name(f".{path.name}.lock"))


def release_orphans() -> None:
    """Release and remove this process's locks whose folder or journal is gone (a command that
    failed at its start and whose outputs were cleaned up leaves no lock file behind)."""
    for key, (handle, subject) in list(_HELD.items()):
        if not subject.exists():
            Path(key).unlink(missing_ok=True)
            handle.close()
            del _HELD[key]
