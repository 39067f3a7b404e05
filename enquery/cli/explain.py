"""Explainability and browsing commands: stream plots and rerun recordings."""

from __future__ import annotations

from pathlib import Path

import typer

from enquery.cli.common import OVERWRITE_FILE_HELP, app, named
from enquery.cli.options import ConfigArgs, config_command
from enquery.configs.jobs import RecordJob, StreamPlotJob


def _scene(spec: str, config: object) -> object:
    """A scene JSON file, or SEED:INDEX into the evaluation scenes of SEED."""
    from enquery.envs.config import EnvConfig
    from enquery.envs.scene import Scene, evaluation_scenes, validate_scene

    assert isinstance(config, EnvConfig)
    path = Path(spec)
    if path.is_file():
        try:
            return validate_scene(Scene.from_json(path.read_text()), config)
        except (ValueError, KeyError, TypeError) as exc:
            raise typer.BadParameter(f"{path}: not a valid scene ({exc})") from exc
    seed, _, index = spec.partition(":")
    if not (seed.isdigit() and (index.isdigit() or not index)):
        raise typer.BadParameter(f"--scene {spec!r}: neither a scene file nor SEED:INDEX "
                                 "(two integers >= 0)")
    return evaluation_scenes(int(seed), int(index or 0) + 1, config)[int(index or 0)]


@config_command(app, "streamplot", StreamPlotJob())
def streamplot(
    policy: list[str] = typer.Argument(None, help="Policy folders, optionally NAME=FOLDER "
                                                  "(default: the shipped pi_raw)."),
    scene: str = typer.Option("2026:0", help="Scene JSON file or SEED:INDEX of evaluation scenes."),
    out: Path = typer.Option(Path("streamplot.png")),
    overwrite: bool = typer.Option(False, help=OVERWRITE_FILE_HELP),
    *, config: ConfigArgs,
) -> None:
    """Paper figure c1: settled driving directions over a traversal heat map, per policy."""
    from enquery import paths
    from enquery.agents.policy_io import load_policy
    from enquery.fileio import check_output_file
    from enquery.jobs.streamplot import run_streamplot

    specs = policy or [f"RAW={paths.RAW_POLICY}"]
    folders = {}
    for item in specs:
        name, _, folder = item.rpartition("=")
        folders[name or Path(folder).name] = paths.resolve_path(folder)
    cfg = config.build(StreamPlotJob()).streamplot
    room = _scene(scene, load_policy(next(iter(folders.values()))).env_config)
    inputs = (*folders.values(), *([Path(scene)] if Path(scene).is_file() else []))
    check_output_file(out, "stream-plot", overwrite, inputs)
    result = run_streamplot(folders, room, cfg, out, overwrite=overwrite)  # type: ignore[arg-type]
    typer.echo(f"wrote {out} ({result.panels} panels, {result.wall_s:.1f} s)")


@config_command(app, "record", RecordJob())
def record(
    source: str = typer.Argument(..., callback=named, help="Policy or ensemble folder, or DATASET\\[@vNNNN] "
                                           "(trajectory pool, query pairs or labels)."),
    out: Path = typer.Option(Path("recording.rrd"), help="The .rrd file to write."),
    reward_model: Path = typer.Option(None, "--reward-model", callback=named,
                                      help="Also log R_hat per step."),
    spawn: bool = typer.Option(False, help="Open the rerun viewer on the file."),
    overwrite: bool = typer.Option(False, help=OVERWRITE_FILE_HELP),
    *, config: ConfigArgs,
) -> None:
    """Write a rerun recording of rollouts, query pairs or a stream plot (view: rerun FILE)."""
    from enquery.jobs.record import run_record

    cfg = config.build(RecordJob()).record
    result = run_record(source, out, episodes=cfg.episodes, seed=cfg.seed,
                        reward_model=reward_model, streamplot=cfg.streamplot, spawn=spawn,
                        overwrite=overwrite,
                        progress=lambda line: typer.echo(line, err=True))
    typer.echo(f"wrote {result['out']} ({result['kind']}, {len(result['entities'])} entities); "
               f"open it with: rerun {result['out']}")
