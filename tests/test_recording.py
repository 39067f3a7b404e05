"""rerun recordings, checked with rerun's own tooling (rrd verify / print)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from enquery.envs import EnvConfig, Scene
from enquery.explain.flow_field import GridSpec, flow_field
from enquery.rollouts.rollout import rollout
from enquery.rollouts.scripted import GoToGoalController
from enquery.viz.recording import log_flow_field, log_query_pair, log_rollouts, recording


def rrd(*args: str) -> str:
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    out = subprocess.run([sys.executable, "-m", "rerun_cli", "rrd", *args], capture_output=True,
                         text=True, env=env, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout + out.stderr


def rows_per_entity(path: Path) -> dict[str, int]:
    text = rrd("print", str(path))
    rows: dict[str, int] = {}
    for n, entity in re.findall(r"with (\d+) rows .*? - (/\S+) - data columns", text):
        rows[entity] = rows.get(entity, 0) + int(n)
    return rows


def test_rollout_recording_holds_entities_and_time_points(
        config: EnvConfig, open_scene: Scene, wall_scene: Scene, tmp_path: Path) -> None:
    trajectories = rollout(GoToGoalController(config), [open_scene, wall_scene], config)
    out = tmp_path / "rollouts.rrd"
    with recording(out) as rec:
        paths = log_rollouts(rec, trajectories, config, score=lambda t: -t.human_distance[1:])
        log_query_pair(rec, 7, trajectories[0], trajectories[1], config)
    assert out.is_file() and not list(tmp_path.glob(".*.tmp"))
    assert "verified without error" in rrd("verify", str(out))
    rows = rows_per_entity(out)
    for path, t in zip(paths, trajectories, strict=True):
        assert rows[f"/{path}/robot"] == len(t) + 1  # one pose per time point 0..T
        assert rows[f"/{path}/lidar"] == len(t) + 1
        assert rows[f"/{path}/reward"] == len(t)
        assert rows[f"/{path}/reward_model"] == len(t)
        assert rows[f"/{path}/scene/human"] == 1
    assert rows["/query_7/a/robot"] == len(trajectories[0]) + 1
    assert rows["/query_7/b/robot"] == len(trajectories[1]) + 1
    assert rows[f"/{paths[0]}/heading"] == len(trajectories[0]) + 1  # heading arrows
    assert rows["/query_7/a/frame"] == rows["/query_7/b/frame"] == 1  # each side framed, named


def test_stream_plot_recording(config: EnvConfig, wall_scene: Scene, tmp_path: Path) -> None:
    field = flow_field(GoToGoalController(config), wall_scene, config,
                       GridSpec(resolution=0.5, size=4.0, max_steps=30))
    out = tmp_path / "stream.rrd"
    with recording(out) as rec:
        log_flow_field(rec, "streamplot", field, wall_scene, config)
    rrd("verify", str(out))
    rows = rows_per_entity(out)
    assert rows["/streamplot/heat"] == 1 and rows["/streamplot/flow"] == 1
    assert int(np.sum(field.counts > 0)) > 0


def test_interrupted_recording_leaves_no_file(config: EnvConfig, open_scene: Scene,
                                              tmp_path: Path) -> None:
    out = tmp_path / "broken.rrd"
    try:
        with recording(out) as rec:
            log_rollouts(rec, rollout(GoToGoalController(config), [open_scene], config), config)
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    assert not out.exists() and not list(tmp_path.iterdir())


def test_record_command_on_a_published_dataset(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from enquery import paths
    from enquery.cli import app

    out = tmp_path / "labels.rrd"
    result = CliRunner().invoke(app, ["record", str(paths.DATASETS / "enq_labels_oracle"),
                                      "--out", str(out), "--record.episodes", "2"])
    assert result.exit_code == 0, result.output
    rows = rows_per_entity(out)
    assert sum(1 for e in rows if e.endswith("/a/robot")) == 2
    bad = CliRunner().invoke(app, ["record", str(tmp_path), "--out", str(tmp_path / "x.rrd")])
    assert bad.exit_code == 2 and "neither a checkpoint folder" in bad.output


def test_a_label_recording_marks_the_preferred_side(tmp_path: Path) -> None:
    """One view per pair, and the preferred side's frame says so (checked in rerun's own
    dump of the recording)."""
    from typer.testing import CliRunner

    from enquery import paths
    from enquery.cli import app
    from enquery.queries.dataset import read_labels

    out = tmp_path / "labels.rrd"
    result = CliRunner().invoke(app, ["record", str(paths.DATASETS / "enq_labels_oracle"),
                                      "--out", str(out), "--record.episodes", "3"])
    assert result.exit_code == 0, result.output
    labels = read_labels(paths.DATASETS / "enq_labels_oracle")
    first = sorted(labels.preferences)[:3]
    dump = rrd("print", "-vvvv", str(out))  # the most verbose level prints whole labels
    prefs = [labels.preferences[q] for q in first]
    assert dump.count("A: preferred by oracle") == prefs.count(1.0)
    assert dump.count("B: preferred by oracle") == prefs.count(0.0)
    assert dump.count(": equal by oracle") == 2 * prefs.count(0.5)


def _entities_under(rows: dict[str, int], path: str) -> bool:
    return any(e == path or e.startswith(path.rstrip("/") + "/") for e in rows)


def test_every_view_holds_data_the_label_is_queryable_and_the_source_is_named(tmp_path: Path) -> None:
    """The recordings `enquery record` writes, read back with rerun's own reader: every view of
    the blueprint shows logged entities (no empty R_hat view without a reward model), each
    labelled pair has its label as components, and the recording's properties name the
    dataset's version and content hash."""
    from enquery import paths
    from enquery.jobs.record import run_record
    from enquery.queries.dataset import read_labels

    labels = read_labels(paths.DATASETS / "enq_labels_oracle", "v0001")
    for source, model in ((f"{paths.DATASETS / 'enq_labels_oracle'}@v0001", None),
                          (str(paths.DATASETS / "enq_pool"), paths.CARDS / "reward_enq_oracle"),
                          (str(paths.RAW_POLICY), None)):
        out = tmp_path / f"{Path(source).name}.rrd"
        result = run_record(source, out, episodes=2, reward_model=model)
        rows = rows_per_entity(out)
        assert ("R_hat per step" in result["views"]) == (model is not None)
        for view, entities in result["views"].items():
            assert entities and all(_entities_under(rows, e) for e in entities), (source, view)
        assert "/__properties/source" in rows
    verbose = rrd("print", "-vvv", str(tmp_path / "enq_labels_oracle@v0001.rrd"))
    assert labels.version.content_hash in verbose and "v0001" in verbose
    for pair in list(labels.queries.pairs)[:2]:
        assert rows_per_entity(tmp_path / "enq_labels_oracle@v0001.rrd")[f"/query_{pair.query_id}/label"] == 1
