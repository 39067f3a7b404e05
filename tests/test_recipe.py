"""One alignment recipe in every command: each resolves the same align and reward sections,
apart from the fields that set its scale (threads, seeds) and the deviations listed here."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import pytest
from typer.testing import CliRunner

from enquery.align.trainer import AlignConfig
from enquery.cli import load_app
from enquery.recipes import recipe_deviations, scale_fields, with_recipe
from enquery.reward.train import RewardTrainConfig

# Every outcome field a command sets beside the recipe, and why. Nothing else may differ.
ALLOWED = {
    # Issue 54: the teacher's last word is on in the main job and off where the paper's
    # fixed-N_Q comparisons (Table II, the panel) need it off.
    ("PipelineConfig", "align"): {"teacher_check"},
}

# The command line of each command whose config carries the align and reward sections.
SHOW_CONFIG = {
    "align": ["align", "--out", "{out}", "--reward-model", "{out}", "--show-config"],
    "pipeline": ["pipeline", "--out", "{out}", "--show-config"],
    "alignment-table": ["alignment-table", "--out", "{out}", "--show-config"],
    "preference-panel": ["preference-panel", "--out", "{out}", "--show-config"],
    "active-queries": ["active-queries", "--out", "{out}", "--show-config"],
}


def _composed() -> list[type]:
    from enquery.experiments.active_queries import ActiveExperimentConfig
    from enquery.experiments.alignment_table import TableConfig
    from enquery.experiments.panel_config import PanelConfig
    from enquery.experiments.query_efficiency import EfficiencyConfig
    from enquery.jobs.align import AlignJob
    from enquery.jobs.reward import RewardJob
    from enquery.pipeline.config import PipelineConfig

    return [AlignJob, PipelineConfig, TableConfig, PanelConfig, ActiveExperimentConfig,
            EfficiencyConfig, RewardJob]


def test_no_composed_config_changes_an_outcome_field_of_the_recipe_beyond_the_listed_ones():
    seen = 0
    for cls in _composed():
        for section, fields in recipe_deviations(cls).items():
            if section not in ("align", "reward"):
                continue  # the recipe is the align and reward sections; N_Q etc. are scale
            allowed = ALLOWED.get((cls.__name__, section), set())
            assert set(fields) <= allowed, f"{cls.__name__}.{section} sets {sorted(fields)}"
            seen += 1
    assert seen >= 8  # every align and reward section above was looked at


def _outcome(section: dict[str, Any], cls: type, dropped: set[str] = frozenset()) -> dict:
    return {k: v for k, v in section.items() if k not in scale_fields(cls) | dropped}


def test_every_command_resolves_the_same_align_and_reward_sections(tmp_path):
    runner = CliRunner()
    app = load_app()
    resolved: dict[str, dict[str, Any]] = {}
    for name, args in SHOW_CONFIG.items():
        result = runner.invoke(app, [a.format(out=tmp_path / "x") for a in args])
        assert result.exit_code == 0, (name, result.output)
        resolved[name] = json.loads(result.output)
    recipe_align = _outcome(json.loads(json.dumps(dataclasses.asdict(AlignConfig()))), AlignConfig)
    recipe_reward = _outcome(dataclasses.asdict(RewardTrainConfig()), RewardTrainConfig)
    recipe_reward = json.loads(json.dumps(recipe_reward))
    with_align = [n for n, cfg in resolved.items() if "align" in cfg]
    with_reward = [n for n, cfg in resolved.items() if "reward" in cfg]
    assert {"align", "pipeline", "alignment-table", "preference-panel", "active-queries"} <= set(with_align)
    for name in with_align:
        dropped = {"teacher_check"} if name == "pipeline" else set()
        assert _outcome(resolved[name]["align"], AlignConfig, dropped) == \
            {k: v for k, v in recipe_align.items() if k not in dropped}, name
    assert resolved["pipeline"]["align"]["teacher_check"] > 0  # the main job's last word
    for name in with_reward:
        assert _outcome(resolved[name]["reward"], RewardTrainConfig) == recipe_reward, name


def test_presets_change_the_scale_and_only_tiny_shrinks_outcome_fields():
    from enquery.pipeline.config import PRESETS, TINY_OUTCOME_FIELDS

    for name, values in PRESETS.items():
        for key in values:
            section, _, field = key.partition(".")
            if section not in ("align", "reward", "raw", "ensemble") or not field:
                continue
            cls = {"align": AlignConfig, "reward": RewardTrainConfig}.get(section)
            if cls is not None and field in scale_fields(cls):
                continue
            assert name == "tiny" and key in TINY_OUTCOME_FIELDS, (name, key)


@pytest.mark.parametrize("recipe", ["default", "paper"])
def test_the_papers_literal_recipe_stays_runnable(recipe):
    cfg = with_recipe(AlignConfig(), recipe)
    if recipe == "paper":  # 3 x 10,000 offline plain TD3 updates at lambda 0.06, no blends
        assert (cfg.epochs, cfg.updates_per_epoch, cfg.lam, cfg.bc_alpha) == (3, 10_000, 0.06, 0.0)
        assert (cfg.online_steps, cfg.blends, cfg.epoch_rule) == (0, (), "success")
        from enquery.pipeline.config import preset_config

        assert preset_config("quick", "paper").align.teacher_check == 0  # the paper has none
    else:
        assert (cfg.epochs, cfg.updates_per_epoch, cfg.online_steps, cfg.val_episodes) == \
            (15, 1_000, 1_000, 200)
        assert cfg.blends == (0.25, 0.5, 0.75) and cfg.confirm_episodes == 0
