"""Policy commands: train pi_raw and ensembles, the ensemble grid (figure a1), evaluate."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.ensemble.selection import SelectionConfig
from enquery.agents.ensemble.train import EnsembleConfig
from enquery.cli.common import (
    MAX_EPISODES,
    OVERWRITE_FILE_HELP,
    OVERWRITE_HELP,
    app,
    check_json_out,
    default,
    number_list,
)
from enquery.cli.common import command_line as _command_line
from enquery.jobs.evaluate import EvaluateConfig
from enquery.jobs.train_raw import TrainRawConfig


@app.command("train-raw")
def train_raw_command(
    out: Path = typer.Option(..., help="Run folder (state/, policy/, learning curve, buffer)."),
    steps: int = typer.Option(default(TrainRawConfig, "steps"), min=1,
                              help="Environment steps in total."),
    seed: int = typer.Option(default(TrainRawConfig, "seed"), min=0, help="Training seed."),
    resume: bool = typer.Option(False, help="Continue the run in --out from its last state."),
    shaping: float = typer.Option(
        1.0, min=0.0, help="Potential-based progress shaping weight (0 = the paper's sparse "
        "reward; 1 = the shipped pi_raw's setting)."),
    eval_every: int = typer.Option(default(TrainRawConfig, "eval_every"), min=1,
                                   help="Evaluate and checkpoint every N steps."),
    eval_episodes: int = typer.Option(default(TrainRawConfig, "eval_episodes"), min=1, max=MAX_EPISODES,
                                      help="Validation scenes per evaluation."),
    threads: int = typer.Option(default(TrainRawConfig, "threads"), min=1, help="torch threads."),
    overwrite: bool = typer.Option(False, help="Start an existing run in --out again from step 0."),
) -> None:
    """Train the raw TD3 policy pi_raw (resumable, with a learning curve and a model card)."""
    import dataclasses

    from enquery.agents.td3 import TD3Config
    from enquery.envs import EnvConfig, RewardConfig
    from enquery.jobs.train_raw import train_raw

    env_cfg = dataclasses.replace(EnvConfig(), rewards=RewardConfig(progress_shaping=shaping))
    cfg = TrainRawConfig(steps=steps, seed=seed, eval_every=eval_every,
                         eval_episodes=eval_episodes, threads=threads)
    policy = train_raw(out, cfg, env_cfg, TD3Config(), resume=resume, command=_command_line(),
                       overwrite=overwrite)
    typer.echo(f"policy checkpoint: {policy}")


@app.command("train-ensemble")
def train_ensemble_command(
    raw: Path = typer.Option(None, help="pi_raw checkpoint (default: the shipped one)."),
    buffer: Path = typer.Option(None, help="pi_raw replay buffer parquet (default: shipped)."),
    out: Path = typer.Option(..., help="Ensemble folder to write."),
    members: int = typer.Option(default(EnsembleConfig, "members"), min=2, help="N_E."),
    steps: int = typer.Option(default(EnsembleConfig, "steps"), min=1,
                              help="T: environment steps per member."),
    kappa: float = typer.Option(default(GMDRConfig, "kappa"), min=0.0, help="GMDR scaling factor."),
    seed: int = typer.Option(default(EnsembleConfig, "seed"), min=0),
    eval_seed: int = typer.Option(default(EvaluateConfig, "seed"),
                                  help="Seed of the evaluation scenes for the card."),
    eval_episodes: int = typer.Option(default(EvaluateConfig, "episodes"), min=1, max=MAX_EPISODES),
    select_every: int = typer.Option(
        default(SelectionConfig, "every"), min=0,
        help="Validate every N steps; each member keeps its best (0 = off)."),
    precision: str = typer.Option(default(EnsembleConfig, "precision"), help="fp32 | bf16"),
    optimizer: str = typer.Option(default(EnsembleConfig, "optimizer"), help="adam | fused-adam"),
    overwrite: bool = typer.Option(False, help=OVERWRITE_HELP),
) -> None:
    """Train an EnQuery ensemble with GMDR from pi_raw's weights and replay buffer."""
    from enquery import paths
    from enquery.jobs.train_ensemble import run_train_ensemble

    evaluation = run_train_ensemble(
        raw or paths.RAW_POLICY, buffer or paths.RAW_REPLAY_BUFFER, out,
        EnsembleConfig(members=members, steps=steps, seed=seed, precision=precision,
                       optimizer=optimizer), GMDRConfig(kappa=kappa),
        command=_command_line(), eval_seed=eval_seed, eval_episodes=eval_episodes,
        selection=SelectionConfig(every=select_every), overwrite=overwrite)
    typer.echo(json.dumps({"diversity": evaluation["diversity"], **evaluation["mean"]}, indent=2))


