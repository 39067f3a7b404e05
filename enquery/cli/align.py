"""Alignment commands: align one policy, the paper's Table II, the preference panel."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from enquery.cli.common import OVERWRITE_HELP, app, command_line, named
from enquery.cli.options import ConfigArgs, config_command
from enquery.configs.experiments import TableConfig
from enquery.configs.jobs import AlignJob
from enquery.experiments.panel_config import PanelConfig

WORKERS_HELP = "Processes (0 = one per core)."
RAY_HELP = "Ray cluster address (needs the 'ray' extra)."
SHOW_HELP = "Print the resolved config and exit."


@config_command(app, "align", AlignJob())
def align(
    out: Path = typer.Option(..., help="Folder of the aligned policy checkpoint."),
    reward_model: Path = typer.Option(..., "--reward-model", callback=named, help="Reward-model folder."),
    policy: Path = typer.Option(None, callback=named, help="Policy to align (default: the shipped pi_raw)."),
    buffer: str = typer.Option(None, callback=named,
                               help="Replay buffer: DATASET\\[@vNNNN] or a parquet file "
                                          "(default: pi_raw's shipped buffer)."),
    overwrite: bool = typer.Option(False, help=OVERWRITE_HELP),
    show_config: bool = typer.Option(False, help=SHOW_HELP),
    *, config: ConfigArgs,
) -> None:
    """Relabel the buffer with r* = lambda R_hat + (1 - lambda) r and align by batch TD3 updates."""
    from enquery import paths
    from enquery.configuration import to_json
    from enquery.jobs.align import run_align

    job = config.build(AlignJob())
    if show_config:
        typer.echo(to_json(job), nl=False)
        return
    result = run_align(policy or paths.RAW_POLICY, buffer or str(paths.RAW_BUFFER_DATASET),
                       reward_model, out, job, command=command_line(), overwrite=overwrite)
    typer.echo(json.dumps({"best_epoch": result.best_epoch, "shipped_raw": result.shipped_raw,
                           **result.evaluation}, indent=2))


@config_command(app, "alignment-table", TableConfig())
def alignment_table(
    out: Path = typer.Option(..., help="Folder for table.md, table.json, cells and policies."),
    workers: int = typer.Option(0, help=WORKERS_HELP),
    ray: str = typer.Option(None, help=RAY_HELP),
    show_config: bool = typer.Option(False, help=SHOW_HELP),
    *, config: ConfigArgs,
) -> None:
    """Paper Table II: each method at each N_Q aligned `repeats` times, and RAW (resumable)."""
    from enquery import paths
    from enquery.configuration import to_json
    from enquery.experiments.alignment_table import published_labels, render_markdown, run_table

    cfg = config.build(TableConfig())
    if show_config:
        typer.echo(to_json(cfg), nl=False)
        return
    table = run_table(out, cfg, paths.RAW_POLICY, str(paths.RAW_BUFFER_DATASET),
                      published_labels(paths.DATASETS), workers=workers or None, ray_address=ray,
                      command=command_line())
    typer.echo(render_markdown(table))


@config_command(app, "preference-panel", PanelConfig())
def preference_panel(
    out: Path = typer.Option(..., help="Folder for panel.md, panel.json, cells and policies."),
    workers: int = typer.Option(0, help=WORKERS_HELP),
    ray: str = typer.Option(None, help=RAY_HELP),
    show_config: bool = typer.Option(False, help=SHOW_HELP),
    summary_only: bool = typer.Option(False, help="Summarise the cells finished so far; run "
                                      "none."),
    *, config: ConfigArgs,
) -> None:
    """EnQ and BL aligned to every teacher of a panel and to random labels (the control), each
    judged by every teacher against RAW (resumable)."""
    from enquery import paths
    from enquery.configuration import to_json
    from enquery.experiments.preference_panel import run_panel
    from enquery.experiments.preference_summary import render_markdown

    cfg = config.build(PanelConfig())
    if show_config:
        typer.echo(to_json(cfg), nl=False)
        return
    summary = run_panel(out, cfg, paths.RAW_POLICY, str(paths.RAW_BUFFER_DATASET), paths.DATASETS,
                        workers=workers or None, ray_address=ray, summary_only=summary_only)
    typer.echo(render_markdown(summary))
