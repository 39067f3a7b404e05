"""Alignment commands: align one policy, and the paper's Table II."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from enquery.align.trainer import AlignConfig
from enquery.cli.app import OVERWRITE_HELP, app, command_line, default, user_errors
from enquery.experiments.alignment_table import TableConfig
from enquery.jobs.evaluate import EvaluateConfig


@app.command()
def align(
    out: Path = typer.Option(..., help="Folder of the aligned policy checkpoint."),
    reward_model: Path = typer.Option(..., "--reward-model", help="Reward-model folder."),
    policy: Path = typer.Option(None, help="Policy to align (default: the shipped pi_raw)."),
    buffer: str = typer.Option(None, help="Replay buffer: DATASET[@vNNNN] or a parquet file "
                                          "(default: pi_raw's shipped buffer)."),
    lam: float = typer.Option(default(AlignConfig, "lam"), "--lambda", min=0.0, max=1.0,
                              help="Weight of R_hat in r*."),
    epochs: int = typer.Option(default(AlignConfig, "epochs"), min=1),
    updates_per_epoch: int = typer.Option(default(AlignConfig, "updates_per_epoch"), min=1),
    normalisation: str = typer.Option(default(AlignConfig, "normalisation"),
                                      help="R_hat normalised over the 'buffer' or its "
                                           "'preferences' states."),
    val_episodes: int = typer.Option(default(AlignConfig, "val_episodes"), min=1,
                                     help="Validation scenes for the epoch choice."),
    eval_episodes: int = typer.Option(default(EvaluateConfig, "episodes"), min=1),
    eval_seed: int = typer.Option(default(EvaluateConfig, "seed"), min=0),
    seed: int = typer.Option(default(AlignConfig, "seed"), min=0),
    overwrite: bool = typer.Option(False, help=OVERWRITE_HELP),
) -> None:
    """Relabel the buffer with r* = lambda R_hat + (1 - lambda) r and align by batch TD3 updates."""
    from enquery import paths
    from enquery.checkpoints import CheckpointError
    from enquery.datasets.replay_buffer import DatasetError
    from enquery.jobs.align import run_align

    try:
        cfg = AlignConfig(lam=lam, epochs=epochs, updates_per_epoch=updates_per_epoch,
                          normalisation=normalisation, val_episodes=val_episodes, seed=seed)
        result = run_align(policy or paths.RAW_POLICY, buffer or str(paths.RAW_BUFFER_DATASET),
                           reward_model, out, cfg, eval_seed=eval_seed,
                           eval_episodes=eval_episodes, command=command_line(),
                           overwrite=overwrite)
    except (CheckpointError, DatasetError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    typer.echo(json.dumps({"best_epoch": result.best_epoch, **result.evaluation}, indent=2))


@app.command("alignment-table")
@user_errors
def alignment_table(
    out: Path = typer.Option(..., help="Folder for table.md, table.json, cells and policies."),
    repeats: int = typer.Option(default(TableConfig, "repeats"), min=1,
                                help="Alignment runs per configuration."),
    queries: str = typer.Option(",".join(map(str, default(TableConfig, "queries"))),
                                help="Comma-separated N_Q values."),
    epochs: int = typer.Option(default(TableConfig, "align").epochs, min=1),
    updates_per_epoch: int = typer.Option(default(TableConfig, "align").updates_per_epoch, min=1),
    val_episodes: int = typer.Option(default(TableConfig, "align").val_episodes, min=1),
    eval_episodes: int = typer.Option(default(TableConfig, "eval_episodes"), min=1),
    runs_per_task: int = typer.Option(default(TableConfig, "runs_per_task"), min=1,
                                      help="Runs batched in one process."),
    seed: int = typer.Option(default(TableConfig, "seed"), min=0),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    ray: str = typer.Option(None, help="Ray cluster address (needs the 'ray' extra)."),
) -> None:
    """Paper Table II: EnQ/BL at each N_Q aligned --repeats times, and RAW (resumable)."""
    from enquery import paths
    from enquery.experiments.alignment_table import (
        published_labels,
        render_markdown,
        run_table,
    )

    cfg = TableConfig(queries=tuple(int(q) for q in queries.split(",")), repeats=repeats,
                      runs_per_task=runs_per_task, eval_episodes=eval_episodes, seed=seed,
                      align=AlignConfig(epochs=epochs, updates_per_epoch=updates_per_epoch,
                                        val_episodes=val_episodes, seed=seed))
    table = run_table(out, cfg, paths.RAW_POLICY, str(paths.RAW_BUFFER_DATASET),
                      published_labels(paths.DATASETS), workers=workers or None, ray_address=ray)
    typer.echo(render_markdown(table))
