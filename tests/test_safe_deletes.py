"""--overwrite and clean-up delete only what is provably enquery's: a user's dot files, files a
forged or linked ``.enquery-files.json`` names, files inside member folders and a folder that
happens to have enquery's backup name all survive, and the command refuses naming the file."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import torch

from enquery.checkpoints.folder import (
    WRITTEN_FILE,
    CheckpointError,
    check_target,
    foreign_files,
    write_checkpoint,
)

KIND = {"kind": "test-artefact"}


def _write(folder: Path, extra: dict[str, bytes] | None = None) -> None:
    write_checkpoint(folder, KIND, {"w": torch.zeros(2)}, "card", extra_files=extra)


def _tree(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and not p.is_symlink()}


@pytest.mark.parametrize("users", ["notes.txt", ".mynotes", ".git/config", "member_0/notes.txt",
                                   "data/thesis.tex"])
def test_a_users_file_anywhere_makes_overwrite_refuse(tmp_path, users):
    _write(tmp_path / "m")
    (tmp_path / "m" / users).parent.mkdir(parents=True, exist_ok=True)
    (tmp_path / "m" / users).write_text("mine")
    before = _tree(tmp_path)
    with pytest.raises(CheckpointError, match=users.replace(".", r"\.")):
        check_target(tmp_path / "m", "test-artefact", overwrite=True)
    with pytest.raises(CheckpointError, match=users.replace(".", r"\.")):
        _write(tmp_path / "m")
    assert _tree(tmp_path) == before


@pytest.mark.parametrize("listing", [
    ["notes.txt", "data/thesis.tex"],                             # the old form: names only
    {"files": {"notes.txt": "0" * 64, "data/thesis.tex": "0" * 64}},  # hashes that do not match
])
def test_a_forged_file_list_is_not_permission(tmp_path, listing):
    _write(tmp_path / "m")
    (tmp_path / "m" / "data").mkdir()
    (tmp_path / "m" / "notes.txt").write_text("mine")
    (tmp_path / "m" / "data" / "thesis.tex").write_text("mine too")
    (tmp_path / "m" / WRITTEN_FILE).write_text(json.dumps(listing))
    assert foreign_files(tmp_path / "m") == ["data/thesis.tex", "notes.txt"]
    with pytest.raises(CheckpointError, match=r"notes\.txt"):
        _write(tmp_path / "m")
    assert (tmp_path / "m" / "notes.txt").read_text() == "mine"


def test_a_linked_file_list_is_not_read(tmp_path):
    _write(tmp_path / "m")
    (tmp_path / "m" / "notes.txt").write_text("mine")
    elsewhere = tmp_path / "list.json"
    elsewhere.write_text(json.dumps({"files": {
        "notes.txt": hashlib.sha256(b"mine").hexdigest()}}))
    (tmp_path / "m" / WRITTEN_FILE).unlink()
    (tmp_path / "m" / WRITTEN_FILE).symlink_to(elsewhere)
    assert "notes.txt" in foreign_files(tmp_path / "m")


def test_overwrite_replaces_what_enquery_wrote_and_keeps_a_users_backup_named_folder(tmp_path):
    _write(tmp_path / "rm", {"evaluation.json": b"{}"})
    backup = tmp_path / ".rm.old"  # the name enquery once used for its own backup
    backup.mkdir()
    (backup / "notes.txt").write_text("mine")
    check_target(tmp_path / "rm", "test-artefact", overwrite=True)
    _write(tmp_path / "rm", {"evaluation.json": b'{"new": 1}'})
    assert (tmp_path / "rm" / "evaluation.json").read_text() == '{"new": 1}'
    assert (backup / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".rm.old", "rm"]  # no leftovers


def test_an_output_that_is_a_link_is_refused(tmp_path):
    _write(tmp_path / "real")
    before = _tree(tmp_path)
    (tmp_path / "link").symlink_to(tmp_path / "real")
    with pytest.raises(CheckpointError, match="symbolic link"):
        check_target(tmp_path / "link", "test-artefact", overwrite=True)
    with pytest.raises(CheckpointError, match="symbolic link"):
        _write(tmp_path / "link")
    assert _tree(tmp_path) == before and (tmp_path / "link").is_symlink()
