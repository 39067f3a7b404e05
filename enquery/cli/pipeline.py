"""The main job's command."""

from __future__ import annotations

from pathlib import Path

import typer

from enquery.cli.app import app


@app.command()
def pipeline(
    out: Path = typer.Option(Path("runs/quick"), help="Run folder (resumable)."),
    preset: str = typer.Option("quick", help="tiny | quick | paper"),
    seed: int = typer.Option(0),
    preferences: str = typer.Option(None, help="Start from a published preference dataset "
                                               "DATASET@VERSION instead of generating queries."),
    from_scratch: bool = typer.Option(False, help="Train pi_raw and the ensemble first."),
) -> None:
    """The main job: queries, labels, reward models, alignment, evaluation, report."""
    from enquery.pipeline.config import preset as get_preset
    from enquery.pipeline.run import run_pipeline

    result = run_pipeline(out, get_preset(preset, seed), preferences=preferences,
                          from_scratch=from_scratch)
    typer.echo(f"\npipeline finished in {result['wall_s']:.0f} s "
               f"(ran {len(result['ran'])} stages, skipped {len(result['skipped'])})")
    for name in ("report.md", "evaluation.json", "streamplots.png", "trajectories.png"):
        typer.echo(f"  {out / name}")
    typer.echo(f"  models in {out / 'models'}, datasets in {out / 'datasets'}")
    typer.echo(f"  browse the rollouts: rerun {out / 'recording.rrd'}")