@app.command("ensemble-grid")
def ensemble_grid_command(
    out: Path = typer.Option(..., help="Folder for grid.json and the two heat maps."),
    kappas: str = typer.Option("0,0.03,0.05,0.0625,0.07,0.1", help="Comma-separated kappas."),
    steps: str = typer.Option("5000,10000,25000", help="Comma-separated T values."),
    seed: int = typer.Option(0, min=0),
    eval_seed: int = typer.Option(1000, help="Validation scenes (the grid picks kappa and T, "
                                  "so not the reported seed 2026)."),
    eval_episodes: int = typer.Option(50, min=1, max=MAX_EPISODES),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    ray: str = typer.Option(None, help="Ray cluster address (needs the 'ray' extra)."),
) -> None:
    """Paper figure a1: diversity and success rate over kappa x T (parallel over cores)."""
    from enquery import paths
    from enquery.experiments.ensemble_grid import run_grid

    kappa_list = number_list(kappas, "--kappas", float, 0.0)
    step_list = number_list(steps, "--steps", int, 1)
    result = run_grid(paths.RAW_POLICY, paths.RAW_REPLAY_BUFFER, out, kappa_list, step_list,
                      seed=seed, eval_seed=eval_seed, eval_episodes=eval_episodes,
                      workers=workers or None,
                      ray_address=ray)
    for row in result["rows"]:
        typer.echo(f"kappa {row['kappa']:<7} T {row['steps']:>6}: diversity "
                   f"{row['diversity']:.3f}, SR {row['success_rate']:.2f}")


@app.command()
def evaluate(
    policy: Path = typer.Argument(..., help="Policy checkpoint folder."),
    episodes: int = typer.Option(default(EvaluateConfig, "episodes"), min=1, max=MAX_EPISODES,
                                 help="Number of evaluation scenes."),
    seed: int = typer.Option(default(EvaluateConfig, "seed"), min=0,
                             help="Seed of the evaluation scene set."),
    lidar: str = typer.Option(default(EvaluateConfig, "lidar"),
                              help="Lidar backend: pybullet (the reference) or planar (faster)."),
    json_out: Path | None = typer.Option(None, "--json", help="Write the metrics here."),
    overwrite: bool = typer.Option(False, help=OVERWRITE_FILE_HELP),
    card: bool = typer.Option(False, help="Also write the results into the pi_raw model card."),
    teacher: list[str] = typer.Option([], help="Judge against --against: this teacher's win "
                                      "rate on the same scenes (repeatable)."),
    reward_model: Path | None = typer.Option(None, help="Judge against --against: P[policy > "
                                             "it] under this reward model."),
    against: Path | None = typer.Option(None, help="The policy to judge against (default: the "
                                        "shipped pi_raw)."),
    save_rollouts: Path | None = typer.Option(None, help="Save the rollouts as a trajectory pool "
                                              "dataset here (a new version; `enquery score` "
                                              "reads it)."),
) -> None:
    """Evaluate a deterministic policy (or every member of an ensemble, with its action
    diversity) on the scenes of --seed; with --teacher or --reward-model, also its win rate
    against pi_raw (or --against) on the same scenes."""
    from enquery.agents.ensemble.io import is_ensemble
    from enquery.fileio import atomic_write
    from enquery.jobs.evaluate import evaluate_checkpoint

    check_json_out(json_out, "evaluation", overwrite, (policy, reward_model, against))

    report = evaluate_checkpoint(policy, EvaluateConfig(seed=seed, episodes=episodes, lidar=lidar),
                                 tuple(teacher), reward_model, against, save_rollouts,
                                 _command_line())
    if card and not is_ensemble(policy):
        from enquery.agents.policy_io import load_policy
        from enquery.jobs.train_raw import rewrite_raw_card

        rewrite_raw_card(policy, load_policy(policy), report)
    text = json.dumps({"kind": "evaluation", **report}, indent=2)
    if json_out is not None:
        atomic_write(json_out, text + "\n")
    typer.echo(text)
