"""The main job end to end on the tiny preset; kill-and-resume; start from published labels."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from enquery import paths
from enquery.pipeline.config import preset
from enquery.pipeline.run import Interrupted, run_pipeline


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pipe") / "run"
    result = run_pipeline(out, preset("tiny"), progress=False)
    assert result["skipped"] == []
    return out


@pytest.mark.slow
def test_tiny_pipeline_writes_every_artefact(uninterrupted: Path) -> None:
    report = (uninterrupted / "report.md").read_text()
    for row in ("| RAW |", "| EnQ", "| BL", "| control (EnQ pairs, coin-flip labels)"):
        assert row in report
    # It opens with the verdict, defines every column and gives the recipe as a table.
    head = report.split("\n| policy |")[0]
    assert "- **EnQ" in head and "- **BL" in head and "- **control" in head
    for column in ("**win vs RAW**", "**P[> RAW]**", "**min(d_h) [m]**", "**SR / CR / TR [%]**"):
        assert column in report
    assert "## Recipe" in report and "| the teacher's check | 4 pairs" in report
    # The recipe's text names the crash charge and the improvement check it ran with.
    assert "a collision charged the buffer's mean learned term" in report
    assert "better than RAW with probability >= 0.6" in report
    assert "smoke run" in report  # tiny says that it does not run the recipe
    for name in ("streamplots.png", "trajectories.png", "recording.rrd"):
        assert (uninterrupted / name).stat().st_size > 1000, name
    evaluation = json.loads((uninterrupted / "evaluation.json").read_text())
    assert set(evaluation["policies"]) == {"RAW", "EnQ", "BL", "control"}
    assert evaluation["episodes"] == 6
    for name in ("enq_pool", "enq_queries", "enq_labels", "bl_pool", "bl_queries", "bl_labels",
                 "control_labels"):
        assert (uninterrupted / "datasets" / name / "LATEST").read_text().strip() == "v0001"
    for name in ("reward_EnQ", "reward_BL", "reward_control", "policy_EnQ", "policy_BL",
                 "policy_control"):
        assert (uninterrupted / "models" / name / "model.safetensors").is_file()
        assert (uninterrupted / "models" / name / "README.md").read_text().startswith("---")
    assert not list((uninterrupted / "models").glob("aligned_*"))
    # A method that ships pi_raw's weights says so in its row, its card and its folder's meta.
    align = json.loads((uninterrupted / "stages/align.json").read_text())["summary"]
    for name in ("EnQ", "BL", "control"):
        card = (uninterrupted / "models" / f"policy_{name}" / "README.md").read_text()
        if align[name]["shipped_raw"]:
            assert f"| {name if name != 'control' else 'control (EnQ pairs, coin-flip labels)'}" \
                   ": RAW (not aligned: " in report
            assert "RAW (not aligned)" in card and "**Not aligned**" in card
        else:
            assert "RAW (not aligned)" not in card


@pytest.mark.slow
def test_killed_pipeline_resumes_to_the_same_results(uninterrupted: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    with pytest.raises(Interrupted):
        run_pipeline(out, preset("tiny"), stop_after="enq_labels", progress=False)
    assert not (out / "evaluation.json").exists()
    # A half-written later stage (as a kill would leave) is cleaned and redone.
    (out / "datasets" / "bl_labels").mkdir(parents=True)
    (out / "datasets" / "bl_labels" / "junk").write_text("partial")
    result = run_pipeline(out, preset("tiny"), progress=False)
    assert result["skipped"] == ["enq_queries", "bl_queries", "enq_labels"]
    assert "bl_labels" in result["ran"] and not (out / "datasets/bl_labels/junk").exists()
    again = json.loads((out / "evaluation.json").read_text())
    assert again == json.loads((uninterrupted / "evaluation.json").read_text())
    # Finished: a third run does nothing.
    assert run_pipeline(out, preset("tiny"), progress=False)["ran"] == []


@pytest.mark.slow
def test_pipeline_from_published_preferences(tmp_path: Path) -> None:
    labels = f"{paths.DATASETS / 'enq_labels_oracle'}@v0001"
    result = run_pipeline(tmp_path / "run", preset("tiny"), preferences=labels, progress=False)
    assert "enq_queries" not in result["ran"] and "reward_PREF" in result["ran"]
    assert "| PREF |" in (tmp_path / "run" / "report.md").read_text()


def test_unknown_preset_is_named() -> None:
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        preset("huge")


@pytest.mark.slow
def test_pipeline_with_active_enq_asks_in_rounds(tmp_path: Path) -> None:
    from dataclasses import replace

    from enquery.datasets.versions import version_names
    from enquery.pipeline.config import ActiveSection
    from enquery.queries.dataset import read_labels

    cfg = preset("tiny")
    cfg = replace(cfg, active=ActiveSection(enabled=True, rounds=2, reward_ensemble=2, scenes=6),
                  reward=replace(cfg.reward, steps=10))
    out = tmp_path / "run"
    run_pipeline(out, cfg, progress=False)
    d = out / "datasets"
    assert len(version_names(d / "enq_queries")) == 2 and len(version_names(d / "enq_labels")) == 2
    assert read_labels(d / "enq_labels").queries.version.manifest["select"] == "disagreement"
    assert "chosen actively in 2 rounds by `disagreement`" in (out / "report.md").read_text()
    again = run_pipeline(out, cfg, progress=False)  # resumes with nothing to do
    assert "enq_active" in again["skipped"]


@pytest.mark.slow
def test_table_stage_key_holds_every_field_it_reads(tmp_path: Path) -> None:
    """The table stage reads the run's seed: its key (derived from the fields it declares)
    holds it, and a stage reading a field it did not declare is refused."""
    from dataclasses import replace

    from enquery.pipeline.config import TableSection
    from enquery.runs.stages import ConfigView

    cfg = replace(preset("tiny"), table=TableSection(enabled=True, queries=(3,), repeats=1))
    out = tmp_path / "run"
    run_pipeline(out, cfg, progress=False)
    record = json.loads((out / "stages" / "table.json").read_text())
    assert record["settings"]["seed"] == 0 and "table" in record["settings"]
    assert (out / "table" / "table.md").is_file()
    view = ConfigView(cfg, ("align",), "align")
    assert view.align == cfg.align
    with pytest.raises(AttributeError, match="does not declare"):
        _ = view.seed
