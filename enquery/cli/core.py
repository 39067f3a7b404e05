"""The commands of the first stages: demo, datasets, queries, labels, reward models, training
and evaluation of policies."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.ensemble.selection import SelectionConfig
from enquery.agents.ensemble.train import EnsembleConfig
from enquery.cli.app import OVERWRITE_HELP, app, default, user_errors
from enquery.cli.app import command_line as _command_line
from enquery.jobs.evaluate import EvaluateConfig
from enquery.jobs.queries import EnsembleQueryConfig, LabelConfig, SegmentQueryConfig
from enquery.jobs.train_raw import TrainRawConfig
from enquery.reward.train import RewardTrainConfig


@app.command()
@user_errors
def demo(
    out: Path = typer.Option(Path("runs/demo"), help="Folder for the plot and the metrics."),
    seed: int = typer.Option(0, help="Seed of the demo scenes."),
    scenes: int = typer.Option(4, min=1, help="Number of scenes to roll out."),
    policy: Path | None = typer.Option(None, help="Policy checkpoint (default: shipped pi_raw)."),
) -> None:
    """Roll out pi_raw (or --policy) on seeded scenes and write a trajectory plot."""
    from enquery import paths
    from enquery.agents.policy_io import load_policy
    from enquery.checkpoints.folder import claim_run_folder
    from enquery.envs import evaluation_scenes
    from enquery.evaluate import summarize
    from enquery.rollouts import rollout
    from enquery.viz.trajectory_plot import plot_grid, save_grid

    loaded = load_policy(policy or paths.RAW_POLICY)
    config = loaded.env_config
    scene_list = evaluation_scenes(seed, scenes, config)
    trajectories = rollout(loaded.act, scene_list, config, policy_id="pi_raw")
    result = summarize(trajectories)
    claim_run_folder(out, "demo")
    figure = save_grid(plot_grid(trajectories, config, title="pi_raw on seeded scenes"),
                       out / "trajectories.png")
    (out / "metrics.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    typer.echo(f"SR {result.success_rate:.2f}  CR {result.collision_rate:.2f}  "
               f"TR {result.timeout_rate:.2f}  min d_h {result.min_human_distance:.2f} m")
    typer.echo(f"wrote {figure} and {out / 'metrics.json'}")


datasets_app = typer.Typer(no_args_is_help=True, help="Inspect versioned datasets.")
app.add_typer(datasets_app, name="datasets")


@datasets_app.command("list")
@user_errors
def datasets_list(path: Path = typer.Argument(..., help="Dataset folder.")) -> None:
    """The versions of a dataset, oldest first."""
    from enquery.datasets.versions import LATEST, open_version, version_names

    latest = (path / LATEST).read_text().strip() if (path / LATEST).is_file() else None
    for name in version_names(path):
        v = open_version(path, name)
        mark = "*" if name == latest else " "
        typer.echo(f"{mark} {name}  {v.manifest['created']}  {v.manifest['kind']}  "
                   f"{v.content_hash[:12]}  parent {v.manifest['parent']}")


@datasets_app.command("show")
@user_errors
def datasets_show(path: Path = typer.Argument(...),
                  version: str | None = typer.Option(None, help="Pin a version (default latest).")
                  ) -> None:
    """The manifest of one version."""
    from enquery.datasets.versions import open_version

    typer.echo(json.dumps(open_version(path, version).manifest, indent=2))


@datasets_app.command("verify")
def datasets_verify(path: Path = typer.Argument(...)) -> None:
    """Check every file of every version against its manifest; non-zero exit on a problem."""
    from enquery.datasets.replay_buffer import DatasetError
    from enquery.datasets.versions import open_version, verify_version, version_names

    problems = []
    names = version_names(path)
    if not names:
        problems.append(f"{path}: no dataset versions")
    for name in names:
        try:
            problems += verify_version(open_version(path, name))
        except DatasetError as exc:
            problems.append(str(exc))
    for problem in problems:
        typer.echo(f"error: {problem}", err=True)
    if problems:
        raise typer.Exit(1)
    typer.echo(f"{path}: {len(names)} version(s) verified")


query_app = typer.Typer(no_args_is_help=True, help="Generate query datasets.")
app.add_typer(query_app, name="query")


@query_app.command("ensemble")
@user_errors
def query_ensemble(
    ensemble: Path = typer.Option(None, help="Ensemble folder (default: the shipped one)."),
    queries: int = typer.Option(default(EnsembleQueryConfig, "queries"), min=1),
    seed: int = typer.Option(default(EnsembleQueryConfig, "seed"), min=0),
    out: Path = typer.Option(..., help="Query dataset folder."),
    pool: Path | None = typer.Option(None, help="Trajectory pool folder (default: OUT-pool)."),
) -> None:
    """EnQ queries: all members from the same start, usable trajectories paired at random."""
    from enquery import paths
    from enquery.jobs.queries import make_ensemble_queries

    pv, qv = make_ensemble_queries(ensemble or paths.ENSEMBLE, EnsembleQueryConfig(queries, seed),
                                   out, pool or out.with_name(out.name + "-pool"), _command_line())
    typer.echo(f"pool {pv.root}@{pv.name} ({pv.manifest['episodes']} episodes); "
               f"queries {qv.root}@{qv.name} ({qv.manifest['queries']})")


@query_app.command("segments")
@user_errors
def query_segments(
    policy: Path = typer.Option(None, help="pi_raw checkpoint (default: the shipped one)."),
    queries: int = typer.Option(default(SegmentQueryConfig, "queries"), min=1),
    segment_length: int = typer.Option(default(SegmentQueryConfig, "segment_length"), min=1),
    episodes: int = typer.Option(default(SegmentQueryConfig, "episodes"), min=1,
                                 help="pi_raw trajectories in the pool."),
    seed: int = typer.Option(default(SegmentQueryConfig, "seed"), min=0),
    out: Path = typer.Option(..., help="Query dataset folder."),
    pool: Path | None = typer.Option(None, help="Trajectory pool folder (default: OUT-pool)."),
) -> None:
    """BL queries (Christiano et al. 2017): uniform k-step segment pairs of a pi_raw pool."""
    from enquery import paths
    from enquery.jobs.queries import make_segment_queries

    cfg = SegmentQueryConfig(queries, segment_length, episodes, seed)
    pv, qv = make_segment_queries(policy or paths.RAW_POLICY, cfg, out,
                                  pool or out.with_name(out.name + "-pool"), _command_line())
    typer.echo(f"pool {pv.root}@{pv.name} ({pv.manifest['episodes']} episodes); "
               f"queries {qv.root}@{qv.name} ({qv.manifest['queries']})")


@app.command()
def label(
    queries: Path = typer.Option(..., help="Query dataset folder."),
    teacher: str = typer.Option(default(LabelConfig, "teacher"),
                                help="oracle, shorter-path, smoother-path, pass-left, pass-right,"
                                "  bpref-oracle/-stoc/-mistake/-myopic/-skip/-equal"),
    seed: int = typer.Option(default(LabelConfig, "seed"), min=0),
    out: Path = typer.Option(..., help="Label dataset folder."),
    port: int = typer.Option(8765, help="With --teacher human: port on 127.0.0.1 (0 = any)."),
    journal: Path | None = typer.Option(None, help="With --teacher human: the answer journal "
                                        "(default OUT.journal.jsonl); a restart resumes it."),
) -> None:
    """Label every query of a dataset with a simulated teacher, or a person in the browser."""
    from enquery.datasets.replay_buffer import DatasetError
    from enquery.jobs.queries import label_by_human, label_queries

    try:
        if teacher == "human":
            def ready(url: str) -> None:
                typer.echo(f"open {url} in a browser; Ctrl-C stops (answers are kept)", err=True)

            human = label_by_human(queries, out, port, journal, _command_line(), on_ready=ready)
            typer.echo(f"labels {human.root}@{human.name} ({human.manifest['labels']} by a person)"
                       if human else "no answers yet; nothing written")
            return
        v = label_queries(queries, LabelConfig(teacher, seed), out, _command_line())
    except (DatasetError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    typer.echo(f"labels {v.root}@{v.name} ({v.manifest['labels']} by {teacher})")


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
) -> None:
    """Train the Bradley-Terry reward model R_hat(s, a) on a preference dataset."""
    from enquery.checkpoints import CheckpointError
    from enquery.datasets.replay_buffer import DatasetError
    from enquery.jobs.reward import run_train_reward

    try:
        cfg = RewardTrainConfig(epochs=epochs, learning_rate=learning_rate,
                                batch_pairs=batch_pairs, seed=seed, ensemble=ensemble,
                                steps=steps, weight_decay=weight_decay,
                                val_fraction=val_fraction, inputs=inputs)
        report = run_train_reward(preferences, out, cfg, test_preferences,
                                  command=_command_line(), overwrite=overwrite)
    except (DatasetError, CheckpointError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    typer.echo(json.dumps(report.to_dict(), indent=2))


@app.command()
def score(
    reward_model: Path = typer.Argument(..., help="Reward-model checkpoint folder."),
    trajectories: str = typer.Argument(..., help="Trajectory pool (DATASET or DATASET@v0001) or "
                                       "a single .parquet file of frames."),
    json_out: Path | None = typer.Option(None, "--json", help="Write per-step rewards here."),
) -> None:
    """Per-step rewards and per-episode returns of a trajectory pool under a reward model."""
    from enquery.checkpoints import CheckpointError
    from enquery.datasets.replay_buffer import DatasetError
    from enquery.jobs.reward import run_score

    try:
        report = run_score(reward_model, trajectories)
    except (DatasetError, CheckpointError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    text = json.dumps(report)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(text + "\n")
    returns = [e["return"] for e in report["episodes"]]
    typer.echo(f"{len(returns)} episodes, mean return {sum(returns) / len(returns):.3f}")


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
    eval_episodes: int = typer.Option(default(TrainRawConfig, "eval_episodes"), min=1,
                                      help="Validation scenes per evaluation."),
    threads: int = typer.Option(default(TrainRawConfig, "threads"), min=1, help="torch threads."),
    overwrite: bool = typer.Option(False, help="Start an existing run in --out again from step 0."),
) -> None:
    """Train the raw TD3 policy pi_raw (resumable, with a learning curve and a model card)."""
    import dataclasses

    from enquery.agents.td3 import TD3Config
    from enquery.checkpoints import CheckpointError
    from enquery.envs import EnvConfig, RewardConfig
    from enquery.jobs.train_raw import train_raw

    env_cfg = dataclasses.replace(EnvConfig(), rewards=RewardConfig(progress_shaping=shaping))
    cfg = TrainRawConfig(steps=steps, seed=seed, eval_every=eval_every,
                         eval_episodes=eval_episodes, threads=threads)
    try:
        policy = train_raw(out, cfg, env_cfg, TD3Config(), resume=resume, command=_command_line(),
                           overwrite=overwrite)
    except (CheckpointError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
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
    eval_episodes: int = typer.Option(default(EvaluateConfig, "episodes"), min=1),
    select_every: int = typer.Option(
        default(SelectionConfig, "every"), min=0,
        help="Validate every N steps; each member keeps its best (0 = off)."),
    overwrite: bool = typer.Option(False, help=OVERWRITE_HELP),
) -> None:
    """Train an EnQuery ensemble with GMDR from pi_raw's weights and replay buffer."""
    from enquery import paths
    from enquery.checkpoints import CheckpointError
    from enquery.jobs.train_ensemble import run_train_ensemble

    try:
        evaluation = run_train_ensemble(
            raw or paths.RAW_POLICY, buffer or paths.RAW_REPLAY_BUFFER, out,
            EnsembleConfig(members=members, steps=steps, seed=seed), GMDRConfig(kappa=kappa),
            command=_command_line(), eval_seed=eval_seed, eval_episodes=eval_episodes,
            selection=SelectionConfig(every=select_every), overwrite=overwrite)
    except (CheckpointError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    typer.echo(json.dumps({"diversity": evaluation["diversity"], **evaluation["mean"]}, indent=2))


@app.command("ensemble-grid")
@user_errors
def ensemble_grid_command(
    out: Path = typer.Option(..., help="Folder for grid.json and the two heat maps."),
    kappas: str = typer.Option("0,0.03,0.05,0.0625,0.07,0.1", help="Comma-separated kappas."),
    steps: str = typer.Option("5000,10000,25000", help="Comma-separated T values."),
    seed: int = typer.Option(0, min=0),
    eval_seed: int = typer.Option(1000, help="Validation scenes (the grid picks kappa and T, "
                                  "so not the reported seed 2026)."),
    eval_episodes: int = typer.Option(50, min=1),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    ray: str = typer.Option(None, help="Ray cluster address (needs the 'ray' extra)."),
) -> None:
    """Paper figure a1: diversity and success rate over kappa x T (parallel over cores)."""
    from enquery import paths
    from enquery.experiments.ensemble_grid import run_grid

    result = run_grid(paths.RAW_POLICY, paths.RAW_REPLAY_BUFFER, out,
                      [float(k) for k in kappas.split(",")], [int(t) for t in steps.split(",")],
                      seed=seed, eval_seed=eval_seed, eval_episodes=eval_episodes,
                      workers=workers or None,
                      ray_address=ray)
    for row in result["rows"]:
        typer.echo(f"kappa {row['kappa']:<7} T {row['steps']:>6}: diversity "
                   f"{row['diversity']:.3f}, SR {row['success_rate']:.2f}")


@app.command("query-efficiency",
             context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
@user_errors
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
    result = run_query_efficiency(labels, out, [int(c) for c in counts.split(",")], repeats,
                                  seed, workers or None, reward=reward)
    for row in result["summary"]:
        typer.echo(f"{row['method']:>3} on {row['test']:>3}  N_Q {row['n_queries']:>3}: "
                   f"{row['mean']:.3f} +/- {row['std']:.3f}  (Spearman d_h "
                   f"{row['spearman_human_distance']:+.2f})")


@app.command()
def evaluate(
    policy: Path = typer.Argument(..., help="Policy checkpoint folder."),
    episodes: int = typer.Option(default(EvaluateConfig, "episodes"), min=1,
                                 help="Number of evaluation scenes."),
    seed: int = typer.Option(default(EvaluateConfig, "seed"), min=0,
                             help="Seed of the evaluation scene set."),
    json_out: Path | None = typer.Option(None, "--json", help="Write the metrics here."),
    card: bool = typer.Option(False, help="Also write the results into the pi_raw model card."),
) -> None:
    """Evaluate a deterministic policy (or every member of an ensemble, with its action
    diversity) on the scenes of --seed."""
    from enquery.agents.ensemble.io import is_ensemble
    from enquery.checkpoints import CheckpointError
    from enquery.datasets.replay_buffer import DatasetError
    from enquery.jobs.evaluate import evaluate_checkpoint

    try:
        report = evaluate_checkpoint(policy, EvaluateConfig(seed=seed, episodes=episodes))
        if card and not is_ensemble(policy):
            from enquery.agents.policy_io import load_policy
            from enquery.jobs.train_raw import rewrite_raw_card

            rewrite_raw_card(policy, load_policy(policy), report)
    except (CheckpointError, DatasetError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    text = json.dumps(report, indent=2)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(text + "\n")
    typer.echo(text)
