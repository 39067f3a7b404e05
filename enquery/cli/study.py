"""``enquery study``: a preference study with several real people (docs/study.md)."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from enquery.cli.common import GuardedTyper, app, command_line, named
from enquery.cli.options import ConfigArgs, config_command
from enquery.study.config import SimulateJob, StudyAlignJob, StudyReportJob, StudySettings

study_app = GuardedTyper(no_args_is_help=True,
                         help="A preference study with several people: serve, report, align.")
app.add_typer(study_app, name="study")

STUDY_HELP = "The study folder."
SHOW_HELP = "Print the resolved config and exit."


def _settings(config: ConfigArgs) -> StudySettings | None:
    return config.build(StudySettings()) if config.overrides else None


@config_command(study_app, "new", StudySettings())
def new(
    queries: Path = typer.Option(..., callback=named, help="Query dataset the study asks."),
    out: Path = typer.Option(..., help="New study folder."),
    *, config: ConfigArgs,
) -> None:
    """Make a study: the order of every participant, the check pairs and the link tokens."""
    from enquery.study.store import create_study

    study = create_study(out, queries, config.build(StudySettings()), command_line())
    typer.echo(f"{out}: {len(study.plans)} participants, {len(study.queries.pairs)} queries "
               f"and {len(next(iter(study.plans.values())).items) - len(study.queries.pairs)} "
               "attention checks each; serve it with `enquery study serve --out "
               f"{out}`")


@config_command(study_app, "serve", StudySettings())
def serve(
    out: Path = typer.Option(..., help="Study folder (made on the first call with --queries)."),
    queries: Path | None = typer.Option(None, callback=named,
                                        help="Query dataset (to make the study)."),
    host: str = typer.Option("127.0.0.1", help="Address to listen on; 0.0.0.0 serves the LAN."),
    port: int = typer.Option(8766, help="Port (0 = any free one)."),
    link_host: str | None = typer.Option(None, help="The address participants' links name "
                                         "(default: --host, or 127.0.0.1 for 0.0.0.0)."),
    *, config: ConfigArgs,
) -> None:
    """Serve every participant's link until all answered (or Ctrl-C); then export the labels."""
    from tqdm import tqdm

    from enquery.study.app import StudyApp
    from enquery.study.export import export_study
    from enquery.study.journal import StudyJournal
    from enquery.study.server import StudyServer
    from enquery.study.store import serve_study

    study, made = serve_study(out, queries, _settings(config), command_line())
    journal = StudyJournal(study.journal_path, study.plan_sha256,
                           {p: len(plan.items) for p, plan in study.plans.items()})
    server = StudyServer(StudyApp(study, journal), host, port)
    links = server.links(study.tokens(), link_host)
    typer.echo(("made " if made else "continuing ") + f"{out}; each participant opens their "
               "own link (keep them private):", err=True)
    for p, link in links.items():
        typer.echo(f"  {p}: {link}", err=True)
    server.serve_in_background()
    total = sum(len(plan.items) for plan in study.plans.values())
    try:
        with tqdm(total=total, desc="answers", unit="answer") as bar:
            while not server.all_answered():
                bar.n = len(journal.answers)
                bar.refresh()
                time.sleep(0.5)
            bar.n = len(journal.answers)
            bar.refresh()
    except KeyboardInterrupt:
        typer.echo("stopped; the journal keeps every answer, serve again to continue", err=True)
    finally:
        server.shutdown()
        server.server_close()
    exported = export_study(study, journal, command_line())
    _say_export(out, exported)


def _say_export(out: Path, exported: object) -> None:
    from enquery.study.export import Export

    assert isinstance(exported, Export)
    for p, v in exported.labels.items():
        o = exported.outcomes[p]
        flag = f" FLAGGED: {'; '.join(o.reasons)}" if o.flagged else ""
        typer.echo(f"{p}: " + (f"labels {v.root}@{v.name} ({v.manifest['labels']})" if v
                               else "no answers yet") + flag)
    if exported.pooled is not None:
        typer.echo(f"pooled: {exported.pooled.root}@{exported.pooled.name} "
                   f"({exported.pooled.manifest['labels']} answers)")
    typer.echo(f"study card: {out / 'README.md'}")


