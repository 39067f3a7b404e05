"""Commands for data: the demo, dataset inspection, queries and labels."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from enquery.active.rounds import ActiveConfig
from enquery.cli.common import MAX_EPISODES, GuardedTyper, app, default
from enquery.cli.common import command_line as _command_line
from enquery.jobs.active_queries import ActiveQueryConfig
from enquery.jobs.queries import EnsembleQueryConfig, LabelConfig, SegmentQueryConfig


@app.command()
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


datasets_app = GuardedTyper(no_args_is_help=True, help="Inspect versioned datasets.")
app.add_typer(datasets_app, name="datasets")


@datasets_app.command("list")
def datasets_list(path: Path = typer.Argument(..., help="Dataset folder.")) -> None:
    """The versions of a dataset, oldest first (* marks the one LATEST names)."""
    from enquery.datasets.versions import latest_name, open_version, version_names

    names = version_names(path)
    open_version(path, verify=False)  # a clear error for a folder that is not a dataset
    latest = latest_name(path)
    for name in names:
        v = open_version(path, name, verify=False)
        mark = "*" if name == latest else " "
        typer.echo(f"{mark} {name}  {v.manifest.get('created', '?')}  {v.manifest['kind']}  "
                   f"{v.content_hash[:12]}  parent {v.manifest.get('parent')}")


@datasets_app.command("show")
def datasets_show(path: Path = typer.Argument(...),
                  version: str | None = typer.Option(None, help="Pin a version (default latest).")
                  ) -> None:
    """The manifest of one version."""
    from enquery.datasets.versions import open_version

    typer.echo(json.dumps(open_version(path, version, verify=False).manifest, indent=2))


@datasets_app.command("verify")
def datasets_verify(path: Path = typer.Argument(...)) -> None:
    """Check LATEST and every file of every version against its manifest (exit 1 on a
    problem), and remove staging folders a killed write left behind."""
    from enquery.datasets.versions import dataset_problems, remove_stale_staging, version_names

    problems = dataset_problems(path)
    for problem in problems:
        typer.echo(f"error: {problem}", err=True)
    if problems:
        raise typer.Exit(1)
    for stale in remove_stale_staging(path):
        typer.echo(f"removed {stale} (left by an interrupted write)")
    typer.echo(f"{path}: {len(version_names(path))} version(s) verified")


query_app = GuardedTyper(no_args_is_help=True, help="Generate query datasets.")
app.add_typer(query_app, name="query")


@query_app.command("ensemble")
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
def query_segments(
    policy: Path = typer.Option(None, help="pi_raw checkpoint (default: the shipped one)."),
    queries: int = typer.Option(default(SegmentQueryConfig, "queries"), min=1),
    segment_length: int = typer.Option(default(SegmentQueryConfig, "segment_length"), min=1),
    episodes: int = typer.Option(default(SegmentQueryConfig, "episodes"), min=1, max=MAX_EPISODES,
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


@query_app.command("active")
def query_active(
    method: str = typer.Option("enq", help="enq (ensemble pairs of one scene) or bl (segments)."),
    select: str = typer.Option(default(ActiveConfig, "select"),
                               help="uniform, disagreement or entropy."),
    queries: int = typer.Option(default(ActiveConfig, "queries"), min=1, help="N_Q in all."),
    rounds: int = typer.Option(default(ActiveConfig, "rounds"), min=1),
    reward_ensemble: int = typer.Option(default(ActiveConfig, "reward_ensemble"), min=1,
                                        help="Nets of the selection model."),
    scenes: int = typer.Option(default(ActiveQueryConfig, "scenes"), min=1, max=MAX_EPISODES,
                               help="EnQ: candidate scenes; BL: pi_raw episodes."),
    candidate_pairs: int = typer.Option(default(ActiveQueryConfig, "candidate_pairs"), min=1,
                                        help="BL: segment pairs to choose from."),
    teacher: str = typer.Option(default(LabelConfig, "teacher"),
                                help="A simulated teacher, or 'human' (one labelling page "
                                "serves every round)."),
    port: int = typer.Option(8765, help="With --teacher human: port on 127.0.0.1 (0 = any)."),
    seed: int = typer.Option(default(ActiveConfig, "seed"), min=0),
    source: Path | None = typer.Option(None, help="Ensemble (EnQ) or pi_raw (BL) folder "
                                       "(default: the shipped one)."),
    out: Path = typer.Option(..., help="Query dataset folder (one version per round)."),
    pool: Path | None = typer.Option(None, help="Candidate pool folder (default: OUT-pool)."),
    labels: Path | None = typer.Option(None, help="Label dataset folder, one version per round "
                                       "(default: OUT-labels)."),
) -> None:
    """Active queries: label a round, retrain a reward ensemble, ask where it is least sure.

    Resumable: run it again with the same options and it continues after the last round.
    """
    from enquery import paths
    from enquery.jobs.active_queries import make_active_queries

    cfg = ActiveQueryConfig(method=method, scenes=scenes, candidate_pairs=candidate_pairs,
                            active=ActiveConfig(select=select, queries=queries, rounds=rounds,
                                                reward_ensemble=reward_ensemble, seed=seed))
    src = source or (paths.ENSEMBLE if method == "enq" else paths.RAW_POLICY)
    pv, qv, lv = make_active_queries(
        src, cfg, out, pool or out.with_name(out.name + "-pool"),
        labels or out.with_name(out.name + "-labels"), LabelConfig(teacher, seed),
        _command_line(), progress=typer.echo, port=port,
        on_ready=lambda url: typer.echo(f"labelling page: {url} (Ctrl-C stops; run the same "
                                        "command again to continue)"))
    typer.echo(f"pool {pv.root}@{pv.name}; queries {qv.root}@{qv.name} ({qv.manifest['queries']}, "
               f"round {qv.manifest['round']}); labels {lv.root}@{lv.name} ({lv.manifest['labels']})")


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
    from enquery.jobs.queries import label_by_human, label_queries

    if teacher == "human":
        def ready(url: str) -> None:
            typer.echo(f"open {url} in a browser; Ctrl-C stops (answers are kept)", err=True)

        human = label_by_human(queries, out, port, journal, _command_line(), on_ready=ready)
        typer.echo(f"labels {human.root}@{human.name} ({human.manifest['labels']} by a person)"
                   if human else "no answers yet; nothing written")
        return
    v = label_queries(queries, LabelConfig(teacher, seed), out, _command_line())
    typer.echo(f"labels {v.root}@{v.name} ({v.manifest['labels']} by {teacher})")


@app.command()
def artefacts(
    to: Path = typer.Option(..., "--to", help="New folder for cards/ and datasets/."),
    source: Path = typer.Option(None, "--from", help="An enquery checkout or its source "
                                "distribution (.tar.gz); default: the current enquery home."),
) -> None:
    """Copy the shipped cards and datasets beside an installed package (then set ENQUERY_HOME)."""
    from enquery import paths
    from enquery.jobs.artefacts import fetch_artefacts

    verified = fetch_artefacts(source or paths.home(), to)
    typer.echo(f"{to}: cards/ and datasets/ ({len(verified)} datasets verified); use them with\n"
               f"  export ENQUERY_HOME={to.resolve()}")
