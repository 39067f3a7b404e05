"""Work-size bounds (enquery.limits): checked when a config is made, before any work; raised
on purpose only by a well-formed ENQUERY_LIMIT_<FIELD> or ENQUERY_NO_LIMITS."""

from __future__ import annotations

import pytest

from enquery.envs.scene import MAX_SCENES


def test_episode_bound_matches_the_scene_bound():
    from enquery.limits import LIMITS

    assert LIMITS["episodes"] == LIMITS["val_episodes"] == LIMITS["scenes"] == MAX_SCENES


def test_limits_can_be_raised_on_purpose(monkeypatch):
    from enquery.align.trainer import AlignConfig
    from enquery.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="ENQUERY_LIMIT_EPOCHS"):
        AlignConfig(epochs=5_000)
    monkeypatch.setenv("ENQUERY_LIMIT_EPOCHS", "10000")
    assert AlignConfig(epochs=5_000).epochs == 5_000
    monkeypatch.delenv("ENQUERY_LIMIT_EPOCHS")
    monkeypatch.setenv("ENQUERY_NO_LIMITS", "1")
    assert AlignConfig(epochs=5_000).epochs == 5_000


@pytest.mark.parametrize("value", ["abc", "-5", "0", "1e6", "nan", "inf", " 7", "\u00b2"])
def test_a_limit_from_the_environment_is_a_positive_integer(monkeypatch, value):
    from enquery.align.trainer import AlignConfig
    from enquery.errors import InvalidInputError

    monkeypatch.setenv("ENQUERY_LIMIT_EPOCHS", value)
    with pytest.raises(InvalidInputError, match=r"ENQUERY_LIMIT_EPOCHS=.*positive integer"):
        AlignConfig()


@pytest.mark.parametrize("value, lifted", [("1", True), ("true", True), ("YES", True),
                                           ("", False), ("0", False), ("false", False),
                                           ("no", False), (" 0", None), ("maybe", None)])
def test_no_limits_lifts_the_bounds_only_when_it_says_so(monkeypatch, value, lifted):
    from enquery.align.trainer import AlignConfig
    from enquery.errors import InvalidInputError

    monkeypatch.setenv("ENQUERY_NO_LIMITS", value)
    if lifted is None:
        with pytest.raises(InvalidInputError, match="ENQUERY_NO_LIMITS="):
            AlignConfig(epochs=5_000)
    elif lifted:
        assert AlignConfig(epochs=5_000).epochs == 5_000
    else:
        with pytest.raises(InvalidInputError, match="above the bound"):
            AlignConfig(epochs=5_000)


def test_a_bound_below_the_defaults_is_one_line_not_a_traceback():
    """The commands' options are built from default configs, which check the bounds: a bound
    below a default (or a bad variable) fails there, before any command runs."""
    import os
    import subprocess
    import sys

    for env, expected in ((("ENQUERY_LIMIT_EPOCHS", "5"), "above the bound 5"),
                          (("ENQUERY_LIMIT_EPISODES", "nan"), "ENQUERY_LIMIT_EPISODES='nan'")):
        code = ("import sys; sys.argv = ['enquery', 'align', '--align.epochs', '6', "
                "'--reward-model', 'x', '--out', 'y']; from enquery.cli import main; main()")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env={**os.environ, env[0]: env[1]})
        assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
        assert out.stderr.startswith("error: ") and expected in out.stderr, out.stderr


def test_a_stream_plot_grid_is_bounded_before_any_rollout():
    from enquery.errors import InvalidInputError
    from enquery.jobs.streamplot import StreamPlotConfig

    with pytest.raises(InvalidInputError, match="ENQUERY_LIMIT_STREAMPLOT_CELLS"):
        StreamPlotConfig(size=100.0, resolution=0.05)
    from enquery.jobs.streamplot import grid_spec

    assert grid_spec(StreamPlotConfig()).size == 12.0
