import json
from dataclasses import replace
from pathlib import Path

import pytest

from enquery import paths
from enquery.experiments.ensemble_grid import GridConfig, run_grid


@pytest.mark.slow
@pytest.mark.skipif(not paths.RAW_POLICY.is_dir(), reason="no shipped pi_raw")
def test_tiny_ensemble_grid_writes_figures(tmp_path):
    result = run_grid(paths.RAW_POLICY, paths.RAW_BUFFER_DATASET, tmp_path,
                      GridConfig(kappas=(0.0, 0.1), steps=(32, 64), val_episodes=2), workers=2)
    assert {(r["kappa"], r["steps"]) for r in result["rows"]} == {
        (0.0, 32), (0.0, 64), (0.1, 32), (0.1, 64)}
    assert json.loads((tmp_path / "grid.json").read_text())["rows"] == result["rows"]
    for name in ("grid_diversity.png", "grid_success_rate.png"):
        assert (tmp_path / name).stat().st_size > 1000


@pytest.mark.slow
def test_tiny_query_efficiency_writes_figures(tmp_path):
    from enquery.experiments.query_efficiency import EfficiencyConfig, run_query_efficiency

    labels = {"enq": str(paths.DATASETS / "enq_labels_oracle"),
              "bl": str(paths.DATASETS / "bl_labels_oracle")}
    result = run_query_efficiency(labels, tmp_path, EfficiencyConfig(counts=(3, 6), repeats=2),
                                  workers=2)
    assert len(result["rows"]) == 2 * 2 * 2
    assert result["test_sizes"] == {"enq": 100, "bl": 100}
    for row in result["rows"]:
        assert 0.0 <= row["accuracy_on_enq"] <= 1.0 and 0.0 <= row["accuracy_on_bl"] <= 1.0
    assert (tmp_path / "query_efficiency.png").stat().st_size > 1000


@pytest.mark.slow
def test_tiny_active_experiment_resumes_and_aligns(tmp_path):
    from enquery.align.trainer import AlignConfig
    from enquery.experiments.active_queries import ActiveExperimentConfig, run_active_experiment
    from enquery.reward.train import RewardTrainConfig

    labels = {m: str(paths.DATASETS / f"{m}_labels_oracle") for m in ("enq", "bl")}
    cfg = ActiveExperimentConfig(counts=(2, 4), repeats=1, enq_scenes=6, bl_episodes=6,
                                 bl_pairs=40, reward=RewardTrainConfig(steps=5))
    first = run_active_experiment(tmp_path, cfg, labels, workers=2)
    assert {(r["method"], r["select"], r["n_queries"]) for r in first["rows"]} == {
        (m, s, n) for m in ("enq", "bl") for s in ("uniform", "disagreement") for n in (2, 4)}
    assert (tmp_path / "active_queries.png").stat().st_size > 1000
    # Resumed with aligned cells: the accuracy cells are reused, only the alignment runs.
    cells = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cells").iterdir()}
    aligned_cfg = ActiveExperimentConfig(
        counts=(2, 4), repeats=1, enq_scenes=6, bl_episodes=6, bl_pairs=40,
        reward=RewardTrainConfig(steps=5), align_queries=4, align_cells=("enq-disagreement",),
        align=AlignConfig(epochs=1, updates_per_epoch=5, val_episodes=3), eval_episodes=4)
    second = run_active_experiment(tmp_path, aligned_cfg, labels, workers=1)
    after = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cells").iterdir()}
    assert {k: v for k, v in after.items() if not k.startswith("align-")} == cells
    assert {"align-RAW.json", "align-enq-disagreement_r0-0.json"} <= set(after)
    assert second["rows"] == first["rows"]
    names = [r["name"] for r in second["alignment"]["rows"]]
    assert names == ["enq-disagreement-4", "RAW"]
    assert "enq-disagreement-4" in (tmp_path / "active_queries.md").read_text()


def test_panel_summary_of_no_cells_is_a_clear_error(tmp_path: Path) -> None:
    from enquery.errors import InvalidInputError
    from enquery.experiments.preference_panel import PanelConfig, run_panel

    with pytest.raises(InvalidInputError, match=r"no finished RAW cell.*--summary-only"):
        run_panel(tmp_path / "empty", PanelConfig(methods=("EnQ",)), paths.RAW_POLICY,
                  str(paths.RAW_BUFFER_DATASET), paths.DATASETS, summary_only=True)