@config_command(study_app, "simulate", SimulateJob())
def simulate(
    study_dir: Path = typer.Argument(..., help=STUDY_HELP),
    who: str = typer.Option(..., "--as", help="Simulated participants: p01=oracle,p02=random "
                            "(a panel teacher, or random)."),
    *, config: ConfigArgs,
) -> None:
    """Answer a study as simulated participants (try a design before people take it)."""
    import numpy as np

    from enquery.errors import InvalidInputError
    from enquery.study.app import StudyApp
    from enquery.study.export import export_study
    from enquery.study.journal import StudyJournal
    from enquery.study.simulate import SimulatedParticipant, answer_all
    from enquery.study.store import serve_study
    from enquery.teachers.simulated import make_teacher

    job = config.build(SimulateJob())
    noise, seed = job.noise, job.seed
    study, _ = serve_study(study_dir, None, None)
    journal = StudyJournal(study.journal_path, study.plan_sha256,
                           {p: len(plan.items) for p, plan in study.plans.items()})
    app_ = StudyApp(study, journal)
    for k, spec in enumerate(s for s in who.split(",") if s):
        participant, _, teacher = spec.partition("=")
        if participant not in study.plans or not teacher:
            raise InvalidInputError(f"--as {spec!r}: expected PARTICIPANT=TEACHER with a "
                                    f"participant of {sorted(study.plans)}")
        if teacher != "random":
            make_teacher(teacher)
        n = answer_all(app_, participant, SimulatedParticipant(teacher, noise),
                       np.random.default_rng([seed, k]))
        typer.echo(f"{participant}: {n} answers as {teacher} (noise {noise:g})")
    _say_export(study_dir, export_study(study, journal, command_line()))


@config_command(study_app, "report", StudyReportJob())
def report(
    study_dir: Path = typer.Argument(..., help=STUDY_HELP),
    models: bool = typer.Option(True, help="Train a reward model per participant and pooled."),
    show_config: bool = typer.Option(False, help=SHOW_HELP),
    *, config: ConfigArgs,
) -> None:
    """Agreement, attention checks, response times, reward models: STUDY/report/report.md."""
    from enquery.configuration import to_json

    job = config.build(StudyReportJob())
    if show_config:
        typer.echo(to_json(job), nl=False)
        return
    from enquery.study.analysis import analyse
    from enquery.study.report import write_report

    study, exported = _exported(study_dir)
    a = analyse(study, exported, job.seed, job.resamples, reward=job.reward, folds=job.folds,
                command=command_line(), models=models)
    path = write_report(study, a, command_line())
    typer.echo(f"report: {path}")


def _exported(study_dir: Path) -> tuple:
    from enquery.study.export import export_study
    from enquery.study.journal import StudyJournal
    from enquery.study.store import serve_study

    study, _ = serve_study(study_dir, None, None)
    journal = StudyJournal(study.journal_path, study.plan_sha256,
                           {p: len(plan.items) for p, plan in study.plans.items()})
    return study, export_study(study, journal, command_line())


@config_command(study_app, "align", StudyAlignJob())
def align(
    study_dir: Path = typer.Argument(..., help=STUDY_HELP),
    judges: str = typer.Option("", help="Simulated teachers to judge every policy against RAW "
                               "(comma-separated; e.g. the ones a simulated study used)."),
    show_config: bool = typer.Option(False, help=SHOW_HELP),
    *, config: ConfigArgs,
) -> None:
    """Align pi_raw to each participant, the pool and a random-label control (the recipe)."""
    from enquery.configuration import to_json

    job = config.build(StudyAlignJob())
    if show_config:
        typer.echo(to_json(job), nl=False)
        return
    from enquery.jobs.align import AlignJob
    from enquery.study.align import align_study
    from enquery.teachers.simulated import make_teacher

    names = [j for j in judges.split(",") if j]
    study, exported = _exported(study_dir)
    results = align_study(study, exported, AlignJob(job.align, job.evaluation), job.reward,
                          job.seed, command_line(), {n: make_teacher(n) for n in names})
    for who, r in results.items():
        e = r.evaluation
        wins = ", ".join(f"{n} {(r.win_rates.get(n) or {}).get('rate') or 0:.2f}" for n in names)
        typer.echo(f"{who}: " + (f"RAW (not aligned: {r.shipped_raw})" if r.shipped_raw else
                                 f"SR {e['success_rate']:.2f}, min d_h "
                                 f"{e['min_human_distance']:.2f} m") + (f"; wins {wins}" if wins
                                                                       else ""))
