"""The main job's command: a preset, and any field of its config as ``--section.field VALUE``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from enquery.cli.common import app, named
from enquery.cli.options import ConfigArgs, config_command
from enquery.pipeline.config import PipelineConfig


@config_command(app, "pipeline", PipelineConfig(), skip=("name",))
def pipeline(
    out: Path = typer.Option(Path("runs/quick"), help="Run folder (resumable)."),
    preset: str = typer.Option("quick", help="tiny | quick | paper (a scale: overrides of the "
                               "quick job, whose values the settings below show)"),
    preferences: str = typer.Option(None, callback=named, help="Start from a published preference dataset "
                                               "DATASET@VERSION instead of generating queries."),
    from_scratch: bool = typer.Option(False, help="Train pi_raw and the ensemble first."),
    show_config: bool = typer.Option(False, help="Print the resolved config and exit."),
    overwrite: bool = typer.Option(False, help="Rerun a run folder that holds a run with other "
                                   "settings (its results are replaced)."),
    *, config: ConfigArgs,
) -> None:
    """The main job: queries, labels, reward models, alignment, evaluation, report.

    --seed sets every stage's seed (before the other settings); the resolved config is stored
    in OUT/config.json.
    """
    from enquery.configuration import ConfigError, to_json
    from enquery.pipeline.config import resolve
    from enquery.pipeline.run import run_pipeline

    overrides = dict(config.overrides)
    seed_text = overrides.pop("seed", "0")
    if not seed_text.isdigit():
        raise ConfigError(f"seed: {seed_text!r} is not an integer >= 0")
    cfg = resolve(preset, int(seed_text), overrides, recipe=config.recipe)
    if show_config:
        typer.echo(to_json(cfg), nl=False)
        return
    result = run_pipeline(out, cfg, preferences=preferences, from_scratch=from_scratch,
                          overwrite=overwrite)
    typer.echo(f"\npipeline finished in {result['wall_s']:.0f} s "
               f"(ran {len(result['ran'])} stages, skipped {len(result['skipped'])})")
    for name in ("report.md", "config.json", "evaluation.json", "streamplots.png",
                 "trajectories.png"):
        typer.echo(f"  {out / name}")
    typer.echo(f"  models in {out / 'models'}, datasets in {out / 'datasets'}")
    typer.echo(f"  browse the rollouts: rerun {out / 'recording.rrd'}")
    evaluation = result["stages"].get("evaluate") or {}
    raw = evaluation.get("RAW", {})
    for name, summary in (result["stages"].get("align") or {}).items():
        if not isinstance(summary, dict) or name not in evaluation:
            continue
        r = evaluation[name]
        shown = f"{name}: RAW (not aligned; report.md says why)" if summary.get("shipped_raw") else name
        rates: dict[str, Any] = r.get("win_rates", {})
        first: dict[str, Any] = next(iter(rates.values()), {})
        win = first.get("rate")
        typer.echo(f"  {shown}: min(d_h) {r['min_human_distance']:.2f} m (RAW "
                   f"{raw.get('min_human_distance', float('nan')):.2f}), SR "
                   f"{100 * r['success_rate']:.0f} % (RAW {100 * raw.get('success_rate', float('nan')):.0f})"
                   + (f", win vs RAW {win:.2f}" if win is not None else ""))
