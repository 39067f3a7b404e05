"""Content hashes of files and folders (the keys of resumable stages and cells).

A folder's hash covers the relative path and bytes of every file in it, so it does not depend on
where the folder lies: a run folder copied elsewhere keeps its keys.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

_IGNORED = (".tmp", ".lock")


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def tree_hash(path: Path) -> str:
    """SHA-256 of a file, or of a folder's files (relative paths and contents); "missing" for a
    path that does not exist. Hidden temporary files (``.x.tmp``) are left out."""
    path = Path(path)
    if path.is_file():
        return file_sha256(path)
    if not path.is_dir():
        return "missing"
    h = hashlib.sha256()
    for p in sorted(path.rglob("*")):
        if p.is_file() and not (p.name.startswith(".") and p.name.endswith(_IGNORED)):
            h.update(f"{p.relative_to(path).as_posix()}\0{file_sha256(p)}\n".encode())
    return h.hexdigest()


CARD = "README.md"


def artefact_hash(path: Path) -> str:
    """What a lineage record names: :func:`tree_hash` of an artefact folder without its cards
    (every ``README.md``, an ensemble's members' included), so that re-rendering a card
    (documentation) leaves the hashes of the records made from the artefact true; a file: its
    SHA-256."""
    path = Path(path)
    if not path.is_dir():
        return tree_hash(path)
    h = hashlib.sha256()
    for p in sorted(path.rglob("*")):
        rel = p.relative_to(path).as_posix()
        if p.is_file() and p.name != CARD and not (p.name.startswith(".") and p.name.endswith(_IGNORED)):
            h.update(f"{rel}\0{file_sha256(p)}\n".encode())
    return h.hexdigest()


def json_hash(value: Any) -> str:
    """SHA-256 of a JSON-able value in canonical form (sorted keys)."""
    blob = json.dumps(value, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()


_PLAIN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*(\.[A-Za-z0-9_-]+)*")


def slug(text: str, limit: int = 40) -> str:
    """A file-name part made from ``text`` (a teacher spec, a user's name): a plain name
    (letters, digits, ``_``, ``-``, inner dots) stays as it is; anything else (a path, a
    ``file.py:function``, ``..``) becomes its safe characters plus 8 hex digits of its hash,
    so it can never leave the folder it is joined to."""
    if _PLAIN.fullmatch(text) and len(text) <= limit:
        return text
    safe = re.sub(r"[^A-Za-z0-9_-]+", "-", text).strip("-")[-limit:].strip("-") or "x"
    return f"{safe}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"
