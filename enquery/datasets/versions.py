"""Versioned, immutable dataset snapshots with content-hash manifests.

A dataset is a folder::

    DATASET/
      LATEST                  name of the newest version (replaced atomically)
      versions/v0001/         one immutable snapshot: the dataset's files + manifest.json
      versions/v0002/ ...

Every write builds the new version in a hidden temporary folder beside the others, fsyncs it
and renames it into place, so a reader never sees a partial version and a crash or kill never
touches older ones. ``manifest.json`` records the version, its parent, the creating command,
the enquery version, and the SHA-256 of every file; ``content_hash`` covers the files only (not
the time or command), so the same inputs give the same hash.

Reading and checking versions is here; making them is in :mod:`enquery.datasets.version_write`.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from enquery.datasets.arrow import DatasetError
from enquery.hashing import file_sha256

MANIFEST = "manifest.json"
LATEST = "LATEST"
VERSIONS = "versions"
_NAME = re.compile(r"^v(\d{4,})$")
# Every version this process committed: a failed command removes the folders it created only
# when no other writer's version is inside (the CLI's clean-up, enquery.cli.common._remove).
WRITTEN: set[Path] = set()


@dataclass(frozen=True)
class Version:
    """One immutable version of a dataset: its folder, name and manifest."""
    root: Path  # the dataset folder
    name: str  # e.g. "v0003"
    manifest: dict[str, Any]

    @property
    def path(self) -> Path:
        """The version's folder, ``ROOT/versions/vNNNN``."""
        return self.root / VERSIONS / self.name

    @property
    def content_hash(self) -> str:
        """SHA-256 over the version's file names and contents (not its time or command)."""
        return str(self.manifest["content_hash"])

    def file(self, relative: str) -> Path:
        """A file of the version by its path relative to the version folder."""
        return self.path / relative


def parse_ref(spec: str | Path) -> tuple[Path, str | None]:
    """``DATASET`` or ``DATASET@vNNNN`` -> (folder, pinned version or None for the latest)."""
    path, _, version = str(spec).partition("@")
    if version and not _NAME.match(version):
        raise DatasetError(f"{spec}: {version!r} is not a version name (expected e.g. v0001)")
    return Path(path), version or None


