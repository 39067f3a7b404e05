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


def test_evaluate_missing_policy_exits_nonzero(tmp_path):
    result = runner.invoke(app, ["evaluate", str(tmp_path / "nothing")])
    assert result.exit_code == 2
    assert "does not exist" in result.output
