"""Reading and writing checkpoint folders atomically, with errors that name the file."""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from enquery.errors import InvalidInputError
from enquery.fileio import atomic_write, unwritable
from enquery.hashing import file_sha256
from enquery.locks import LOCK_FILE, hold_folder

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
CARD_FILE = "README.md"
FORMAT_VERSION = 1


class CheckpointError(InvalidInputError):
    """A checkpoint folder is missing, incomplete, corrupt or for another model."""


def _fsync_tree(path: Path) -> None:
    for p in sorted(path.rglob("*")):
        if p.is_file():
            with p.open("rb") as f:
                os.fsync(f.fileno())
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


STATE_FILE = "progress.json"  # the marker of a resumable training-state folder
RUN_MARKER = "enquery-run.json"  # the marker of a run folder (pipeline, training run, table)


def folder_kind(folder: Path) -> str | None:
    """What enquery wrote here: a checkpoint's ``kind``, ``"training-state"`` or a run folder's
    kind; None for anything else (a user's folder). Never raises."""
    folder = Path(folder)
    for name in (CONFIG_FILE, RUN_MARKER):
        try:
            kind = json.loads((folder / name).read_text()).get("kind")
        except (OSError, ValueError, AttributeError):
            continue
        if isinstance(kind, str):
            return kind
    return "training-state" if (folder / STATE_FILE).is_file() else None


WRITTEN_FILE = ".enquery-files.json"  # every file atomic_folder placed, with its SHA-256
_STANDARD_FILES = frozenset({CONFIG_FILE, WEIGHTS_FILE, CARD_FILE, WRITTEN_FILE})


def _files(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")
            if p.is_file() or p.is_symlink()}


def _written(folder: Path) -> dict[str, str]:
    """What ``.enquery-files.json`` says enquery placed, path -> SHA-256 ({} for the old list
    form without hashes, a missing or a linked list): a hint, never permission by itself."""
    listing = folder / WRITTEN_FILE
    if listing.is_symlink() or not listing.is_file():
        return {}
    try:
        data = json.loads(listing.read_text())
    except (OSError, ValueError):
        return {}
    files = data.get("files") if isinstance(data, dict) else None
    if not isinstance(files, dict):
        return {}
    return {k: v for k, v in files.items() if isinstance(k, str) and isinstance(v, str)}


