"""--out never removes what enquery did not write: every writing command refuses a foreign folder
(naming it) and leaves it as it was; replacing an artefact of the same kind needs --overwrite."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from enquery import paths
from enquery.checkpoints.folder import CheckpointError, atomic_folder, check_target
from enquery.cli import app

runner = CliRunner()
LABELS = f"{paths.DATASETS / 'enq_labels_oracle'}@v0001"

# Each writing command with the smallest arguments that would run it; OUT is the folder.
COMMANDS = {
    "demo": ["demo", "--demo.scenes", "1", "--out", "OUT"],
    "query ensemble": ["query", "ensemble", "--enq.queries", "1", "--out", "OUT"],
    "query segments": ["query", "segments", "--bl.queries", "1", "--bl.episodes", "1", "--out", "OUT"],
    "label": ["label", "--queries", str(paths.DATASETS / "enq_queries"), "--out", "OUT"],
    "train-reward": ["train-reward", "--preferences", LABELS, "--out", "OUT"],
    "align": ["align", "--reward-model", str(paths.CARDS / "reward_enq_oracle"), "--out", "OUT",
              "--align.epochs", "1", "--align.updates-per-epoch", "1", "--align.val-episodes", "1",
              "--evaluation.episodes", "1"],
    "train-raw": ["train-raw", "--raw.steps", "1", "--out", "OUT"],
    "train-ensemble": ["train-ensemble", "--ensemble.steps", "1", "--out", "OUT"],
    "ensemble-grid": ["ensemble-grid", "--kappas", "0", "--steps", "1", "--out", "OUT"],
    "query-efficiency": ["query-efficiency", "--counts", "3", "--repeats", "1", "--out", "OUT"],
    "alignment-table": ["alignment-table", "--repeats", "1", "--queries", "3", "--out", "OUT"],
    "pipeline": ["pipeline", "--preset", "tiny", "--out", "OUT"],
}


def _foreign(tmp_path: Path) -> Path:
    folder = tmp_path / "my_thesis"
    folder.mkdir()
    (folder / "chapter1.tex").write_text("precious")
    (folder / "figures").mkdir()
    (folder / "figures" / "plot.pdf").write_bytes(b"%PDF")
    return folder


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_writing_command_refuses_a_foreign_folder(name: str, tmp_path: Path) -> None:
    folder = _foreign(tmp_path)
    before = sorted(p.relative_to(folder) for p in folder.rglob("*"))
    args = [str(folder) if a == "OUT" else a for a in COMMANDS[name]]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert str(folder) in result.output and "error:" in result.output
    assert sorted(p.relative_to(folder) for p in folder.rglob("*")) == before
    assert (folder / "chapter1.tex").read_text() == "precious"
    assert not list(tmp_path.glob(".my_thesis*"))  # no temporary folder left beside it


def test_replacing_an_artefact_of_the_same_kind_needs_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "rm"
    args = ["train-reward", "--preferences", LABELS, "--out", str(out), "--reward.steps", "5"]
    assert runner.invoke(app, args).exit_code == 0
    weights = (out / "model.safetensors").read_bytes()
    refused = runner.invoke(app, [*args, "--reward.seed", "1"])
    assert refused.exit_code == 2 and "--overwrite" in refused.output
    assert (out / "model.safetensors").read_bytes() == weights
    assert runner.invoke(app, [*args, "--reward.seed", "1", "--overwrite"]).exit_code == 0
    assert (out / "model.safetensors").read_bytes() != weights


def test_labels_are_not_added_to_a_dataset_of_another_kind(tmp_path: Path) -> None:
    queries = tmp_path / "q"
    assert runner.invoke(app, ["query", "segments", "--bl.queries", "2", "--bl.episodes", "2",
                               "--out", str(queries)]).exit_code == 0
    result = runner.invoke(app, ["label", "--queries", str(queries), "--out", str(queries)])
    assert result.exit_code == 2 and "'query-pairs' dataset" in result.output
    assert (queries / "LATEST").read_text().strip() == "v0001"


def test_the_atomic_write_never_replaces_a_foreign_folder(tmp_path: Path) -> None:
    target = tmp_path / "target"
    target.mkdir()
    (target / "notes.txt").write_text("mine")
    with pytest.raises(CheckpointError, match="did not write"), atomic_folder(target, "td3-policy") as tmp:
        (tmp / "config.json").write_text('{"kind": "td3-policy"}')
    assert (target / "notes.txt").read_text() == "mine"
    assert [p.name for p in tmp_path.iterdir()] == ["target"]
    with pytest.raises(CheckpointError, match="files enquery did not write"):
        check_target(target, "td3-policy", overwrite=True)
