"""The config vocabulary: dotted overrides parsed to each field's type, errors that name the
field, round trips through the stored (asdict) form."""

from __future__ import annotations

import json
from dataclasses import asdict

import pytest

from enquery.configuration import (
    ConfigError,
    apply_overrides,
    config_fields,
    from_dict,
    parse_override_args,
)
from enquery.pipeline.config import PipelineConfig, resolve


def test_overrides_reach_nested_fields_with_their_types() -> None:
    cfg = resolve("quick", 3, parse_override_args(
        ["--align.lam", "0.1", "--enq.queries=30", "--table.queries", "15,30",
         "--table.enabled", "true", "--labels.teacher", "shorter-path"]))
    assert cfg.align.lam == 0.1 and cfg.enq.queries == 30 and cfg.table.queries == (15, 30)
    assert cfg.table.enabled is True and cfg.labels.teacher == "shorter-path"
    # --seed reaches every stage's seed, but not the validation or reported scenes.
    assert cfg.seed == cfg.enq.seed == cfg.reward.seed == cfg.align.seed == 3
    assert cfg.align.val_seed == 1000 and cfg.evaluation.seed == 2026
    assert resolve("quick", 3, {"align.seed": "7"}).align.seed == 7  # an explicit seed wins


@pytest.mark.parametrize(("key", "value", "message"), [
    ("align.lamda", "0.1", "no field 'lamda' in AlignConfig"),
    ("align.lam", "high", "align.lam: 'high' is not a number"),
    ("align.lam", "1.5", "lambda must lie in"),
    ("align.lam", "nan", "not a finite number"),
    ("enq.queries", "2.5", "enq.queries: '2.5' is not an integer"),
    ("enq.queries", "0", "queries must be >= 1"),
    ("table.enabled", "maybe", "not a boolean"),
    ("align", "0.1", "is a section"),
])
def test_bad_overrides_name_the_field(key: str, value: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        resolve("quick", 0, {key: value})


def test_bad_override_syntax_is_named() -> None:
    with pytest.raises(ConfigError, match=r"expected --section\.field VALUE"):
        parse_override_args(["align.lam", "0.1"])
    with pytest.raises(ConfigError, match="missing value"):
        parse_override_args(["--align.lam"])


def test_stored_config_round_trips_and_lists_every_field() -> None:
    cfg = resolve("paper", 2)
    assert from_dict(PipelineConfig, asdict(cfg)) == cfg
    names = {name for name, _, _ in config_fields(cfg)}
    assert {"align.lam", "enq.queries", "reward.learning_rate", "streamplot.resolution",
            "raw.steps", "ensemble.steps"} <= names
    with pytest.raises(ConfigError, match="no such field"):
        from_dict(PipelineConfig, {**asdict(cfg), "bogus": 1})
    assert apply_overrides(cfg, {}) == cfg


def test_a_field_added_later_enters_content_keys_only_when_set() -> None:
    """Records keyed before ``AlignConfig.blends`` existed stay valid: the field is left out of
    the key settings at its default and is in them once set."""
    from dataclasses import asdict, fields, replace

    from enquery.align.trainer import AlignConfig
    from enquery.configuration import KEY_WHEN_SET, key_settings

    cfg = AlignConfig()
    settings = key_settings(cfg)
    added = {f.name for f in fields(AlignConfig) if f.metadata.get(KEY_WHEN_SET)}
    assert {"blends", "confirm_episodes", "confirm_seed", "confirm_confidence", "confirm_fallbacks",
            "lam_choices", "improvement_level", "online_steps",
            "conservative_weight"} <= added
    # Five defaults changed after their records: those enter the key at today's default.
    changed = {"failure_value", "improvement_level", "choice_measure", "blends", "online_steps"}
    assert added & set(settings) == changed
    assert settings == {k: json.loads(json.dumps(v)) for k, v in asdict(cfg).items()
                        if k not in added - changed}
    old = replace(cfg, failure_value="none", improvement_level=None, choice_measure="return",
                  blends=(), online_steps=0)
    assert not added & set(key_settings(old))
    assert key_settings(replace(cfg, blends=(0.5,)))["blends"] == [0.5]
    assert key_settings(replace(cfg, confirm_episodes=200))["confirm_episodes"] == 200
    assert key_settings(replace(cfg, confirm_fallbacks=2))["confirm_fallbacks"] == 2
    assert key_settings(replace(cfg, lam_choices=(0.5,)))["lam_choices"] == [0.5]
    assert key_settings(replace(cfg, online_steps=100))["online_steps"] == 100


def test_an_added_field_whose_default_changed_keys_the_new_default() -> None:
    """A default that changes after records were made enters the key (those records used the
    old behaviour), and setting the old value back finds them again."""
    from dataclasses import dataclass, replace

    from enquery.configuration import added_field, key_settings

    @dataclass(frozen=True)
    class Cfg:
        a: int = 1
        b: bool = added_field(True, recorded=False)

    assert key_settings(Cfg()) == {"a": 1, "b": True}
    assert key_settings(replace(Cfg(), b=False)) == {"a": 1}
    # A record written before the field existed is read back with the behaviour it had.
    from enquery.configuration import from_dict
    assert from_dict(Cfg, {"a": 2}) == Cfg(a=2, b=False)
    assert from_dict(Cfg, {"a": 2, "b": True}) == Cfg(a=2, b=True)
