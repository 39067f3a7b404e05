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
from pathlib import Path, PurePosixPath

from enquery.checkpoints.folder import atomic_folder
from enquery.datasets.versions import dataset_problems, version_names
from enquery.errors import InvalidInputError

PARTS = ("cards", "datasets")
HOME_KIND = "enquery-home"


def _members(archive: tarfile.TarFile, name: str) -> tuple[str, list[tarfile.TarInfo]]:
    """The archive's top folder and its regular files under cards/ and datasets/ (no links,
    no absolute paths, nothing that climbs out); ``name`` names the archive in errors."""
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
    return top, chosen


def fetch_artefacts(source: Path, target: Path) -> list[str]:
    """Copy ``cards/`` and ``datasets/`` from ``source`` (a checkout or an sdist ``.tar.gz``)
    into the new folder ``target``, atomically; returns the dataset names verified."""
    source, target = Path(source), Path(target)
    if target.exists() and any(target.iterdir()):
        raise InvalidInputError(f"{target}: exists and is not empty; choose a new folder")
    with atomic_folder(target, kind=HOME_KIND) as tmp:
        if source.is_dir():
            for part in PARTS:
                if not (source / part).is_dir():
                    raise InvalidInputError(f"{source}: holds no {part}/ (not an enquery checkout)")
                shutil.copytree(source / part, tmp / part, symlinks=False)
        elif source.is_file() and tarfile.is_tarfile(source):
            with tarfile.open(source) as archive, tempfile.TemporaryDirectory() as scratch:
                top, members = _members(archive, str(source))
                if not members:
                    raise InvalidInputError(f"{source}: holds no cards/ or datasets/ (an sdist "
                                            "built with MANIFEST.in's grafts carries them)")
                archive.extractall(scratch, members=members, filter="data")
                for part in PARTS:
                    shutil.move(str(Path(scratch) / top / part), tmp / part)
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
