"""Honest resume: a settings change into a run folder is refused, and with ``overwrite`` equals a
fresh run with those settings; a damaged output is redone; a copied run folder resumes without
redoing anything."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from enquery.checkpoints.folder import CheckpointError
from enquery.hashing import tree_hash
from enquery.pipeline.config import resolve
from enquery.pipeline.run import run_pipeline
from enquery.runs.stages import Stage, StageRunner


def _results(run: Path) -> dict[str, object]:
    """Everything a run produced that must not depend on how it got there."""
    out: dict[str, object] = {"evaluation": (run / "evaluation.json").read_text()}
    for weights in sorted((run / "models").glob("*/model.safetensors")):
        out[weights.parent.name] = weights.read_bytes()
    for latest in sorted((run / "datasets").glob("*/LATEST")):
        version = latest.read_text().strip()
        manifest = json.loads((latest.parent / "versions" / version / "manifest.json").read_text())
        out[latest.parent.name] = (version, manifest["content_hash"])
    report = (run / "report.md").read_text()
    out["report"] = report
    return out


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("resume") / "base"
    run_pipeline(out, resolve("tiny"), progress=False)
    return out


# One override in each stage's config section.
OVERRIDES = [
    ("enq.queries", "3", "enq_queries"),
    ("bl.segment_length", "12", "bl_queries"),
    ("labels.teacher", "shorter-path", "enq_labels"),
    ("reward.epochs", "3", "reward_EnQ"),
    ("align.lam", "0.5", "align"),
    ("evaluation.episodes", "4", "align"),  # align evaluates the epoch it chose
    ("streamplot.resolution", "2.0", "streamplots"),
    ("record_episodes", "2", "recording"),
]


@pytest.mark.slow
@pytest.mark.parametrize(("field", "value", "first"), OVERRIDES)
def test_resume_after_a_settings_change_equals_a_fresh_run(
        base: Path, tmp_path: Path, field: str, value: str, first: str) -> None:
    resumed = tmp_path / "resumed"
    shutil.copytree(base, resumed)
    cfg = resolve("tiny", overrides={field: value})
    before = tree_hash(resumed)
    with pytest.raises(CheckpointError, match=f"other settings .*{re.escape(field)}"):
        run_pipeline(resumed, cfg, progress=False)  # a changed command replaces nothing...
    assert tree_hash(resumed) == before
    result = run_pipeline(resumed, cfg, progress=False, overwrite=True)  # ...unless asked to
    assert result["ran"][0] == first  # everything above the changed stage is kept
    assert "report" in result["ran"]
    fresh = tmp_path / "fresh"
    run_pipeline(fresh, cfg, progress=False)
    assert _results(resumed) == _results(fresh)
    assert json.loads((resumed / "config.json").read_text())  # the resolved config is stored


@pytest.mark.slow
def test_a_damaged_output_is_redone(base: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(base, run)
    weights = run / "models/policy_EnQ/model.safetensors"
    weights.write_bytes(weights.read_bytes()[:1000])  # truncated, as a full disk would leave it
    result = run_pipeline(run, resolve("tiny"), progress=False)
    assert result["ran"][0] == "align"  # redone, and nothing above it
    assert _results(run) == _results(base)


@pytest.mark.slow
def test_a_copied_run_folder_resumes_without_redoing_anything(base: Path, tmp_path: Path) -> None:
    copy = tmp_path / "elsewhere" / "copy"
    shutil.copytree(base, copy)
    assert run_pipeline(copy, resolve("tiny"), progress=False)["ran"] == []


def test_stage_key_follows_input_content_and_outputs_are_checked(tmp_path: Path) -> None:
    source = tmp_path / "input.txt"
    source.write_text("a")
    calls: list[str] = []

    def make() -> Stage:
        def body() -> dict[str, str]:
            calls.append(source.read_text())
            (tmp_path / "out.txt").write_text(source.read_text().upper())
            return {"read": source.read_text()}
        return Stage("upper", {"mode": "upper"}, ("out.txt",), body, inputs=(source,))

    runner = StageRunner(tmp_path)
    assert runner.run(make()) == {"read": "a"}
    assert runner.run(make()) == {"read": "a"} and calls == ["a"]  # unchanged: skipped
    source.write_text("b")  # the input's content changed: rerun
    assert runner.run(make()) == {"read": "b"} and calls == ["a", "b"]
    (tmp_path / "out.txt").write_text("tampered")  # the output no longer has its hash: rerun
    runner.run(make())
    assert calls == ["a", "b", "b"] and (tmp_path / "out.txt").read_text() == "B"
    marker = runner.marker("upper")
    record = json.loads(marker.read_text())
    record["summary"]["read"] = "z"  # a marker whose summary was edited is not trusted
    marker.write_text(json.dumps(record))
    assert runner.run(make()) == {"read": "b"} and len(calls) == 4


def test_a_resumable_stage_keeps_partial_outputs_only_under_the_same_key(tmp_path: Path) -> None:
    progress = tmp_path / "work" / "progress.txt"

    def stage(setting: int, fail: bool) -> Stage:
        def body() -> dict[str, int]:
            progress.parent.mkdir(exist_ok=True)
            before = progress.read_text() if progress.exists() else ""
            progress.write_text(before + str(setting))
            if fail:
                raise KeyboardInterrupt
            return {"setting": setting}
        return Stage("train", {"setting": setting}, ("work",), body, clean=False)

    runner = StageRunner(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        runner.run(stage(1, fail=True))
    runner.run(stage(1, fail=False))  # same key: continues its own partial work
    assert progress.read_text() == "11"
    with pytest.raises(KeyboardInterrupt):
        StageRunner(tmp_path).run(stage(2, fail=True))
    StageRunner(tmp_path).run(stage(3, fail=False))  # another key: starts clean
    assert progress.read_text() == "3"


def test_a_cell_recorded_with_a_setting_since_dropped_from_the_key_is_found(tmp_path: Path) -> None:
    """An experiment cell keyed by a setting its result never depended on (the panel's method
    list) still counts once that setting leaves the key, and only when nothing else changed."""
    from enquery.runs.cells import CellPlan

    data = tmp_path / "data.txt"
    data.write_text("one")
    old = CellPlan(tmp_path / "run", "test-cells")
    old.add("a_EnQ", {"n": 1, "method": "EnQ", "methods": ["EnQ"]}, (data,), ())
    stage, key = old.stages["a_EnQ"]
    old.runner.commit(stage, key, {"result": 42})

    def pending(settings: dict[str, object], dropped: tuple[str, ...] = ("methods",)) -> bool:
        plan = CellPlan(tmp_path / "run", "test-cells")
        plan.add("a_EnQ", settings, (data,), (), dropped=dropped)
        if "a_EnQ" not in plan.tasks:
            assert plan.result("a_EnQ") == {"result": 42}
        return "a_EnQ" in plan.tasks

    assert not pending({"n": 1, "method": "EnQ"})
    assert pending({"n": 1, "method": "EnQ"}, dropped=())  # without the rule: a new key
    assert pending({"n": 2, "method": "EnQ"})  # a setting that counts still reruns the cell
    assert pending({"n": 1, "method": "EnQ", "extra": 0})
    data.write_text("two")
    assert pending({"n": 1, "method": "EnQ"})  # and so does changed input content
