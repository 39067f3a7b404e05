"""The command line is generated from the job configs: one spelling rule, every field an
option, one recipe behind every default."""

from __future__ import annotations

import dataclasses
import re
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from enquery.cli import app as app_module  # noqa: F401  (registers every command)
from enquery.cli import load_app
from enquery.cli.options import option_name
from enquery.recipes import RECIPE_NAMES, declared_overrides, recipe_values, with_recipe

APP = load_app()
SPELLING = re.compile(r"^--[a-z][a-z0-9]*(-[a-z0-9]+)*(\.[a-z][a-z0-9]*(-[a-z0-9]+)*)*$")


def _commands() -> dict[str, tuple[Any, object]]:
    """Every leaf command as 'name' or 'group name' -> (click command, its callback)."""
    root = typer.main.get_command(APP)
    out: dict[str, tuple[Any, object]] = {}

    def walk(group: Any, prefix: str) -> None:
        for name, cmd in group.commands.items():
            if hasattr(cmd, "commands"):
                walk(cmd, f"{prefix}{name} ")
            else:
                out[prefix + name] = (cmd, cmd.callback)

    walk(root, "")
    return out


COMMANDS = _commands()


def _leaves(cfg: object, prefix: str = "") -> list[str]:
    out = []
    for f in dataclasses.fields(cfg):  # type: ignore[arg-type]
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out += _leaves(value, prefix + f.name + ".")
        else:
            out.append(prefix + f.name)
    return out


def _generated(callback: object) -> list:
    inner = getattr(callback, "__wrapped__", callback)
    return list(getattr(inner, "config_options", []))


def test_every_option_of_every_command_follows_the_one_spelling_rule() -> None:
    bad = [(name, opt) for name, (cmd, _) in COMMANDS.items() for p in cmd.params
           for opt in (*p.opts, *p.secondary_opts) if opt.startswith("--")
           and not SPELLING.match(opt)]
    assert bad == []
    assert not [o for _, (c, _) in COMMANDS.items() for p in c.params for o in p.secondary_opts
                if o.startswith("--no-no-")]


def test_every_field_of_a_jobs_config_is_an_option_and_none_is_written_by_hand() -> None:
    configured = 0
    for name, (cmd, callback) in COMMANDS.items():
        options = _generated(callback)
        if not options:
            continue
        configured += 1
        own = {o for p in cmd.params for o in p.opts}
        generated = {o.name for o in options}
        assert generated <= own, name
        assert {option_name(o.path) for o in options} == generated
        # The job's config: each generated option is a leaf field, and every leaf is one.
        paths = {o.path for o in options}
        assert len(paths) == len(options)
        # No hand-written option restates a field of the job's config (inputs and outputs,
        # the path options, are not config fields).
        import inspect

        sig = inspect.signature(callback)  # the command's own parameters and their types
        io = {n for n, q in sig.parameters.items() if "Path" in str(q.annotation)}
        paths_ = {o for p in cmd.params for o in p.opts if p.name in io}
        hand = own - generated - paths_ - {"--recipe", "--help"}
        fields = {option_name(p.rpartition(".")[2]) for p in paths}
        assert not (hand & fields - {"--out"}), (name, hand & fields)
    # Every command that runs a job with settings has a generated config.
    without = {n for n, (_, cb) in COMMANDS.items() if not _generated(cb)}
    assert without == {"datasets list", "datasets show", "datasets verify", "score", "artefacts"}
    assert configured >= 17


@pytest.mark.parametrize("name", ["align", "pipeline", "alignment-table", "train-raw"])
def test_help_lists_every_field_with_its_default(name: str) -> None:
    _, callback = COMMANDS[name]
    help_text = CliRunner().invoke(APP, [*name.split(), "--help"], terminal_width=200).output
    for opt in _generated(callback):
        assert opt.name in help_text, opt.name


def test_field_help_comes_from_the_source_comments() -> None:
    _, callback = COMMANDS["align"]
    lam = next(o for o in _generated(callback) if o.path == "align.lam")
    assert "reward weighting factor" in lam.help and lam.default == 0.25


