"""Reward-model commands: train, score, and the query-efficiency experiment (figure b2)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from enquery.cli.common import OVERWRITE_FILE_HELP, OVERWRITE_HELP, app, check_json_out, named
from enquery.cli.common import command_line as _command_line
from enquery.cli.options import ConfigArgs, config_command
from enquery.configs.experiments import ActiveExperimentConfig, EfficiencyConfig, RewardInputsConfig
from enquery.configs.jobs import RewardJob


@config_command(app, "train-reward", RewardJob())
def train_reward_command(
    preferences: str = typer.Option(..., callback=named,
                                    help="Label dataset, optionally pinned: DATASET@v0001."),
    out: Path = typer.Option(..., help="Reward-model checkpoint folder."),
    test_preferences: str | None = typer.Option(None, callback=named,
                                                help="Test on this label dataset instead "
                                                "of a held-out 20 %."),
    overwrite: bool = typer.Option(False, help=OVERWRITE_HELP),
    diagnostics: bool = typer.Option(True, help="Diagnose what the model learnt on replay-"
                                     "buffer states (about 40 % of the time)."),
    *, config: ConfigArgs,
) -> None:
    """Train the Bradley-Terry reward model R_hat(s, a) on a preference dataset."""
    from enquery.jobs.reward import run_train_reward

    report = run_train_reward(preferences, out, config.build(RewardJob()).reward, test_preferences,
                              command=_command_line(), overwrite=overwrite,
                              diagnostics=diagnostics,
                              progress=lambda line: typer.echo(line, err=True))
    typer.echo(json.dumps(report.to_dict(), indent=2))


@app.command()
def score(
    reward_model: Path = typer.Argument(..., callback=named, help="Reward-model checkpoint folder."),
    trajectories: str = typer.Argument(..., callback=named,
                                       help="Trajectory pool (DATASET or DATASET@v0001) or "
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


@config_command(app, "query-efficiency", EfficiencyConfig())
def query_efficiency_command(
    out: Path = typer.Option(..., help="Folder for query_efficiency.json and the plot."),
    enq: Path = typer.Option(None, callback=named, help="EnQ label dataset (default: the published one)."),
    bl: Path = typer.Option(None, callback=named, help="BL label dataset (default: the published one)."),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    ray: str = typer.Option(None, help="Ray cluster address (needs the 'ray' extra)."),
    *, config: ConfigArgs,
) -> None:
    """Paper figure b2: reward-model accuracy vs N_Q for EnQ and BL, native and cross-tested
    (resumable)."""
    from enquery import paths
    from enquery.experiments.query_efficiency import run_query_efficiency

    cfg = config.build(EfficiencyConfig())
    labels = {"enq": str(enq or paths.DATASETS / "enq_labels_oracle"),
              "bl": str(bl or paths.DATASETS / "bl_labels_oracle")}
    result = run_query_efficiency(labels, out, cfg, workers or None, ray)
    for row in result["summary"]:
        typer.echo(f"{row['method']:>3} on {row['test']:>3}  N_Q {row['n_queries']:>3}: "
                   f"{row['mean']:.3f} +/- {row['std']:.3f}  (Spearman d_h "
                   f"{row['spearman_human_distance']:+.2f})")


@config_command(app, "active-queries", ActiveExperimentConfig())
def active_queries_command(
    out: Path = typer.Option(..., help="Folder for active_queries.json, the plot and cells."),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    ray: str = typer.Option(None, help="Ray cluster address (needs the 'ray' extra)."),
    show_config: bool = typer.Option(False, help="Print the resolved config and exit."),
    *, config: ConfigArgs,
) -> None:
    """Active vs uniform queries (EnQ and BL): accuracy vs N_Q, optional aligned cells (resumable).

    --align-cells enq-disagreement,bl-uniform aligns those cells at N_Q = --align-queries.
    """
    from enquery import paths
    from enquery.configuration import to_json
    from enquery.experiments.active_queries import run_active_experiment

    cfg = config.build(ActiveExperimentConfig())
    if show_config:
        typer.echo(to_json(cfg), nl=False)
        return
    labels = {m: str(paths.DATASETS / f"{m}_labels_oracle") for m in ("enq", "bl")}
    result = run_active_experiment(out, cfg, labels, workers or None, ray)
    for row in result["summary"]:
        accs = "  ".join(f"on {m}: {row[f'accuracy_on_{m}']:.3f}" for m in cfg.methods)
        typer.echo(f"{row['method']:>3}-{row['select']:<12} N_Q {row['n_queries']:>3}  {accs}  "
                   f"(Spearman d_h {row['spearman_human_distance']:+.2f})")
    for row in result.get("alignment", {}).get("rows", []):
        typer.echo(f"{row['name']}: min(d_h) {row['min_human_distance']:.2f} m, "
                   f"SR {100 * row['success_rate']:.1f} %")


@config_command(app, "reward-inputs", RewardInputsConfig())
def reward_inputs_command(
    out: Path = typer.Option(..., help="Folder for reward_inputs.json / .md and cells."),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    ray: str = typer.Option(None, help="Ray cluster address (needs the 'ray' extra)."),
    *, config: ConfigArgs,
) -> None:
    """Which reward inputs learn a preference they were not told about, from N_Q labels, on
    held-out pairs of every teacher (resumable)."""
    from enquery.experiments.reward_inputs import run

    run(out, config.build(RewardInputsConfig()), workers or None, ray)
    typer.echo((out / "reward_inputs.md").read_text(), nl=False)
