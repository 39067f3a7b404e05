import json

import pytest
from typer.testing import CliRunner

from enquery import paths
from enquery.cli import app

runner = CliRunner()


@pytest.mark.skipif(not paths.RAW_POLICY.is_dir(), reason="no shipped pi_raw")
def test_demo_and_evaluate(tmp_path):
    result = runner.invoke(app, ["demo", "--out", str(tmp_path / "demo"), "--scenes", "2"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "demo" / "trajectories.png").stat().st_size > 10_000
    out = tmp_path / "eval.json"
    result = runner.invoke(app, ["evaluate", str(paths.RAW_POLICY), "--episodes", "3",
                                 "--json", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    for key in ("success_rate", "collision_rate", "timeout_rate", "min_human_distance",
                "path_length", "episodes"):
        assert key in report
    assert report["episodes"] == 3 and 0 <= report["success_rate"] <= 1


@pytest.mark.skipif(not paths.RAW_POLICY.is_dir(), reason="no shipped pi_raw")
def test_evaluate_with_the_planar_lidar_agrees_with_pybullet():
    reports = {}
    for lidar in ("pybullet", "planar"):
        result = runner.invoke(app, ["evaluate", str(paths.RAW_POLICY), "--episodes", "8",
                                     "--seed", "1001", "--lidar", lidar])
        assert result.exit_code == 0, result.output
        reports[lidar] = json.loads(result.output[result.output.index("{"):])
        assert reports[lidar]["lidar"] == lidar
    # The backends differ by ~1e-3 of the range near cube edges, and closed-loop rollouts
    # amplify that, so single episodes may part ways (their statistical agreement over 500
    # scenes is in cards/benchmarks.md); a broken sensor would fail the scenes outright.
    assert min(r["success_rate"] for r in reports.values()) >= 0.75, reports
    assert abs(reports["planar"]["min_human_distance"]
               - reports["pybullet"]["min_human_distance"]) < 0.2, reports
    result = runner.invoke(app, ["evaluate", str(paths.RAW_POLICY), "--lidar", "sonar"])
    assert result.exit_code != 0 and "lidar must be one of" in result.output


def test_evaluate_missing_policy_exits_nonzero(tmp_path):
    result = runner.invoke(app, ["evaluate", str(tmp_path / "nothing")])
    assert result.exit_code == 2
    assert "does not exist" in result.output


@pytest.mark.slow
def test_query_active_end_to_end_from_the_shipped_defaults(tmp_path):
    from enquery.datasets.versions import version_names
    from enquery.queries.dataset import read_labels

    args = ["query", "active", "--out", str(tmp_path / "q"), "--queries", "3", "--rounds", "2",
            "--scenes", "4", "--reward-ensemble", "2"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "round 2/2: 3 queries asked" in result.output
    assert len(version_names(tmp_path / "q")) == 2 and len(version_names(tmp_path / "q-labels")) == 2
    labels = read_labels(tmp_path / "q-labels")
    assert labels.queries.version.manifest["select"] == "disagreement" and len(labels.preferences) >= 2
    again = runner.invoke(app, args)  # everything done: nothing new is written
    assert again.exit_code == 0 and len(version_names(tmp_path / "q")) == 2