def test_snake_case_spelling_means_the_same_option() -> None:
    runner = CliRunner()
    kebab = runner.invoke(APP, ["pipeline", "--preset", "tiny", "--show-config",
                                "--align.updates-per-epoch", "7"])
    snake = runner.invoke(APP, ["pipeline", "--preset", "tiny", "--show-config",
                                "--align.updates_per_epoch", "7"])
    assert kebab.exit_code == snake.exit_code == 0, kebab.output + snake.output
    assert kebab.output == snake.output and '"updates_per_epoch": 7' in kebab.output


def test_bad_values_are_refused_by_the_config_naming_the_field() -> None:
    result = CliRunner().invoke(APP, ["align", "--out", "x", "--reward-model", "y",
                                      "--align.lam", "2", "--show-config"])
    assert result.exit_code == 2 and "align.lam" in result.output and "[0, 1]" in result.output
    result = CliRunner().invoke(APP, ["align", "--out", "x", "--reward-model", "y",
                                      "--recipe", "cookbook"])
    assert result.exit_code == 2 and "unknown recipe" in result.output


def test_recipe_paper_gives_the_papers_settings_on_every_command_that_aligns() -> None:
    import json

    runner = CliRunner()
    for args in (["align", "--out", "x", "--reward-model", "y"], ["pipeline"],
                 ["alignment-table", "--out", "x"], ["preference-panel", "--out", "x"]):
        out = runner.invoke(APP, [*args, "--recipe", "paper", "--show-config"])
        assert out.exit_code == 0, out.output
        cfg = json.loads(out.output)
        assert cfg["align"]["lam"] == 0.06 and cfg["align"]["bc_alpha"] == 0.0, args
        assert cfg["align"]["online_steps"] == 0, args  # the paper's alignment is offline
        assert cfg["align"]["conservative_weight"] == 0.0, args  # and its critics plain TD3
        if "reward" in cfg:
            assert cfg["reward"]["inputs"] == "state-action", args


def _composed_configs() -> list[object]:
    from enquery.experiments.active_queries import ActiveExperimentConfig
    from enquery.experiments.alignment_table import TableConfig
    from enquery.experiments.preference_panel import PanelConfig
    from enquery.experiments.query_efficiency import EfficiencyConfig
    from enquery.pipeline.config import PipelineConfig

    jobs = [cb for _, (_, cb) in COMMANDS.items() if _generated(cb)]
    configs = [ActiveExperimentConfig(), TableConfig(), PanelConfig(), EfficiencyConfig(),
               PipelineConfig()]
    assert len(jobs) >= 17
    return configs


def _check_sections(cfg: object, where: str) -> int:
    """Each section of ``cfg`` equals its class's default recipe except where ``cfg``'s class
    declares an override; recursively. Returns how many fields were compared."""
    compared = 0
    overrides = declared_overrides(type(cfg))
    for f in dataclasses.fields(cfg):  # type: ignore[arg-type]
        value = getattr(cfg, f.name)
        if not dataclasses.is_dataclass(value):
            continue
        recipe = type(value)()
        declared = overrides.get(f.name, {})
        for g in dataclasses.fields(value):
            if g.name in declared:
                assert getattr(value, g.name) == declared[g.name]
            elif not dataclasses.is_dataclass(getattr(value, g.name)):
                assert getattr(value, g.name) == getattr(recipe, g.name), \
                    f"{where}.{f.name}.{g.name} differs from {type(value).__name__}'s recipe"
                compared += 1
        compared += _check_sections(value, f"{where}.{f.name}")
    return compared


def test_cli_pipeline_and_experiments_take_every_shared_field_from_the_same_recipe() -> None:
    compared = 0
    for cfg in _composed_configs():
        compared += _check_sections(cfg, type(cfg).__name__)
    # The defaults a command's help shows are the values its job runs with.
    for name, (_, callback) in COMMANDS.items():
        for opt in _generated(callback):
            section_name = opt.path.partition(".")[0]
            if "." in opt.path and section_name in ("align", "reward", "evaluation"):
                cls = type(_section_value(name, section_name))
                declared = _job_overrides(name).get(section_name, {})
                field = opt.path.split(".", 1)[1]
                if "." not in field and field not in declared:
                    assert opt.default == getattr(cls(), field), (name, opt.path)
                    compared += 1
    assert compared > 100


