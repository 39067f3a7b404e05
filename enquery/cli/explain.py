"""Explainability and browsing commands: stream plots and rerun recordings."""

from __future__ import annotations

from pathlib import Path

import typer

from enquery.cli.app import app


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
    try:
        return evaluation_scenes(int(seed), int(index or 0) + 1, config)[int(index or 0)]
    except ValueError as exc:
        raise typer.BadParameter(f"--scene {spec!r}: neither a scene file nor SEED:INDEX") from exc


@app.command()
def streamplot(
    policy: list[str] = typer.Argument(None, help="Policy folders, optionally NAME=FOLDER "
                                                  "(default: the shipped pi_raw)."),
    scene: str = typer.Option("2026:0", help="Scene JSON file or SEED:INDEX of evaluation scenes."),
    resolution: float = typer.Option(0.25, min=0.05),
    size: float = typer.Option(12.0, min=1.0, help="Grid edge in metres, centred on the scene."),
    lidar: str = typer.Option("planar", help="'planar' (fast, numpy) or 'pybullet'."),
    out: Path = typer.Option(Path("streamplot.png")),
) -> None:
    """Paper figure c1: settled driving directions over a traversal heat map, per policy."""
    import time

    from enquery import paths
    from enquery.agents.policy_io import load_policy
    from enquery.explain.flow_field import GridSpec, flow_field
    from enquery.explain.stream_plot import plot_stream_plots

    specs = policy or [f"RAW={paths.RAW_POLICY}"]
    spec = GridSpec(resolution=resolution, size=size, lidar=lidar)
    fields, config, room = {}, None, None
    t0 = time.perf_counter()
    for item in specs:
        name, _, folder = item.rpartition("=")
        loaded = load_policy(Path(folder))
        config = config or loaded.env_config
        room = room or _scene(scene, config)
        fields[name or Path(folder).name] = flow_field(loaded.act, room, config, spec)  # type: ignore[arg-type]
    plot_stream_plots(fields, room, config, out)  # type: ignore[arg-type]
    typer.echo(f"wrote {out} ({len(fields)} panels, {time.perf_counter() - t0:.1f} s)")


@app.command()
def record(
    source: str = typer.Argument(..., help="Policy or ensemble folder, or DATASET[@vNNNN] "
                                           "(trajectory pool, query pairs or labels)."),
    out: Path = typer.Option(Path("recording.rrd"), help="The .rrd file to write."),
    episodes: int = typer.Option(10, min=1, help="Episodes (or query pairs) to record."),
    seed: int = typer.Option(2026, help="Evaluation scenes for policy rollouts."),
    reward_model: Path = typer.Option(None, "--reward-model", help="Also log R_hat per step."),
    streamplot: bool = typer.Option(False, help="Also log the stream plot (policies)."),
    spawn: bool = typer.Option(False, help="Open the rerun viewer on the file."),
) -> None:
    """Write a rerun recording of rollouts, query pairs or a stream plot (view: rerun FILE)."""
    from enquery.viz.record_job import run_record

    result = run_record(source, out, episodes=episodes, seed=seed, reward_model=reward_model,
                        streamplot=streamplot, spawn=spawn)
    typer.echo(f"wrote {result['out']} ({result['kind']}, {len(result['entities'])} entities); "
               f"open it with: rerun {result['out']}")