def foreign_files(folder: Path, also_ours: set[str] | frozenset[str] = frozenset()) -> list[str]:
    """Files in an artefact folder that are not provably enquery's, which ``--overwrite`` must
    not delete (a user's notes, a ``.git`` folder, a figure dropped in). Provably enquery's:
    the standard names (``config.json``, ``model.safetensors``, ``README.md``, at the top or in
    a member folder), ``also_ours`` (what the new artefact writes in their place), and a file
    that ``.enquery-files.json`` lists with the very content enquery wrote (its SHA-256). A
    link is never enquery's, and nor is any other dot file."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    written = _written(folder)
    foreign = []
    for name in sorted(_files(folder)):
        path = folder / name
        if path.is_symlink():  # rglob does not descend into linked folders: they end here
            foreign.append(name)
            continue
        base, depth = name.rsplit("/", 1)[-1], name.count("/")
        if name in also_ours or (base in _STANDARD_FILES and depth <= 1):
            continue
        if name in written and not base.startswith(".") and file_sha256(path) == written[name]:
            continue
        foreign.append(name)
    return foreign


def _refuse_user_files(folder: Path, also_ours: set[str] | frozenset[str] = frozenset()) -> None:
    extra = foreign_files(folder, also_ours)
    if extra:
        shown = ", ".join(extra[:3]) + (f" and {len(extra) - 3} more" if len(extra) > 3 else "")
        raise CheckpointError(f"{folder}: also holds {shown}, which enquery did not write; "
                              "--overwrite replaces only enquery's files: move them or choose "
                              "another folder")


def _refuse_link(target: Path) -> None:
    """An output that is a symbolic link is refused: replacing it would write, or delete,
    wherever the link points."""
    if Path(target).is_symlink():
        raise CheckpointError(f"{target}: is a symbolic link; enquery writes an artefact only "
                              "to a real folder: choose another output path")


def _is_empty_dir(folder: Path) -> bool:
    """Empty, or holding nothing but enquery's lock file (a run that took its lock and stopped
    before writing anything)."""
    return folder.is_dir() and all(p.name == LOCK_FILE and p.is_file() and not p.is_symlink()
                                   for p in folder.iterdir())


def _refuse_foreign(folder: Path, kind: str, what_for: str) -> bool:
    """True when ``folder`` holds an artefact of ``kind``; False when it is missing or empty;
    otherwise (a file, a user's folder, another kind, a place that cannot be written) an
    error naming it."""
    _refuse_link(folder)
    problem = unwritable(folder)
    if problem:
        raise CheckpointError(problem)
    if not folder.exists() or _is_empty_dir(folder):
        return False
    if not folder.is_dir():
        raise CheckpointError(f"{folder}: exists and is not a folder; choose another output path")
    found = folder_kind(folder)
    if found != kind:
        what = f"a {found!r} artefact" if found else "files enquery did not write"
        raise CheckpointError(f"{folder}: holds {what}; enquery writes {what_for} only to a new "
                              "or empty folder or one of the same kind; choose another folder")
    return True


def check_target(target: Path, kind: str, overwrite: bool = False) -> None:
    """Refuse to write an artefact of ``kind`` to ``target`` unless that replaces nothing but an
    artefact of the same kind, and only with ``overwrite``. Call before the work starts."""
    if _refuse_foreign(Path(target), kind, f"a {kind!r}"):
        if not overwrite:
            raise CheckpointError(f"{target}: already holds a {kind!r}; pass --overwrite to "
                                  "replace it")
        _refuse_user_files(Path(target))


def _changes(old: Any, new: Any, prefix: str = "") -> list[str]:
    """Dotted names of the settings that differ, with their old and new values."""
    if isinstance(old, dict) and isinstance(new, dict):
        out: list[str] = []
        for k in sorted(set(old) | set(new), key=str):
            out += _changes(old.get(k), new.get(k), f"{prefix}{k}.")
        return out
    return [] if old == new else [f"{prefix.rstrip('.')} {old!r} -> {new!r}"]


def claim_run_folder(folder: Path, kind: str, settings: dict[str, Any] | None = None,
                     overwrite: bool = False) -> Path:
    """Create (or reopen) a run folder of ``kind``: a folder holding anything else is refused.

    ``settings`` (JSON-able) are recorded in the run marker. Reopening a run folder with other
    settings is refused unless ``overwrite`` (then the run's results are replaced stage by
    stage): running the same command again resumes, a changed command never silently
    replaces what a finished run wrote."""
    folder = Path(folder)
    record: dict[str, Any] = {"kind": kind}
    _refuse_foreign(folder, kind, f"a {kind!r} run folder")  # before anything is created
    folder.mkdir(parents=True, exist_ok=True)
    hold_folder(folder)  # one writer: a second command on this folder is refused here
    if _refuse_foreign(folder, kind, f"a {kind!r} run folder"):
        try:
            record = json.loads((folder / RUN_MARKER).read_text())
        except (OSError, ValueError):
            record = {"kind": kind}
        old = record.get("settings")
        if settings is not None and old is not None and not overwrite:
            changed = _changes(old, json.loads(json.dumps(settings, default=str)))
            if changed:
                more = f" and {len(changed) - 3} more" if len(changed) > 3 else ""
                raise CheckpointError(
                    f"{folder}: holds a {kind!r} run with other settings ({'; '.join(changed[:3])}"
                    f"{more}); pass --overwrite to rerun it with these (its results are "
                    "replaced), or choose another folder")
    folder.mkdir(parents=True, exist_ok=True)
    if settings is not None:
        record["settings"] = json.loads(json.dumps(settings, default=str))
    if settings is not None or not (folder / RUN_MARKER).exists():
        atomic_write(folder / RUN_MARKER, json.dumps(record, indent=1, sort_keys=True) + "\n")
    return folder


@contextlib.contextmanager
def atomic_folder(target: Path, kind: str | None = None) -> Iterator[Path]:
    """Yield a temporary folder beside ``target``; on success it replaces ``target`` whole.

    A crash or Ctrl-C inside the block leaves ``target`` as it was (the old checkpoint, or
    nothing) and removes the temporary folder. An existing ``target`` is replaced only when it
    is empty or an artefact of ``kind`` (whatever ``kind`` the new folder declares, when None):
    a user's folder is never deleted, nor a folder of the same kind holding a user's file
    (``foreign_files``). The files placed are listed in ``.enquery-files.json``.
    """
    target = Path(target)
    _refuse_link(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        yield tmp
        if target.exists() and not _is_empty_dir(target):
            expected = kind or folder_kind(tmp)
            if not target.is_dir() or folder_kind(target) != expected:
                raise CheckpointError(f"{target}: holds files enquery did not write (or another "
                                      f"kind of artefact than {expected!r}); not replaced")
            _refuse_user_files(target, _files(tmp))
        placed = {n: file_sha256(tmp / n) for n in sorted(_files(tmp)) if n != WRITTEN_FILE}
        (tmp / WRITTEN_FILE).write_text(json.dumps({"files": placed}, indent=0) + "\n")
        tmp.chmod(0o755)  # mkdtemp makes it private; a published checkpoint is readable
        _fsync_tree(tmp)
        if target.exists():
            # The old folder moves to a fresh name of enquery's own (made empty by mkdtemp, so
            # the rename replaces nothing of anyone's) and is removed from there.
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old",
                                        dir=target.parent))
            target.rename(old)
            tmp.rename(target)
            shutil.rmtree(old)
        else:
            tmp.rename(target)
    except SafetensorError as exc:  # its IO errors carry the OS's code in their text only
        shutil.rmtree(tmp, ignore_errors=True)
        code = re.search(r"(?:code: |os error )(\d+)", str(exc))
        if code:
            raise OSError(int(code.group(1)), os.strerror(int(code.group(1))),
                          str(target)) from exc
        raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def finite_json(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, inf) as None: standard JSON that any reader
    parses (Python's json would write the non-standard ``NaN``)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    return value


def write_checkpoint(target: Path, config: dict[str, Any], weights: dict[str, torch.Tensor],
                     card: str, extra_files: dict[str, bytes] | None = None) -> Path:
    """Write config.json + model.safetensors + README.md (+ extra files) atomically."""
    config = finite_json({"format_version": FORMAT_VERSION, **config})
    with atomic_folder(target, kind=config.get("kind")) as tmp:
        (tmp / CONFIG_FILE).write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
        save_file({k: v.detach().contiguous().cpu() for k, v in weights.items()},
                  str(tmp / WEIGHTS_FILE), metadata={"format": "pt"})
        (tmp / CARD_FILE).write_text(card)
        for name, data in (extra_files or {}).items():
            path = tmp / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
    return Path(target)


def read_config(folder: Path, kind: str | None = None) -> dict[str, Any]:
    """``config.json`` of a checkpoint; ``kind`` checks the model kind it declares."""
    folder = Path(folder)
    path = folder / CONFIG_FILE
    if not folder.is_dir():
        raise CheckpointError(f"{folder}: not a checkpoint folder (it does not exist)")
    if not path.is_file():
        raise CheckpointError(f"{path}: missing; a checkpoint needs {CONFIG_FILE}")
    try:
        config = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(config, dict):
        raise CheckpointError(f"{path}: expected a JSON object")
    if config.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: format_version {config.get('format_version')!r}, expected {FORMAT_VERSION}")
    if kind is not None and config.get("kind") != kind:
        raise CheckpointError(f"{path}: a {config.get('kind')!r} checkpoint, expected {kind!r}")
    return config


def read_weights(folder: Path) -> dict[str, torch.Tensor]:
    """The tensors of ``model.safetensors`` (safetensors never executes code)."""
    path = Path(folder) / WEIGHTS_FILE
    if not path.is_file():
        raise CheckpointError(f"{path}: missing; a checkpoint needs {WEIGHTS_FILE}")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: corrupt or truncated safetensors file ({exc})") from exc


def check_state_dict(path: Path, expected: dict[str, torch.Tensor],
                     found: dict[str, torch.Tensor]) -> None:
    """Raise naming ``path`` when ``found`` does not fit a module whose state is ``expected``."""
    missing = sorted(set(expected) - set(found))
    unexpected = sorted(set(found) - set(expected))
    if missing or unexpected:
        raise CheckpointError(
            f"{path}: weights do not fit the model in config.json "
            f"(missing {missing[:5]}, unexpected {unexpected[:5]})")
    for name, tensor in expected.items():
        if tuple(found[name].shape) != tuple(tensor.shape):
            raise CheckpointError(
                f"{path}: tensor {name!r} has shape {tuple(found[name].shape)}, the model in "
                f"config.json needs {tuple(tensor.shape)}")