def _job(name: str) -> object:
    _, callback = COMMANDS[name]
    inner = getattr(callback, "__wrapped__", callback)
    return inner.config_job  # type: ignore[attr-defined]


def _section_value(name: str, section_name: str) -> object:
    return getattr(_job(name), section_name)


def _job_overrides(name: str) -> dict:
    return declared_overrides(type(_job(name)))


def test_every_preset_is_an_override_of_the_quick_job_and_every_recipe_applies() -> None:
    from enquery.pipeline.config import PRESETS, PipelineConfig, preset_config

    base = PipelineConfig()
    for name in PRESETS:
        for recipe in RECIPE_NAMES:
            cfg = preset_config(name, recipe)
            assert cfg.align.lam == (0.06 if recipe == "paper" else base.align.lam)
    assert preset_config("quick") == dataclasses.replace(base, name="quick")
    assert recipe_values(type(base.align), "default") == {}
    assert with_recipe(base, "default") == base


EXPERIMENTS = {"alignment-table", "preference-panel", "ensemble-grid", "query-efficiency",
               "active-queries", "reward-inputs"}


def test_every_experiment_resumes_runs_on_ray_and_records_its_config_the_same_way() -> None:
    """Each experiment command takes --workers and --ray, and its runner plans its cells
    through the one runs layer (enquery.runs.cells.CellPlan, which writes config.json)."""
    import ast
    from pathlib import Path

    import enquery.experiments as experiments

    for name in EXPERIMENTS:
        cmd, _ = COMMANDS[name]
        opts = {o for p in cmd.params for o in p.opts}
        assert {"--workers", "--ray", "--out"} <= opts, name
    users = set()
    for file in Path(experiments.__file__).parent.glob("*.py"):
        tree = ast.parse(file.read_text())
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                 and n.module == "enquery.runs.cells" for a in n.names}
        pools = [n for n in ast.walk(tree) if isinstance(n, ast.Name)
                 and n.id in ("ProcessPoolExecutor", "StageRunner")]
        assert not pools, f"{file.name} runs its own pool or stages: use enquery.runs"
        if "CellPlan" in names:
            users.add(file.stem)
    assert {"alignment_table", "preference_panel", "ensemble_grid", "query_efficiency",
            "active_queries", "active_alignment", "reward_inputs"} <= users


def test_an_experiment_records_its_resolved_config(tmp_path) -> None:
    import json

    from enquery.experiments.query_efficiency import EfficiencyConfig
    from enquery.runs.cells import CellPlan

    cfg = EfficiencyConfig(counts=(3,), repeats=1)
    plan = CellPlan(tmp_path / "x", "query-efficiency", cfg)
    assert json.loads((plan.out / "config.json").read_text())["counts"] == [3]


@pytest.mark.parametrize("args, new", [
    (["query", "active", "--rounds", "2", "--out", "x"], "--queries.active.rounds"),
    (["query", "active", "--select", "uniform", "--out", "x"], "--queries.active.select"),
    (["streamplot", "--size", "4"], "--streamplot.size"),
    (["align", "--lambda", "0.5", "--reward-model", "x", "--out", "y"], "--align.lam"),
    (["train-raw", "--shaping", "1", "--out", "x"], "--raw.progress-shaping"),
    (["train-ensemble", "--raw", "x", "--out", "y"], "--policy"),
    (["train-raw", "--steps", "10", "--out", "x"], "--raw.steps"),
])
def test_an_old_spelling_is_told_its_new_name(args, new):
    from typer.testing import CliRunner

    from enquery.cli import app

    result = CliRunner().invoke(app, args)
    old = next(a for a in args if a.startswith("--"))
    assert result.exit_code == 2 and f"No such option: {old}" in result.output
    assert f"Possible options: {new})" in result.output, result.output
