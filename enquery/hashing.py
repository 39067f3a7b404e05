"""Content hashes of files and folders (the keys of resumable stages and cells).

A folder's hash covers the relative path and bytes of every file in it, so it does not depend on
where the folder lies: a run folder copied elsewhere keeps its keys.
"""

from __future__ import annotations

import hashlib
import json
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


def json_hash(value: Any) -> str:
    """SHA-256 of a JSON-able value in canonical form (sorted keys)."""
    blob = json.dumps(value, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()
