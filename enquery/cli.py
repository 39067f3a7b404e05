"""The ``enquery`` command line: thin commands that parse arguments and call the library."""

from __future__ import annotations

import json
from pathlib import Path

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="EnQuery: ensemble queries for preference alignment of navigation policies.")


@app.callback()
def _root() -> None:
    """EnQuery: ensemble queries for preference alignment of navigation policies."""


@app.command()
def demo(
    out: Path = typer.Option(Path("runs/demo"), help="Folder for the plot and the metrics."),
    seed: int = typer.Option(0, help="Seed of the demo scenes."),
    scenes: int = typer.Option(4, min=1, help="Number of scenes to roll out."),
) -> None:
    """Roll out a driver on seeded scenes and write a trajectory plot (the main job, for now)."""
    from enquery.envs import EnvConfig, evaluation_scenes
    from enquery.evaluate import summarize
    from enquery.rollouts import rollout
    from enquery.rollouts.scripted import GoToGoalController
    from enquery.viz.trajectory_plot import plot_grid, save_grid

    config = EnvConfig()
    scene_list = evaluation_scenes(seed, scenes, config)
    trajectories = rollout(GoToGoalController(config), scene_list, config,
                           policy_id="scripted-go-to-goal")
    result = summarize(trajectories)
    out.mkdir(parents=True, exist_ok=True)
    figure = save_grid(plot_grid(trajectories, config, title="scripted go-to-goal driver"),
                       out / "trajectories.png")
    (out / "metrics.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    typer.echo(f"SR {result.success_rate:.2f}  CR {result.collision_rate:.2f}  "
               f"TR {result.timeout_rate:.2f}  min d_h {result.min_human_distance:.2f} m")
    typer.echo(f"wrote {figure} and {out / 'metrics.json'}")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
