import json

import pytest

from enquery import paths
from enquery.experiments.ensemble_grid import run_grid


@pytest.mark.slow
@pytest.mark.skipif(not paths.RAW_POLICY.is_dir(), reason="no shipped pi_raw")
def test_tiny_ensemble_grid_writes_figures(tmp_path):
    result = run_grid(paths.RAW_POLICY, paths.RAW_REPLAY_BUFFER, tmp_path, kappas=[0.0, 0.1],
                      steps=[32, 64], eval_episodes=2, workers=2)
    assert {(r["kappa"], r["steps"]) for r in result["rows"]} == {
        (0.0, 32), (0.0, 64), (0.1, 32), (0.1, 64)}
    assert json.loads((tmp_path / "grid.json").read_text())["rows"] == result["rows"]
    for name in ("grid_diversity.png", "grid_success_rate.png"):
        assert (tmp_path / name).stat().st_size > 1000


@pytest.mark.slow
def test_tiny_query_efficiency_writes_figures(tmp_path):
    from enquery.experiments.query_efficiency import run_query_efficiency

    labels = {"enq": str(paths.DATASETS / "enq_labels_oracle"),
              "bl": str(paths.DATASETS / "bl_labels_oracle")}
    result = run_query_efficiency(labels, tmp_path, counts=[3, 6], repeats=2, workers=2)
    assert len(result["rows"]) == 2 * 2 * 2
    assert result["test_sizes"] == {"enq": 100, "bl": 100}
    for row in result["rows"]:
        assert 0.0 <= row["accuracy_on_enq"] <= 1.0 and 0.0 <= row["accuracy_on_bl"] <= 1.0
    assert (tmp_path / "query_efficiency.png").stat().st_size > 1000
