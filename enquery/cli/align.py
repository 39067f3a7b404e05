"""Alignment commands: align one policy, and the paper's Table II."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from enquery.align.trainer import AlignConfig
from enquery.cli.common import MAX_EPISODES, OVERRIDABLE, OVERWRITE_HELP, app, command_line, default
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
    val_episodes: int = typer.Option(default(AlignConfig, "val_episodes"), min=1, max=MAX_EPISODES,
                                     help="Validation scenes for the epoch choice."),
    eval_episodes: int = typer.Option(default(EvaluateConfig, "episodes"), min=1, max=MAX_EPISODES),
    eval_seed: int = typer.Option(default(EvaluateConfig, "seed"), min=0),
    seed: int = typer.Option(default(AlignConfig, "seed"), min=0),
    step_cost_quantile: float | None = typer.Option(
        default(AlignConfig, "step_cost_quantile"), min=0.0, max=1.0,
        help="Per-step cost c: this quantile of R_hat over the buffer (r* uses R_hat - c)."),
    no_step_cost: bool = typer.Option(False, help="No per-step cost (the paper's r*)."),
    bc_alpha: float = typer.Option(default(AlignConfig, "bc_alpha"), min=0.0,
                                   help="TD3+BC alpha (0 = plain TD3 updates)."),
    epoch_rule: str = typer.Option(default(AlignConfig, "epoch_rule"),
                                   help="'reward' (learned return above an SR floor) or "
                                        "'success' (best validation SR)."),
    sr_margin: float = typer.Option(
        default(AlignConfig, "sr_margin"), min=0.0, max=1.0,
        help="The chosen epoch's validation SR is at least RAW's minus this; RAW ships when "
             "no epoch is."),
    evidence_gate: float | None = typer.Option(
        default(AlignConfig, "evidence_gate"), min=0.0, max=1.0,
        help="Align only when the reward model's labels show a preference (permutation "
             "p-value at most this); otherwise RAW ships."),
    literal: bool = typer.Option(False, help="The paper's literal recipe at this scale "
                                 "(lambda 0.06, no cost, plain TD3, best-SR epoch)."),
    precision: str = typer.Option(default(AlignConfig, "precision"),
                                  help="fp32 | bf16 (matrix products in bfloat16)."),
    optimizer: str = typer.Option(default(AlignConfig, "optimizer"), help="adam | fused-adam"),
    val_lidar: str = typer.Option(default(AlignConfig, "val_lidar"),
                                  help="Validation rollouts' lidar: planar | pybullet."),
    overwrite: bool = typer.Option(False, help=OVERWRITE_HELP),
) -> None:
    """Relabel the buffer with r* = lambda R_hat + (1 - lambda) r and align by batch TD3 updates."""
    from enquery import paths
    from enquery.jobs.align import run_align

    cfg = AlignConfig(lam=lam, epochs=epochs, updates_per_epoch=updates_per_epoch,
                      normalisation=normalisation, val_episodes=val_episodes, seed=seed,
                      step_cost_quantile=None if no_step_cost else step_cost_quantile,
                      bc_alpha=bc_alpha, epoch_rule=epoch_rule, sr_margin=sr_margin,
                      evidence_gate=evidence_gate,
                      precision=precision, optimizer=optimizer, val_lidar=val_lidar)
    if literal:
        cfg = cfg.literal()
    result = run_align(policy or paths.RAW_POLICY, buffer or str(paths.RAW_BUFFER_DATASET),
                       reward_model, out, cfg, eval_seed=eval_seed,
                       eval_episodes=eval_episodes, command=command_line(),
                       overwrite=overwrite)
    typer.echo(json.dumps({"best_epoch": result.best_epoch, "shipped_raw": result.shipped_raw,
                           **result.evaluation}, indent=2))


@app.command("alignment-table",
             context_settings=OVERRIDABLE)
def alignment_table(
    ctx: typer.Context,
    out: Path = typer.Option(..., help="Folder for table.md, table.json, cells and policies."),
    literal: bool = typer.Option(False, help="The paper's literal reward and align recipe."),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    ray: str = typer.Option(None, help="Ray cluster address (needs the 'ray' extra)."),
    show_config: bool = typer.Option(False, help="Print the resolved config and exit."),
) -> None:
    """Paper Table II: each method at each N_Q aligned `repeats` times, and RAW (resumable).

    Any TableConfig field can be set after the options, e.g. --repeats 5 --queries 15
    --methods EnQ --eval_seed 1001 --align.lam 0.25 --reward.steps 300.
    """
    from dataclasses import replace

    from enquery import paths
    from enquery.configuration import apply_overrides, parse_override_args, to_json
    from enquery.experiments.alignment_table import published_labels, render_markdown, run_table

    cfg = TableConfig()
    if literal:
        cfg = replace(cfg, align=cfg.align.literal(), reward=cfg.reward.literal())
    cfg = apply_overrides(cfg, parse_override_args(list(ctx.args)))
    if show_config:
        typer.echo(to_json(cfg), nl=False)
        return
    table = run_table(out, cfg, paths.RAW_POLICY, str(paths.RAW_BUFFER_DATASET),
                      published_labels(paths.DATASETS), workers=workers or None, ray_address=ray)
    typer.echo(render_markdown(table))


@app.command("preference-panel", context_settings=OVERRIDABLE)
def preference_panel(
    ctx: typer.Context,
    out: Path = typer.Option(..., help="Folder for panel.md, panel.json, cells and policies."),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    ray: str = typer.Option(None, help="Ray cluster address (needs the 'ray' extra)."),
    show_config: bool = typer.Option(False, help="Print the resolved config and exit."),
    summary_only: bool = typer.Option(False, help="Summarise the cells finished so far; run "
                                      "none."),
) -> None:
    """EnQ and BL aligned to every teacher of a panel and to random labels (the control), each
    judged by every teacher against RAW (resumable).

    Any PanelConfig field can be set after the options, e.g. --teachers oracle,pass-left
    --repeats 5 --align.updates_per_epoch 1000 --eval_seed 1001.
    """
    from enquery import paths
    from enquery.configuration import apply_overrides, parse_override_args, to_json
    from enquery.experiments.preference_panel import PanelConfig, run_panel
    from enquery.experiments.preference_summary import render_markdown

    cfg = apply_overrides(PanelConfig(), parse_override_args(list(ctx.args)))
    if show_config:
        typer.echo(to_json(cfg), nl=False)
        return
    summary = run_panel(out, cfg, paths.RAW_POLICY, str(paths.RAW_BUFFER_DATASET), paths.DATASETS,
                        workers=workers or None, ray_address=ray, summary_only=summary_only)
    typer.echo(render_markdown(summary))
