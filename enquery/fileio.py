"""Atomic file writes: a reader (or a crash) sees the old file or the new one, never half."""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

from enquery.errors import InvalidInputError


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a hidden temporary path beside ``path`` (same suffix, for writers that read it);
    when the block ends normally it is fsynced and renamed onto ``path``, else removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Unique per writer: two processes replacing one file never share a temporary.
    tmp = path.with_name(f".{path.stem}.{os.getpid()}-{secrets.token_hex(4)}.tmp{path.suffix}")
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


# What enquery writes as a single file, by kind, and how it recognises its own: JSON outputs
# carry {"kind": KIND} at the top level, PNG figures a tEXt "Software" chunk naming the kind,
# rerun recordings an application id starting with "enquery" in their first bytes.
FILE_KINDS = {"evaluation": ".json", "scores": ".json", "stream-plot": ".png",
              "recording": ".rrd"}
PNG_SOFTWARE = "enquery"  # the tEXt Software chunk of a figure: "enquery <kind>"
_SNIFF_BYTES = 1 << 20


def png_software(kind: str) -> dict[str, str]:
    """``savefig(metadata=...)`` that marks a PNG as enquery's figure of ``kind``."""
    return {"Software": f"{PNG_SOFTWARE} {kind}"}


def _png_text(data: bytes) -> dict[str, str]:
    import struct

    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        return {}
    out, i = {}, 8
    while i + 8 <= len(data):
        (length,), tag = struct.unpack(">I", data[i:i + 4]), data[i + 4:i + 8]
        body = data[i + 8:i + 8 + length]
        if tag == b"tEXt" and b"\x00" in body:
            key, value = body.split(b"\x00", 1)
            out[key.decode("latin-1")] = value.decode("latin-1")
        if tag in (b"IDAT", b"IEND"):
            break
        i += 12 + length
    return out


def file_kind(path: Path) -> str | None:
    """The kind of single-file output enquery wrote at ``path``, or None (a user's file, a
    symlink, something unreadable). Never raises."""
    import json

    path = Path(path)
    try:
        if path.is_symlink() or not path.is_file():
            return None
        with path.open("rb") as f:
            head = f.read(_SNIFF_BYTES)
        if head.startswith(b"RRF2"):
            return "recording" if b"enquery" in head[:512] else None
        if head.startswith(b"\x89PNG"):
            software = _png_text(head).get("Software", "")
            kind = software.removeprefix(PNG_SOFTWARE + " ")
            return kind if software.startswith(PNG_SOFTWARE + " ") and kind in FILE_KINDS else None
        if path.stat().st_size > 256 * _SNIFF_BYTES:
            return None
        value = json.loads(path.read_bytes())
        found = value.get("kind") if isinstance(value, dict) else None
        return found if isinstance(found, str) and found in FILE_KINDS else None
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return None


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
        return True
    except (ValueError, OSError):
        return False


def check_output_file(path: Path, kind: str | None = None, overwrite: bool = False,
                      inputs: tuple[Path, ...] = ()) -> None:
    """Refuse, before the work, an output *file* that enquery may not write.

    The rule (the same as for folders): a new path, or with ``overwrite`` a file enquery
    wrote itself of the same ``kind``; never a symlink, a folder, a place that cannot be
    written, or a path inside one of the command's ``inputs``."""
    path = Path(path)
    problem = unwritable(path)
    if problem:
        raise InvalidInputError(problem)
    if path.is_symlink():
        raise InvalidInputError(f"{path}: is a symbolic link; enquery writes outputs only to a "
                                "new path or over a file it wrote; choose another path")
    if path.is_dir():
        raise InvalidInputError(f"{path}: is a folder; name the file to write")
    for source in inputs:
        if source is not None and _inside(path, Path(source)):
            raise InvalidInputError(f"{path}: is (inside) {source}, an input of this command; "
                                    "enquery never writes over its inputs; choose another path")
    if kind is None or not path.exists():
        return
    found = file_kind(path)
    if found != kind:
        what = f"a {found!r} output" if found else "a file enquery did not write"
        raise InvalidInputError(f"{path}: exists and is {what}; enquery writes its {kind!r} "
                                "output only to a new path or over one it wrote; choose another "
                                "path")
    if not overwrite:
        raise InvalidInputError(f"{path}: already holds enquery's {kind!r} output; pass "
                                "--overwrite to replace it")
