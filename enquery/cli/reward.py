"""Reward-model commands: train, score, and the query-efficiency experiment (figure b2)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from enquery.cli.common import (
    OVERRIDABLE,
    OVERWRITE_FILE_HELP,
    OVERWRITE_HELP,
    app,
    check_json_out,
    default,
    number_list,
)
from enquery.cli.common import command_line as _command_line
from enquery.reward.train import RewardTrainConfig


@app.command("train-reward")
def train_reward_command(
    preferences: str = typer.Option(..., help="Label dataset, optionally pinned: DATASET@v0001."),
    out: Path = typer.Option(..., help="Reward-model checkpoint folder."),
    seed: int = typer.Option(default(RewardTrainConfig, "seed"), min=0),
    test_preferences: str | None = typer.Option(None, help="Test on this label dataset instead "
                                                "of a held-out 20 %."),
    ensemble: int = typer.Option(default(RewardTrainConfig, "ensemble"), min=1,
                                 help="Reward nets in an ensemble (1 = off)."),
    epochs: int = typer.Option(default(RewardTrainConfig, "epochs"), min=1),
    learning_rate: float = typer.Option(default(RewardTrainConfig, "learning_rate"), min=0.0),
    batch_pairs: int = typer.Option(default(RewardTrainConfig, "batch_pairs"), min=1),
    steps: int = typer.Option(default(RewardTrainConfig, "steps"), min=0,
                              help="Optimisation steps instead of epochs (0 = epochs)."),
    weight_decay: float = typer.Option(default(RewardTrainConfig, "weight_decay"), min=0.0),
    val_fraction: float = typer.Option(default(RewardTrainConfig, "val_fraction"), min=0.0,
                                       max=0.9, help="Held out for the best epoch/step choice."),
    inputs: str = typer.Option(default(RewardTrainConfig, "inputs"),
                               help="state-action | state | polar | human"),
    overwrite: bool = typer.Option(False, help=OVERWRITE_HELP),
    diagnostics: bool = typer.Option(True, help="Diagnose what the model learnt on replay-"
                                     "buffer states (about 40 % of the time)."),
) -> None:
    """Train the Bradley-Terry reward model R_hat(s, a) on a preference dataset."""
    from enquery.jobs.reward import run_train_reward

    cfg = RewardTrainConfig(epochs=epochs, learning_rate=learning_rate,
                            batch_pairs=batch_pairs, seed=seed, ensemble=ensemble,
                            steps=steps, weight_decay=weight_decay,
                            val_fraction=val_fraction, inputs=inputs)
    report = run_train_reward(preferences, out, cfg, test_preferences,
                              command=_command_line(), overwrite=overwrite,
                              diagnostics=diagnostics,
                              progress=lambda line: typer.echo(line, err=True))
    typer.echo(json.dumps(report.to_dict(), indent=2))


@app.command()
def score(
    reward_model: Path = typer.Argument(..., help="Reward-model checkpoint folder."),
    trajectories: str = typer.Argument(..., help="Trajectory pool (DATASET or DATASET@v0001) or "
                                       "a single .parquet file of frames."),
    json_out: Path | None = typer.Option(None, "--json", help="Write per-step rewards here."),
    overwrite: bool = typer.Option(False, help=OVERWRITE_FILE_HELP),
) -> None:
    """Per-step rewards and per-episode returns of a trajectory pool under a reward model."""
    from enquery.datasets.versions import parse_ref
    from enquery.fileio import atomic_write
    from enquery.jobs.reward import run_score

    check_json_out(json_out, "scores", overwrite, (reward_model, parse_ref(trajectories)[0]))
    report = run_score(reward_model, trajectories)
    text = json.dumps({"kind": "scores", **report})
    if json_out is not None:
        atomic_write(json_out, text + "\n")
    returns = [e["return"] for e in report["episodes"]]
    typer.echo(f"{len(returns)} episodes, mean return {sum(returns) / len(returns):.3f}")


@app.command("query-efficiency",
             context_settings=OVERRIDABLE)
def query_efficiency_command(
    ctx: typer.Context,
    out: Path = typer.Option(..., help="Folder for query_efficiency.json and the plot."),
    enq: Path = typer.Option(None, help="EnQ label dataset (default: the published one)."),
    bl: Path = typer.Option(None, help="BL label dataset (default: the published one)."),
    counts: str = typer.Option("3,6,9,12,15,18,24,30,45,60", help="N_Q values."),
    repeats: int = typer.Option(10, min=1),
    seed: int = typer.Option(0, min=0),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    literal: bool = typer.Option(False, help="The paper's literal reward-model recipe."),
) -> None:
    """Paper figure b2: reward-model accuracy vs N_Q for EnQ and BL, native and cross-tested.

    Reward-model fields can be set after the options, e.g. --reward.inputs state.
    """
    from enquery import paths
    from enquery.configuration import apply_overrides, parse_override_args
    from enquery.experiments.query_efficiency import run_query_efficiency

    overrides = parse_override_args(list(ctx.args))
    bad = sorted(k for k in overrides if not k.startswith("reward."))
    if bad:
        raise typer.BadParameter(f"--{bad[0]}: only --reward.FIELD overrides are accepted here")
    reward = RewardTrainConfig()
    reward = apply_overrides(reward.literal() if literal else reward,
                             {k.removeprefix("reward."): v for k, v in overrides.items()})
    labels = {"enq": str(enq or paths.DATASETS / "enq_labels_oracle"),
              "bl": str(bl or paths.DATASETS / "bl_labels_oracle")}
    result = run_query_efficiency(labels, out, number_list(counts, "--counts", int, 1), repeats,
                                  seed, workers or None, reward=reward)
    for row in result["summary"]:
        typer.echo(f"{row['method']:>3} on {row['test']:>3}  N_Q {row['n_queries']:>3}: "
                   f"{row['mean']:.3f} +/- {row['std']:.3f}  (Spearman d_h "
                   f"{row['spearman_human_distance']:+.2f})")


@app.command("active-queries", context_settings=OVERRIDABLE)
def active_queries_command(
    ctx: typer.Context,
    out: Path = typer.Option(..., help="Folder for active_queries.json, the plot and cells."),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    show_config: bool = typer.Option(False, help="Print the resolved config and exit."),
) -> None:
    """Active vs uniform queries (EnQ and BL): accuracy vs N_Q, optional aligned cells (resumable).

    Any ActiveExperimentConfig field can be set after the options, e.g. --methods enq
    --selections uniform,disagreement --counts 3,6,15 --repeats 10
    --align_cells enq-disagreement,bl-uniform (aligns those cells at N_Q = align_queries).
    """
    from enquery import paths
    from enquery.configuration import apply_overrides, parse_override_args, to_json
    from enquery.experiments.active_queries import ActiveExperimentConfig, run_active_experiment

    cfg = apply_overrides(ActiveExperimentConfig(), parse_override_args(list(ctx.args)))
    if show_config:
        typer.echo(to_json(cfg), nl=False)
        return
    labels = {m: str(paths.DATASETS / f"{m}_labels_oracle") for m in ("enq", "bl")}
    result = run_active_experiment(out, cfg, labels, workers or None)
    for row in result["summary"]:
        accs = "  ".join(f"on {m}: {row[f'accuracy_on_{m}']:.3f}" for m in cfg.methods)
        typer.echo(f"{row['method']:>3}-{row['select']:<12} N_Q {row['n_queries']:>3}  {accs}  "
                   f"(Spearman d_h {row['spearman_human_distance']:+.2f})")
    for row in result.get("alignment", {}).get("rows", []):
        typer.echo(f"{row['name']}: min(d_h) {row['min_human_distance']:.2f} m, "
                   f"SR {100 * row['success_rate']:.1f} %")
