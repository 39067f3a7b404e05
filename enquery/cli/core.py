"""Commands for data: the demo, dataset inspection, queries and labels."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from enquery.cli.common import GuardedTyper, app, named
from enquery.cli.common import command_line as _command_line
from enquery.cli.options import ConfigArgs, config_command
from enquery.configs.jobs import ActiveQueryJob, DemoJob, EnsembleQueryJob, LabelJob, SegmentQueryJob


@config_command(app, "demo", DemoJob())
def demo(
    out: Path = typer.Option(Path("runs/demo"), help="Folder for the plot and the metrics."),
    policy: Path | None = typer.Option(None, callback=named,
                                       help="Policy checkpoint (default: shipped pi_raw)."),
    *, config: ConfigArgs,
) -> None:
    """Roll out pi_raw (or --policy) on seeded scenes and write a trajectory plot."""
    from enquery import paths
    from enquery.jobs.demo import run_demo

    r = run_demo(policy or paths.RAW_POLICY, out, config.build(DemoJob()).demo)
    typer.echo(f"SR {r['success_rate']:.2f}  CR {r['collision_rate']:.2f}  "
               f"TR {r['timeout_rate']:.2f}  min d_h {r['min_human_distance']:.2f} m")
    typer.echo(f"wrote {out / 'trajectories.png'} and {out / 'metrics.json'}")


datasets_app = GuardedTyper(no_args_is_help=True, help="Inspect versioned datasets.")
app.add_typer(datasets_app, name="datasets")


@datasets_app.command("list")
def datasets_list(path: Path = typer.Argument(..., callback=named, help="Dataset folder.")) -> None:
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
def datasets_verify(path: Path = typer.Argument(..., callback=named)) -> None:
    """Check LATEST and every file of every version against its manifest (exit 1 on a
    problem), and remove staging folders a killed write left behind."""
    from enquery.datasets.version_write import remove_stale_staging
    from enquery.datasets.versions import dataset_problems, version_names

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


@config_command(query_app, "ensemble", EnsembleQueryJob())
def query_ensemble(
    ensemble: Path = typer.Option(None, callback=named, help="Ensemble folder (default: the shipped one)."),
    out: Path = typer.Option(..., help="Query dataset folder."),
    pool: Path | None = typer.Option(None, help="Trajectory pool folder (default: OUT-pool)."),
    *, config: ConfigArgs,
) -> None:
    """EnQ queries: all members from the same start, usable trajectories paired at random."""
    from enquery import paths
    from enquery.jobs.queries import make_ensemble_queries

    pv, qv = make_ensemble_queries(ensemble or paths.ENSEMBLE, config.build(EnsembleQueryJob()).enq,
                                   out, pool or out.with_name(out.name + "-pool"), _command_line())
    typer.echo(f"pool {pv.root}@{pv.name} ({pv.manifest['episodes']} episodes); "
               f"queries {qv.root}@{qv.name} ({qv.manifest['queries']})")


@config_command(query_app, "segments", SegmentQueryJob())
def query_segments(
    policy: Path = typer.Option(None, callback=named, help="pi_raw checkpoint (default: the shipped one)."),
    out: Path = typer.Option(..., help="Query dataset folder."),
    pool: Path | None = typer.Option(None, help="Trajectory pool folder (default: OUT-pool)."),
    *, config: ConfigArgs,
) -> None:
    """BL queries (Christiano et al. 2017): uniform k-step segment pairs of a pi_raw pool."""
    from enquery import paths
    from enquery.jobs.queries import make_segment_queries

    pv, qv = make_segment_queries(policy or paths.RAW_POLICY, config.build(SegmentQueryJob()).bl,
                                  out, pool or out.with_name(out.name + "-pool"), _command_line())
    typer.echo(f"pool {pv.root}@{pv.name} ({pv.manifest['episodes']} episodes); "
               f"queries {qv.root}@{qv.name} ({qv.manifest['queries']})")


PORT_HELP = "With --labels.teacher human: port on 127.0.0.1 (0 = any)."


@config_command(query_app, "active", ActiveQueryJob())
def query_active(
    port: int = typer.Option(8765, help=PORT_HELP),
    ensemble: Path | None = typer.Option(None, callback=named, help="With --queries.method enq: the ensemble "
                                         "(default: the shipped one)."),
    policy: Path | None = typer.Option(None, callback=named,
                                       help="With --queries.method bl: pi_raw (default: "
                                       "the shipped one)."),
    out: Path = typer.Option(..., help="Query dataset folder (one version per round)."),
    pool: Path | None = typer.Option(None, help="Candidate pool folder (default: OUT-pool)."),
    labels: Path | None = typer.Option(None, help="Label dataset folder, one version per round "
                                       "(default: OUT-labels)."),
    *, config: ConfigArgs,
) -> None:
    """Active queries: label a round, retrain a reward ensemble, ask where it is least sure.

    Resumable: run it again with the same options and it continues after the last round. With
    --labels.teacher human, one labelling page serves every round.
    """
    from enquery import paths
    from enquery.jobs.active_queries import make_active_queries

    job = config.build(ActiveQueryJob())
    src = ((ensemble or paths.ENSEMBLE) if job.queries.method == "enq"
           else (policy or paths.RAW_POLICY))
    pv, qv, lv = make_active_queries(
        src, job.queries, out, pool or out.with_name(out.name + "-pool"),
        labels or out.with_name(out.name + "-labels"), job.labels,
        _command_line(), progress=typer.echo, port=port,
        on_ready=lambda url: typer.echo(f"labelling page: {url} (Ctrl-C stops; run the same "
                                        "command again to continue)"))
    typer.echo(f"pool {pv.root}@{pv.name}; queries {qv.root}@{qv.name} ({qv.manifest['queries']}, "
               f"round {qv.manifest['round']}); labels {lv.root}@{lv.name} ({lv.manifest['labels']})")


@config_command(app, "label", LabelJob())
def label(
    queries: Path = typer.Option(..., callback=named, help="Query dataset folder."),
    out: Path = typer.Option(..., help="Label dataset folder."),
    port: int = typer.Option(8765, help=PORT_HELP),
    journal: Path | None = typer.Option(None, help="With --labels.teacher human: the answer "
                                        "journal (default OUT.journal.jsonl); a restart resumes "
                                        "it."),
    *, config: ConfigArgs,
) -> None:
    """Label every query of a dataset with a simulated teacher, or a person in the browser."""
    from enquery.jobs.queries import label_queries

    cfg = config.build(LabelJob()).labels

    def ready(url: str) -> None:
        typer.echo(f"open {url} in a browser; Ctrl-C stops (answers are kept)", err=True)

    v = label_queries(queries, cfg, out, _command_line(), port, journal, on_ready=ready)
    typer.echo("no answers yet; nothing written" if v is None else
               f"labels {v.root}@{v.name} ({v.manifest['labels']} by "
               f"{'a person' if cfg.teacher == 'human' else cfg.teacher})")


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
