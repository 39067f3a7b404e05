"""Policy commands: train pi_raw and ensembles, the ensemble grid (figure a1), evaluate."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from enquery.cli.common import OVERWRITE_FILE_HELP, OVERWRITE_HELP, app, check_json_out, named
from enquery.cli.common import command_line as _command_line
from enquery.cli.options import ConfigArgs, config_command
from enquery.configs.experiments import GridConfig
from enquery.configs.jobs import EvaluateJob, TrainEnsembleJob, TrainRawJob


@config_command(app, "train-raw", TrainRawJob())
def train_raw_command(
    out: Path = typer.Option(..., help="Run folder (state/, policy/, learning curve, buffer)."),
    resume: bool = typer.Option(False, help="Continue the run in --out from its last state."),
    overwrite: bool = typer.Option(False, help="Start an existing run in --out again from step 0."),
    *, config: ConfigArgs,
) -> None:
    """Train the raw TD3 policy pi_raw (resumable, with a learning curve and a model card)."""
    from enquery.jobs.train_raw import train_raw

    job = config.build(TrainRawJob())
    policy = train_raw(out, job.raw, None, job.td3, resume=resume, command=_command_line(),
                       overwrite=overwrite)
    typer.echo(f"policy checkpoint: {policy}")


@config_command(app, "train-ensemble", TrainEnsembleJob())
def train_ensemble_command(
    policy: Path = typer.Option(None, callback=named, help="pi_raw checkpoint (default: the shipped one)."),
    buffer: str = typer.Option(None, callback=named,
                               help="pi_raw's replay buffer: DATASET\\[@vNNNN] or a parquet "
                                          "file (default: the shipped one)."),
    out: Path = typer.Option(..., help="Ensemble folder to write."),
    overwrite: bool = typer.Option(False, help=OVERWRITE_HELP),
    *, config: ConfigArgs,
) -> None:
    """Train an EnQuery ensemble with GMDR from pi_raw's weights and replay buffer."""
    from enquery import paths
    from enquery.jobs.train_ensemble import run_train_ensemble

    job = config.build(TrainEnsembleJob())
    evaluation = run_train_ensemble(
        policy or paths.RAW_POLICY, buffer or paths.RAW_BUFFER_DATASET, out, job.ensemble, job.gmdr,
        command=_command_line(), eval_seed=job.evaluation.seed,
        eval_episodes=job.evaluation.episodes, selection=job.selection, overwrite=overwrite)
    typer.echo(json.dumps({"diversity": evaluation["diversity"], **evaluation["mean"]}, indent=2))


@config_command(app, "ensemble-grid", GridConfig())
def ensemble_grid_command(
    out: Path = typer.Option(..., help="Folder for grid.json and the two heat maps."),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    ray: str = typer.Option(None, help="Ray cluster address (needs the 'ray' extra)."),
    *, config: ConfigArgs,
) -> None:
    """Paper figure a1: diversity and success rate over kappa x T (parallel over cores)."""
    from enquery import paths
    from enquery.experiments.ensemble_grid import run_grid

    result = run_grid(paths.RAW_POLICY, paths.RAW_BUFFER_DATASET, out, config.build(GridConfig()),
                      workers=workers or None, ray_address=ray)
    for row in result["rows"]:
        typer.echo(f"kappa {row['kappa']:<7} T {row['steps']:>6}: diversity "
                   f"{row['diversity']:.3f}, SR {row['success_rate']:.2f}")


@config_command(app, "evaluate", EvaluateJob())
def evaluate(
    policy: Path = typer.Argument(..., callback=named, help="Policy checkpoint folder."),
    json_out: Path | None = typer.Option(None, "--json", help="Write the metrics here."),
    overwrite: bool = typer.Option(False, help=OVERWRITE_FILE_HELP),
    card: bool = typer.Option(False, help="Also write the results into the pi_raw model card."),
    teacher: list[str] = typer.Option([], help="Judge against --against: this teacher's win "
                                      "rate on the same scenes (repeatable)."),
    reward_model: Path | None = typer.Option(None, callback=named,
                                             help="Judge against --against: P\\[policy > "
                                             "it] under this reward model."),
    against: Path | None = typer.Option(None, callback=named,
                                        help="The policy to judge against (default: the "
                                        "shipped pi_raw)."),
    save_rollouts: Path | None = typer.Option(None, help="Save the rollouts as a trajectory pool "
                                              "dataset here (a new version; `enquery score` "
                                              "reads it)."),
    *, config: ConfigArgs,
) -> None:
    """Evaluate a deterministic policy (or every member of an ensemble, with its action
    diversity) on the scenes of --evaluation.seed; with --teacher or --reward-model, also its
    win rate against pi_raw (or --against) on the same scenes."""
    from enquery.agents.ensemble.io import is_ensemble
    from enquery.fileio import atomic_write
    from enquery.jobs.evaluate import evaluate_checkpoint

    check_json_out(json_out, "evaluation", overwrite, (policy, reward_model, against))
    scenes = config.build(EvaluateJob()).evaluation
    report = evaluate_checkpoint(policy, scenes, tuple(teacher), reward_model, against,
                                 save_rollouts, _command_line())
    if card and not is_ensemble(policy):
        from enquery.agents.policy_io import load_policy
        from enquery.jobs.train_raw import rewrite_raw_card

        rewrite_raw_card(policy, load_policy(policy), report)
    text = json.dumps({"kind": "evaluation", **report}, indent=2)
    if json_out is not None:
        atomic_write(json_out, text + "\n")
    typer.echo(text)