def file_records(folder: Path) -> dict[str, dict[str, Any]]:
    """Every plain file under ``folder`` but the manifest: relative path -> size and SHA-256."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and not p.is_symlink() and p.name != MANIFEST:
            out[p.relative_to(folder).as_posix()] = {"sha256": file_sha256(p), "bytes": p.stat().st_size}
    return out


def foreign_versions(folder: Path) -> list[Path]:
    """Dataset versions anywhere under ``folder`` that this process did not write."""
    found = [p for p in Path(folder).rglob("v[0-9][0-9][0-9][0-9]*")
             if p.parent.name == VERSIONS and p.is_dir() and _NAME.match(p.name)]
    return [p for p in found if p.resolve() not in WRITTEN]


def _link_problems(root: Path, name: str) -> list[str]:
    """Links in a version: the version folder, or any file or folder in it, that is a symbolic
    link, or resolves outside the version. Readers and ``verify`` refuse them alike (a file
    linked to /etc/passwd with a rehashed manifest is not the dataset's data)."""
    folder = Path(root) / VERSIONS / name
    if (Path(root) / VERSIONS).is_symlink() or folder.is_symlink():
        return [f"{folder}: is a symbolic link; a dataset version must be a real folder"]
    inside = folder.resolve()
    problems = []
    for p in sorted(folder.rglob("*")):
        if p.is_symlink():
            problems.append(f"{p}: is a symbolic link; a dataset version holds only its own "
                            "files")
        elif not p.resolve().is_relative_to(inside):
            problems.append(f"{p}: resolves outside its version folder")
    return problems


def content_hash(files: dict[str, dict[str, Any]]) -> str:
    """The content hash of a manifest's file table (names and SHA-256s, sorted)."""
    h = hashlib.sha256()
    for rel in sorted(files):
        h.update(f"{rel}\0{files[rel]['sha256']}\n".encode())
    return h.hexdigest()


def fsync_dir(path: Path) -> None:
    """Flush a folder's entries (a rename into it) to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def version_names(root: Path) -> list[str]:
    """The version folders of a dataset, oldest first (empty when there are none)."""
    folder = Path(root) / VERSIONS
    if not folder.is_dir():
        return []
    names = [p.name for p in folder.iterdir() if p.is_dir() and _NAME.match(p.name)]
    return sorted(names, key=lambda n: int(n[1:]))


def read_manifest(root: Path, name: str) -> dict[str, Any]:
    """Version ``name``'s manifest, checked; a clear error for a missing or broken one."""
    path = Path(root) / VERSIONS / name / MANIFEST
    if not path.is_file():
        raise DatasetError(f"{path}: missing; not a dataset version")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(manifest, dict) or manifest.get("version") != name:
        raise DatasetError(f"{path}: manifest does not describe version {name}")
    problem = _manifest_problem(manifest)
    if problem:
        raise DatasetError(f"{path}: {problem}")
    return manifest


def _manifest_problem(manifest: dict[str, Any]) -> str | None:
    """What is wrong with a manifest's structure (None: nothing)."""
    if not isinstance(manifest.get("kind"), str):
        return "no dataset 'kind'"
    if not isinstance(manifest.get("content_hash"), str):
        return "no 'content_hash'"
    files = manifest.get("files")
    if not isinstance(files, dict) or not files:
        return "no 'files' table (file name -> sha256 and bytes)"
    for rel, entry in files.items():
        parts = Path(rel).parts
        if Path(rel).is_absolute() or ".." in parts or not parts:
            return f"file name {rel!r} points outside the version folder"
        if (not isinstance(entry, dict) or not isinstance(entry.get("sha256"), str)
                or not isinstance(entry.get("bytes"), int)):
            return f"files[{rel!r}] needs a 'sha256' string and a 'bytes' integer"
    return None


_LATEST_MAX_BYTES = 64


def _latest_name(root: Path, names: list[str]) -> str:
    """The version ``LATEST`` names (the newest one when there is no ``LATEST``). ``LATEST``
    must be a small regular file (not a link: a link to /dev/zero or a secret is not read)."""
    latest = root / LATEST
    if not latest.exists() and not latest.is_symlink():
        return names[-1]
    if latest.is_symlink() or not latest.is_file():
        raise DatasetError(f"{latest}: not a regular file (a link or a device); it must hold a "
                           f"version name; pin a version with {root}@{names[-1]}")
    if latest.stat().st_size > _LATEST_MAX_BYTES:
        raise DatasetError(f"{latest}: {latest.stat().st_size} bytes, not a version name "
                           f"(at most {_LATEST_MAX_BYTES} bytes); pin a version with "
                           f"{root}@{names[-1]}")
    try:
        name = latest.read_bytes()[:_LATEST_MAX_BYTES].decode("ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{latest}: unreadable or not text ({type(exc).__name__})") from exc
    if not _NAME.match(name):
        shown = name if len(name) <= 20 else name[:20] + "..."
        raise DatasetError(f"{latest}: {shown!r} is not a version name (expected e.g. v0001); "
                           f"pin a version with {root}@{names[-1]}")
    if name not in names:
        raise DatasetError(f"{latest}: names {name}, which is not among the versions {names}")
    return name


def latest_name(root: Path) -> str:
    """The version a reader of ``root`` without a pin opens (``LATEST`` checked as readers do)."""
    names = version_names(root)
    if not names:
        raise DatasetError(f"{root}: holds no dataset versions")
    return _latest_name(Path(root), names)


# sha256 of files already checked in this process, by (path, size, mtime, inode): a version
# read several times (a buffer read by every run of a table) is hashed once.
_CHECKED: dict[tuple[str, int, int, int], str] = {}


def _checked_sha256(path: Path) -> str:
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ino)
    if key not in _CHECKED:
        _CHECKED[key] = file_sha256(path)
    return _CHECKED[key]


