"""Get the shipped artefacts (``cards/`` and ``datasets/``) beside an installed package.

A wheel holds the code only; the trained policies, reward models and published datasets live in
the repository. ``enquery artefacts --from SOURCE --to DIR`` copies them from a checkout or
from the source distribution (``enquery-X.tar.gz``, which carries them), checks every dataset
version against its manifest, and says how to point ``ENQUERY_HOME`` at DIR.
"""

from __future__ import annotations

import shutil
import tarfile
import tempfile
import zlib
from pathlib import Path, PurePosixPath

from enquery.checkpoints.folder import atomic_folder
from enquery.datasets.versions import dataset_problems, version_names
from enquery.errors import InvalidInputError
from enquery.limits import limit

PARTS = ("cards", "datasets")
HOME_KIND = "enquery-home"


# The shipped artefacts are ~65 MB in ~500 files: bounds far above that, and far below what a
# crafted archive (a tar bomb) would unpack. ENQUERY_LIMIT_ARCHIVE_BYTES / _ARCHIVE_MEMBERS
# raise them (enquery.limits).
ARCHIVE_BYTES = "archive_bytes"
ARCHIVE_MEMBERS = "archive_members"


def _members(archive: tarfile.TarFile, name: str) -> tuple[str, list[tarfile.TarInfo]]:
    """The archive's top folder and its regular files under cards/ and datasets/ (no links,
    no absolute paths, nothing that climbs out, within the size and count bounds); ``name``
    names the archive in errors."""
    tops = {PurePosixPath(m.name).parts[0] for m in archive.getmembers() if m.name}
    if len(tops) != 1:
        raise InvalidInputError(f"{name}: expected one top folder, found {sorted(tops)[:3]}")
    top = tops.pop()
    chosen = []
    for m in archive.getmembers():
        parts = PurePosixPath(m.name).parts
        if len(parts) < 3 or parts[1] not in PARTS:
            continue
        if m.name.startswith("/") or ".." in parts:
            raise InvalidInputError(f"{name}: member {m.name!r} points outside the archive")
        if m.isfile():
            chosen.append(m)
        elif not m.isdir():
            raise InvalidInputError(f"{name}: member {m.name!r} is a link or a device; "
                                    "refusing the archive")
    total, most, count = sum(m.size for m in chosen), limit(ARCHIVE_BYTES), limit(ARCHIVE_MEMBERS)
    if count is not None and len(chosen) > count:
        raise InvalidInputError(f"{name}: {len(chosen):,} files, above the bound {count:,}; "
                                "set ENQUERY_LIMIT_ARCHIVE_MEMBERS to allow more")
    if most is not None and total > most:
        raise InvalidInputError(f"{name}: would unpack {total:,} bytes, above the bound "
                                f"{most:,}; set ENQUERY_LIMIT_ARCHIVE_BYTES to allow more")
    return top, chosen


def _copy_regular(source: Path, target: Path) -> None:
    """Copy the tree ``source`` to ``target``: folders and regular files only. A link (to a
    file outside, or a loop) or a device is refused, naming it; nothing is followed."""
    count, most = 0, limit(ARCHIVE_MEMBERS)
    target.mkdir()
    for path in sorted(source.rglob("*")):
        rel = path.relative_to(source)
        if path.is_symlink() or not (path.is_dir() or path.is_file()):
            raise InvalidInputError(f"{path}: is a link or not a regular file; the artefacts "
                                    "are copied as regular files only")
        if path.is_dir():
            (target / rel).mkdir(exist_ok=True)
            continue
        count += 1
        if most is not None and count > most:
            raise InvalidInputError(f"{source}: more than {most:,} files; set "
                                    "ENQUERY_LIMIT_ARCHIVE_MEMBERS to allow more")
        shutil.copy2(path, target / rel, follow_symlinks=False)


def fetch_artefacts(source: Path, target: Path) -> list[str]:
    """Copy ``cards/`` and ``datasets/`` from ``source`` (a checkout or an sdist ``.tar.gz``)
    into the new folder ``target``, atomically; returns the dataset names verified."""
    source, target = Path(source), Path(target)
    if target.is_symlink():
        raise InvalidInputError(f"{target}: is a symbolic link; choose a new folder")
    if target.exists() and any(target.iterdir()):
        raise InvalidInputError(f"{target}: exists and is not empty; choose a new folder")
    if source.is_dir() and target.absolute().resolve().is_relative_to(source.resolve()):
        raise InvalidInputError(f"{target}: lies inside --from {source}; choose a folder "
                                "outside it")
    with atomic_folder(target, kind=HOME_KIND) as tmp:
        if source.is_dir():
            for part in PARTS:
                if not (source / part).is_dir():
                    raise InvalidInputError(f"{source}: holds no {part}/ (not an enquery checkout)")
                if (source / part).is_symlink():
                    raise InvalidInputError(f"{source / part}: is a symbolic link; the "
                                            "artefacts are copied as regular files only")
                _copy_regular(source / part, tmp / part)
        elif source.is_file() and tarfile.is_tarfile(source):
            try:
                with tarfile.open(source) as archive, tempfile.TemporaryDirectory() as scratch:
                    top, members = _members(archive, str(source))
                    if not members:
                        raise InvalidInputError(f"{source}: holds no cards/ or datasets/ (an "
                                                "sdist built with MANIFEST.in's grafts carries "
                                                "them)")
                    archive.extractall(scratch, members=members, filter="data")
                    for part in PARTS:
                        shutil.move(str(Path(scratch) / top / part), tmp / part)
            except (tarfile.TarError, EOFError, zlib.error) as exc:
                raise InvalidInputError(f"{source}: a damaged or truncated archive ({exc})") from None
        else:
            raise InvalidInputError(f"{source}: neither an enquery checkout nor a .tar.gz source "
                                    "distribution")
        verified = []
        for dataset in sorted((tmp / "datasets").iterdir()):
            if version_names(dataset):
                problems = dataset_problems(dataset)
                if problems:
                    raise InvalidInputError(f"{source}: dataset {dataset.name} does not verify "
                                            f"({problems[0]})")
                verified.append(dataset.name)
        (tmp / "config.json").write_text(f'{{"kind": "{HOME_KIND}"}}\n')
    return verified