@pytest.mark.slow
def test_tiny_preference_panel_judges_every_policy_and_resumes(tmp_path: Path, capsys) -> None:
    from enquery.align.trainer import AlignConfig
    from enquery.experiments.preference_panel import PanelConfig, run_panel

    # Judged by a wider panel than the labelling teachers (PanelConfig.judges).
    cfg = PanelConfig(teachers=("oracle", "shorter-path"), methods=("EnQ",), queries=6,
                      judges=("oracle", "shorter-path", "pass-left"),
                      repeats=2, runs_per_task=2, eval_episodes=4,
                      align=AlignConfig(epochs=1, updates_per_epoch=10, val_episodes=3))
    args = (tmp_path, cfg, paths.RAW_POLICY, str(paths.RAW_BUFFER_DATASET), paths.DATASETS)
    summary = run_panel(*args, workers=1, progress=False)
    rows = {(r["teacher"], r["method"]): r for r in summary["rows"]}
    assert set(rows) == {("oracle", "EnQ"), ("shorter-path", "EnQ"), ("random", "EnQ")}
    oracle = rows[("oracle", "EnQ")]
    assert set(oracle["win_rates"]) == {"oracle", "shorter-path", "pass-left"}
    assert oracle["runs"] == 2
    assert oracle["control_win_rate"] == rows[("random", "EnQ")]["win_rates"]["oracle"]
    assert "| random | EnQ |" in (tmp_path / "panel.md").read_text()
    # Which arithmetic trained the runs ("auto" follows the CPU) is part of the record.
    assert summary["precision_used"] in (["bf16"], ["fp32"])
    stamp = {p: p.stat().st_mtime_ns for p in (tmp_path / "cells").glob("*.json")}
    assert run_panel(*args, workers=1, progress=False) == summary
    assert all(p.stat().st_mtime_ns == t for p, t in stamp.items())
    # A cell does not depend on the other methods: a panel of EnQ and BL finds the EnQ cells,
    # and the summary says which it did not find.
    both = run_panel(tmp_path, replace(cfg, methods=("EnQ", "BL")), *args[2:], summary_only=True)
    assert both["rows"] == summary["rows"]
    assert "3 of 7 cells of this config are not in" in capsys.readouterr().err


def test_a_teacher_given_as_a_file_keeps_the_panels_cells_inside_its_folder(tmp_path: Path) -> None:
    """A user teacher spec (/abs/path/my_prefs.py:fn) names its cells and policies by a slug:
    everything the panel writes lies under --out, and nothing is written beside the file."""
    from enquery.align.trainer import AlignConfig
    from enquery.experiments.preference_panel import PanelConfig, run_panel
    from enquery.hashing import slug

    prefs = tmp_path / "mine" / "my_prefs.py"
    prefs.parent.mkdir()
    prefs.write_text("def far(a, b, rng):\n"
                     "    return 1.0 if a.min_human_distance > b.min_human_distance else 0.0\n")
    spec = f"{prefs}:far"
    assert "/" not in slug(spec) and ".." not in slug(spec) and slug("oracle") == "oracle"
    cfg = PanelConfig(teachers=(spec,), methods=("EnQ",), queries=6, judges=("oracle",),
                      repeats=1, runs_per_task=1, eval_episodes=2, control=False,
                      align=AlignConfig(epochs=1, updates_per_epoch=5, val_episodes=2))
    out = tmp_path / "panel"
    run_panel(out, cfg, paths.RAW_POLICY, str(paths.RAW_BUFFER_DATASET), paths.DATASETS,
              workers=1, progress=False)
    assert sorted(p.name for p in prefs.parent.iterdir()) == ["my_prefs.py"]
    assert (out / "cells" / f"{slug(spec)}_EnQ_r0-0.json").is_file()


def test_a_stage_or_cell_name_that_would_leave_the_run_folder_is_refused(tmp_path: Path) -> None:
    from enquery.errors import InvalidInputError
    from enquery.runs.stages import StageRunner

    runner = StageRunner(tmp_path)
    for bad in ("../outside", "/abs/x", "a/b", ".hidden"):
        with pytest.raises(InvalidInputError, match="not a plain stage or cell name"):
            runner.marker(bad)
