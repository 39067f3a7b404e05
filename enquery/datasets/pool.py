"""Trajectory pools as versioned datasets in the LeRobot v3.0 layout (no videos).

Each version folder holds ``meta/info.json``, ``meta/stats.json``, ``meta/tasks.parquet``,
``meta/episodes/chunk-000/file-000.parquet`` and ``data/chunk-000/file-000.parquet`` as
lerobot 0.4.4 reads them (see ``LEROBOT_V3.md``), plus the manifest of
:mod:`enquery.datasets.versions`.

A trajectory of T steps becomes T frames (state t, action t, reward t, done after t); the final
state T, which has no action, is kept in the episode row (``enquery/final_*`` columns) so that
reading a pool gives back the exact :class:`~enquery.rollouts.Trajectory` values.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from enquery.datasets.arrow import DatasetError, column_matrix, fixed_size_list
from enquery.datasets.card import write_dataset_card
from enquery.datasets.version_write import write_version
from enquery.datasets.versions import Version, open_version
from enquery.envs.scene import Scene
from enquery.rollouts.trajectory import Trajectory

POOL_KIND = "trajectory-pool"
FPS = 5  # control period 0.2 s
TASK = "navigate to the goal past the human"
DATA_FILE = "data/chunk-000/file-000.parquet"
EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}


POLAR_NAMES = ("goal_distance/10m", "goal_bearing/pi", "human_distance/10m", "human_bearing/pi")


def state_names(obs_dim: int) -> list[str]:
    """What each dimension of ``observation.state`` is, with its normalisation (see
    :class:`enquery.envs.social_nav.SocialNavEnv`): the polar stream, then the lidar bins."""
    return [*POLAR_NAMES, *(f"lidar_{i:02d}/6m" for i in range(obs_dim - len(POLAR_NAMES)))]


def _features(obs_dim: int) -> dict[str, dict[str, Any]]:
    def f(dtype: str, *shape: int) -> dict[str, Any]:
        return {"dtype": dtype, "shape": list(shape), "names": None}

    return {
        "observation.state": {"dtype": "float32", "shape": [obs_dim],
                              "names": state_names(obs_dim)},
        "observation.pose": {"dtype": "float32", "shape": [3], "names": ["x", "y", "heading"]},
        "observation.human_distance": f("float32", 1),
        "observation.goal_distance": f("float32", 1),
        # normalised to [-1, 1]: v = 0.25 (a0 + 1) m/s, omega = pi a1 rad/s
        "action": {"dtype": "float32", "shape": [2], "names": ["v_normalised", "omega_normalised"]},
        "next.reward": f("float32", 1),
        "next.done": f("bool", 1),
        "next.loop": f("bool", 1),
        "timestamp": f("float32", 1),
        "frame_index": f("int64", 1),
        "episode_index": f("int64", 1),
        "index": f("int64", 1),
        "task_index": f("int64", 1),
    }


def _frame_columns(trajectories: Sequence[Trajectory]) -> dict[str, np.ndarray]:
    lengths = [len(t) for t in trajectories]
    ends = [t.outcome != "unfinished" for t in trajectories]
    done = np.concatenate([np.arange(n) == n - 1 if end else np.zeros(n, bool)
                           for n, end in zip(lengths, ends, strict=True)])
    frame_index = np.concatenate([np.arange(n) for n in lengths])
    return {
        "observation.state": np.concatenate([t.observations[:-1] for t in trajectories]),
        "observation.pose": np.concatenate([t.poses[:-1] for t in trajectories]).astype(np.float32),
        "observation.human_distance": np.concatenate(
            [t.human_distance[:-1] for t in trajectories]).astype(np.float32),
        "observation.goal_distance": np.concatenate(
            [t.goal_distance[:-1] for t in trajectories]).astype(np.float32),
        "action": np.concatenate([t.actions for t in trajectories]),
        "next.reward": np.concatenate([t.rewards for t in trajectories]).astype(np.float32),
        "next.done": done,
        "next.loop": np.concatenate([t.loops for t in trajectories]),
        "timestamp": (frame_index / FPS).astype(np.float32),
        "frame_index": frame_index.astype(np.int64),
        "episode_index": np.concatenate([np.full(n, i, np.int64) for i, n in enumerate(lengths)]),
        "index": np.arange(sum(lengths), dtype=np.int64),
        "task_index": np.zeros(sum(lengths), dtype=np.int64),
    }


def _stats(column: np.ndarray) -> dict[str, list[Any]]:
    values = column.reshape(len(column), -1)
    as_float = values.astype(np.float64)
    out: dict[str, list[Any]] = {
        "min": values.min(axis=0).tolist(), "max": values.max(axis=0).tolist(),
        "mean": as_float.mean(axis=0).tolist(), "std": as_float.std(axis=0).tolist(),
        "count": [len(values)],
    }
    for name, q in QUANTILES.items():
        out[name] = np.quantile(as_float, q, axis=0).tolist()
    return out


def _episode_table(trajectories: Sequence[Trajectory], frames: dict[str, np.ndarray],
                   extra: Sequence[dict[str, Any]]) -> pa.Table:
    lengths = np.array([len(t) for t in trajectories], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    n = len(trajectories)
    columns: dict[str, Any] = {
        "episode_index": pa.array(np.arange(n, dtype=np.int64)),
        "tasks": pa.array([[TASK]] * n, pa.list_(pa.string())),
        "length": pa.array(lengths),
        "data/chunk_index": pa.array(np.zeros(n, np.int64)),
        "data/file_index": pa.array(np.zeros(n, np.int64)),
        "dataset_from_index": pa.array(starts.astype(np.int64)),
        "dataset_to_index": pa.array((starts + lengths).astype(np.int64)),
    }
    for name, column in frames.items():
        per = [_stats(column[s:s + ln]) for s, ln in zip(starts, lengths, strict=True)]
        for stat in per[0]:
            columns[f"stats/{name}/{stat}"] = pa.array([p[stat] for p in per])
    columns["meta/episodes/chunk_index"] = pa.array(np.zeros(n, np.int64))
    columns["meta/episodes/file_index"] = pa.array(np.zeros(n, np.int64))
    columns["enquery/scene"] = pa.array([t.scene.to_json() for t in trajectories])
    columns["enquery/policy_id"] = pa.array([t.policy_id for t in trajectories])
    columns["enquery/outcome"] = pa.array([t.outcome for t in trajectories])
    columns["enquery/final_state"] = fixed_size_list(np.stack([t.observations[-1] for t in trajectories]))
    # float32 like the frames: a pool stores poses and distances at float32 precision.
    columns["enquery/final_pose"] = fixed_size_list(
        np.stack([t.poses[-1] for t in trajectories]).astype(np.float32))
    columns["enquery/final_human_distance"] = pa.array(
        np.array([t.human_distance[-1] for t in trajectories], dtype=np.float32))
    columns["enquery/final_goal_distance"] = pa.array(
        np.array([t.goal_distance[-1] for t in trajectories], dtype=np.float32))
    columns["enquery/extra"] = pa.array([json.dumps(e, sort_keys=True) for e in extra])
    return pa.table(columns)


def write_pool(root: Path, trajectories: Sequence[Trajectory], command: str = "",
               metadata: dict[str, Any] | None = None,
               episode_extra: Sequence[dict[str, Any]] | None = None) -> Version:
    """Write ``trajectories`` as a new version of the pool at ``root``."""
    if not trajectories:
        raise DatasetError(f"{root}: a trajectory pool needs at least one trajectory")
    empty = [i for i, t in enumerate(trajectories) if len(t) == 0]
    if empty:
        raise DatasetError(f"{root}: trajectories {empty[:5]} have no steps")
    obs_dims = {t.observations.shape[1] for t in trajectories}
    if len(obs_dims) != 1:
        raise DatasetError(f"{root}: trajectories mix observation sizes {sorted(obs_dims)}")
    extra = list(episode_extra or [{} for _ in trajectories])
    obs_dim = obs_dims.pop()
    features = _features(obs_dim)
    frames = _frame_columns(trajectories)

    def build(folder: Path) -> dict[str, Any]:
        (folder / "data/chunk-000").mkdir(parents=True)
        (folder / "meta/episodes/chunk-000").mkdir(parents=True)
        table = pa.table({name: fixed_size_list(col) for name, col in frames.items()})
        pq.write_table(table, folder / DATA_FILE, compression="zstd")
        pq.write_table(_episode_table(trajectories, frames, extra), folder / EPISODES_FILE,
                       compression="zstd")
        pd.DataFrame({"task_index": [0]}, index=[TASK]).to_parquet(folder / "meta/tasks.parquet")
        info = {
            "codebase_version": "v3.0", "robot_type": "enquery-diff-drive", "fps": FPS,
            "total_episodes": len(trajectories), "total_frames": len(frames["index"]),
            "total_tasks": 1, "chunks_size": 1000, "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200, "splits": {"train": f"0:{len(trajectories)}"},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": None, "features": features,
        }
        (folder / "meta/info.json").write_text(json.dumps(info, indent=2) + "\n")
        stats = {name: _stats(col) for name, col in frames.items()}
        (folder / "meta/stats.json").write_text(json.dumps(stats, indent=2) + "\n")
        return {"episodes": len(trajectories), "frames": len(frames["index"]),
                "observation_dim": obs_dim, **(metadata or {})}

    version = write_version(root, build, kind=POOL_KIND, command=command)
    write_dataset_card(root, "enquery trajectory pool")
    return version


def _read_parquet(path: Path) -> pa.Table:
    if not path.is_file():
        raise DatasetError(f"{path}: missing")
    try:
        return pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise DatasetError(f"{path}: not a readable parquet file ({exc})") from exc


def read_pool(root: Path, version: str | None = None) -> tuple[list[Trajectory], Version]:
    """Every trajectory of a pool version (the latest unless pinned), as written."""
    v = open_version(root, version)
    if v.manifest.get("kind") != POOL_KIND:
        raise DatasetError(f"{v.path / 'manifest.json'}: a {v.manifest.get('kind')!r} dataset, "
                           f"not a trajectory pool")
    info_path = v.file("meta/info.json")
    if not info_path.is_file():
        raise DatasetError(f"{info_path}: missing; not a LeRobot v3 dataset")
    info = json.loads(info_path.read_text())
    data = _read_parquet(v.file(DATA_FILE))
    episodes = _read_parquet(v.file(EPISODES_FILE))
    missing = [f for f in info["features"] if f not in data.column_names]
    if missing:
        raise DatasetError(f"{v.file(DATA_FILE)}: columns {missing} of meta/info.json are missing")
    obs = column_matrix(data, "observation.state")
    pose = column_matrix(data, "observation.pose").astype(np.float64)
    act = column_matrix(data, "action")
    reward = data.column("next.reward").to_numpy().astype(np.float64)
    loop = data.column("next.loop").to_numpy(zero_copy_only=False)
    d_h = data.column("observation.human_distance").to_numpy().astype(np.float64)
    d_g = data.column("observation.goal_distance").to_numpy().astype(np.float64)
    ep = episodes.to_pydict()
    final_state = column_matrix(episodes, "enquery/final_state")
    final_pose = column_matrix(episodes, "enquery/final_pose")
    out = []
    for i in range(episodes.num_rows):
        lo, hi = ep["dataset_from_index"][i], ep["dataset_to_index"][i]
        if not 0 <= lo < hi <= data.num_rows:
            raise DatasetError(f"{v.file(EPISODES_FILE)}: episode {i} spans frames {lo}:{hi} "
                               f"outside the {data.num_rows} frames of {DATA_FILE}")
        out.append(Trajectory(
            scene=Scene.from_json(ep["enquery/scene"][i]),
            observations=np.vstack([obs[lo:hi], final_state[i][None]]),
            actions=act[lo:hi], rewards=reward[lo:hi],
            poses=np.vstack([pose[lo:hi], final_pose[i][None]]),
            human_distance=np.append(d_h[lo:hi], ep["enquery/final_human_distance"][i]),
            goal_distance=np.append(d_g[lo:hi], ep["enquery/final_goal_distance"][i]),
            loops=loop[lo:hi], outcome=ep["enquery/outcome"][i],
            policy_id=ep["enquery/policy_id"][i],
        ))
    return out, v