def open_version(root: Path, version: str | None = None, verify: bool = True) -> Version:
    """The pinned ``version`` (e.g. "v0002"), or the one ``LATEST`` names. Every listed file is
    checked against the manifest's size and SHA-256 (``verify=False``: sizes only, for listing):
    a reader never decodes bytes the manifest does not vouch for."""
    root = Path(root)
    names = version_names(root)
    if not names:
        what = "does not exist" if not root.exists() else "is not a versioned dataset"
        raise DatasetError(f"{root}: {what} (expected {root / VERSIONS}/v0001/...)")
    if version is None:
        version = _latest_name(root, names)
    if version not in names:
        raise DatasetError(f"{root}: no version {version!r}; versions are {names}")
    links = _link_problems(root, version)
    if links:
        raise DatasetError(links[0])
    manifest = read_manifest(root, version)
    for rel, entry in manifest["files"].items():
        path = root / VERSIONS / version / rel
        if not path.is_file():
            raise DatasetError(f"{path}: listed in the manifest but missing")
        if path.stat().st_size != entry["bytes"]:
            raise DatasetError(f"{path}: {path.stat().st_size} bytes, the manifest says "
                               f"{entry['bytes']} (truncated or replaced)")
        if verify and _checked_sha256(path) != entry["sha256"]:
            raise DatasetError(f"{path}: content differs from the manifest's sha256 (corrupt or "
                               "edited); `enquery datasets verify` lists every problem")
    if content_hash(manifest["files"]) != manifest["content_hash"]:
        raise DatasetError(f"{root / VERSIONS / version / MANIFEST}: the content hash does not "
                           "match its file list")
    return Version(root, version, manifest)


def verify_version(version: Version) -> list[str]:
    """Every problem of a version: missing, extra or changed files, a wrong content hash."""
    problems = _link_problems(version.root, version.name)
    actual = file_records(version.path)
    listed = version.manifest["files"]
    for rel in sorted(set(listed) - set(actual)):
        problems.append(f"{version.path / rel}: missing")
    for rel in sorted(set(actual) - set(listed)):
        problems.append(f"{version.path / rel}: not in the manifest")
    for rel in sorted(set(listed) & set(actual)):
        if listed[rel]["sha256"] != actual[rel]["sha256"]:
            problems.append(f"{version.path / rel}: content differs from the manifest's sha256")
    if content_hash(listed) != version.manifest["content_hash"]:
        problems.append(f"{version.path / MANIFEST}: content_hash does not match its file list")
    return problems


def dataset_problems(root: Path) -> list[str]:
    """Every problem of a dataset folder: no versions, a ``LATEST`` that names nothing, and each
    version's own problems (see ``verify_version``)."""
    root = Path(root)
    names = version_names(root)
    if not names:
        what = "does not exist" if not root.exists() else "holds no dataset versions"
        return [f"{root}: {what} (expected {root / VERSIONS}/v0001/...)"]
    problems = []
    try:
        _latest_name(root, names)
    except DatasetError as exc:
        problems.append(str(exc))
    for name in names:
        try:
            version = Version(root, name, read_manifest(root, name))
        except DatasetError as exc:
            problems.append(str(exc))
            continue
        problems += verify_version(version)
        for key, value in version.manifest.items():
            if is_reference(value):
                try:
                    open_reference(version, key)
                except DatasetError as exc:
                    problems.append(str(exc))
    return problems


REFERENCE_KEYS = ("path", "version", "content_hash")


def reference(target: Version, owner_root: Path) -> dict[str, str]:
    """How a dataset names another one's version: path relative to itself, name, hash."""
    return {"path": os.path.relpath(Path(target.root).resolve(), Path(owner_root).resolve()),
            "version": target.name, "content_hash": target.content_hash}


def is_reference(value: Any) -> bool:
    """Whether a manifest value names another dataset's version (path, version, content hash)."""
    return isinstance(value, dict) and set(REFERENCE_KEYS) <= set(value)


def open_reference(owner: Version, key: str, what: str | None = None) -> Version:
    """The version that ``owner``'s manifest names under ``key`` (a query dataset's pool, a
    label dataset's queries), opened and hash-checked: the one code path of readers and of
    ``datasets verify``."""
    what = what or key
    ref = owner.manifest.get(key)
    if not (isinstance(ref, dict) and all(isinstance(ref.get(k), str) for k in REFERENCE_KEYS)):
        raise DatasetError(f"{owner.path / MANIFEST}: no valid reference to its {what} "
                           "(needs path, version and content_hash)")
    path = (owner.root / ref["path"]).resolve()
    try:
        target = open_version(path, ref["version"])
    except DatasetError as exc:
        raise DatasetError(f"{owner.path / MANIFEST}: its {what} {ref['path']}@"
                           f"{ref['version']} cannot be opened ({exc})") from exc
    if target.content_hash != ref["content_hash"]:
        raise DatasetError(f"{owner.path / MANIFEST}: references {what} "
                           f"{ref['path']}@{ref['version']} with content hash "
                           f"{ref['content_hash'][:12]}, found {target.content_hash[:12]}")
    return target
