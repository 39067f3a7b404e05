"""The time-to-quality benchmark: arms parsed by field type, the bar stopping a real run, and
the figures it prints (a missed bar is never given a time)."""

import pytest

from enquery.bench import time_to_quality as ttq


def test_arms_are_typed_by_their_fields_and_unknown_fields_refused():
    name, overrides = ttq.parse_arm("fast:raw.trainer=navbatch,raw.robots=8,"
                                    "raw.updates_per_step=0.25,td3.actor_learning_rate=3e-4")
    assert name == "fast" and overrides == {"raw.trainer": "navbatch", "raw.robots": 8,
                                            "raw.updates_per_step": 0.25,
                                            "td3.actor_learning_rate": 3e-4}
    with pytest.raises(SystemExit, match=r"no field 'td3\.bogus'"):
        ttq.parse_arm("x:td3.bogus=1")


def test_a_run_stops_at_the_first_evaluation_that_meets_both_bars(tmp_path, monkeypatch):
    monkeypatch.setattr(ttq, "BAR_SR", 0.0)  # every evaluation meets it: the first one stops
    monkeypatch.setattr(ttq, "HELD_OUT_EPISODES", 2)
    arm = {"raw.trainer": "navbatch", "raw.eval_episodes": 2, "td3.learning_starts": 50,
           "td3.batch_size": 16}
    result = ttq.run_arm(("fast", arm, 3, 400, 100, str(tmp_path)))
    assert result["reached"] and result["env_steps"] == 100 and result["updates"] == 64
    assert len(result["checks"]) == 1 and result["checks"][0]["steps"] == 100
    assert result["wall_s"] > 0


def test_ratios_use_only_seeds_where_both_arms_met_the_bar():
    runs = [dict(arm="sb3", seed=1, reached=True, wall_s=800.0),
            dict(arm="fast", seed=1, reached=True, wall_s=200.0),
            dict(arm="sb3", seed=2, reached=False, wall_s=2000.0),
            dict(arm="fast", seed=2, reached=True, wall_s=100.0),
            dict(arm="sb3", seed=3, reached=True, wall_s=900.0),
            dict(arm="fast", seed=3, reached=False, wall_s=700.0)]
    summary = ttq.summarise(runs)
    assert summary["ratios"] == {"fast": 4.0}  # seed 1 only
    # all wall over the runs that met the bar: sb3 3700 / 2, fast 1000 / 2
    assert summary["wall_per_success"] == {"sb3": 1850.0, "fast": 500.0}
    assert any("3.70x" in line for line in summary["lines"])
