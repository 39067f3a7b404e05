"""The main job's command: a preset, a seed, and any config field as ``--section.field VALUE``."""

from __future__ import annotations

from pathlib import Path

import typer

from enquery.cli.common import OVERRIDABLE, app
from enquery.configuration import config_fields
from enquery.pipeline.config import PipelineConfig

_FIELDS = "\n\n".join(f"--{name} ({kind}, quick: {value!r})"
                      for name, kind, value in config_fields(PipelineConfig())
                      if name not in ("name", "seed"))


@app.command(context_settings=OVERRIDABLE,
             epilog="Overridable config fields (any of them, after the options above):\n\n"
                    + _FIELDS)
def pipeline(
    ctx: typer.Context,
    out: Path = typer.Option(Path("runs/quick"), help="Run folder (resumable)."),
    preset: str = typer.Option("quick", help="tiny | quick | paper"),
    seed: int = typer.Option(0, min=0, help="Every stage's seed (before overrides)."),
    preferences: str = typer.Option(None, help="Start from a published preference dataset "
                                               "DATASET@VERSION instead of generating queries."),
    from_scratch: bool = typer.Option(False, help="Train pi_raw and the ensemble first."),
    literal: bool = typer.Option(False, help="The paper's literal reward-model and alignment "
                                 "recipe (lambda 0.06, (s, a) inputs, 10 epochs, best-SR epoch)."),
    show_config: bool = typer.Option(False, help="Print the resolved config and exit."),
    overwrite: bool = typer.Option(False, help="Rerun a run folder that holds a run with other "
                                   "settings (its results are replaced)."),
) -> None:
    """The main job: queries, labels, reward models, alignment, evaluation, report.

    Any config field can be set after the options, e.g. --align.lam 0.1 --enq.queries 30
    --labels.teacher shorter-path; the resolved config is stored in OUT/config.json.
    """
    from enquery.configuration import parse_override_args, to_json
    from enquery.pipeline.config import resolve
    from enquery.pipeline.run import run_pipeline

    cfg = resolve(preset, seed, parse_override_args(list(ctx.args)), literal=literal)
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
