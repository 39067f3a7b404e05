#!/usr/bin/env python
"""Write a minimal LeRobot v3.0 dataset by hand (pyarrow + json only), then open it with
lerobot 0.4.4's LeRobotDataset offline and check every frame reads back equal.

Usage:  /tmp/lerobot_probe/venv/bin/python /tmp/lerobot_probe/make_and_load.py [ROOT] [--plain-lists]
  --plain-lists : store vector columns as list<float32> (no fixed size) and omit the
                  "huggingface" schema metadata, to show the loader casts them itself.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # must be set before huggingface_hub is imported

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

FPS = 10
N_EPISODES, EP_LEN = 2, 5
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}

# User features: name -> (dtype, shape, names)
USER_FEATURES = {
    "observation.state": ("float32", (34,), None),
    "action": ("float32", (2,), ["linear", "angular"]),
    "next.reward": ("float32", (1,), None),
    "next.done": ("bool", (1,), None),
}
DEFAULT_FEATURES = {  # must exist, exactly these dtypes/shapes (lerobot.datasets.utils.DEFAULT_FEATURES)
    "timestamp": ("float32", (1,), None),
    "frame_index": ("int64", (1,), None),
    "episode_index": ("int64", (1,), None),
    "index": ("int64", (1,), None),
    "task_index": ("int64", (1,), None),
}
FEATURES = {**USER_FEATURES, **DEFAULT_FEATURES}
TASKS = ["go to the red door", "follow the corridor"]  # task_index = position in this list


def make_frames(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Whole dataset as column arrays, rows ordered by global `index`."""
    n = N_EPISODES * EP_LEN
    ep = np.repeat(np.arange(N_EPISODES), EP_LEN).astype(np.int64)
    fi = np.tile(np.arange(EP_LEN), N_EPISODES).astype(np.int64)
    return {
        "observation.state": rng.normal(size=(n, 34)).astype(np.float32),
        "action": rng.normal(size=(n, 2)).astype(np.float32),
        "next.reward": rng.normal(size=n).astype(np.float32),
        "next.done": fi == EP_LEN - 1,
        "timestamp": (fi / FPS).astype(np.float32),
        "frame_index": fi,
        "episode_index": ep,
        "index": np.arange(n, dtype=np.int64),
        "task_index": (ep % len(TASKS)).astype(np.int64),
    }


def feature_stats(x: np.ndarray, dtype: str) -> dict[str, list]:
    """lerobot stats for one feature: every value is a list of length D (D=1 for shape (1,)),
    count is [N]. min/max keep the feature dtype (bool/int/float); the rest are float."""
    x2 = x.reshape(len(x), -1)
    xf = x2.astype(np.float64)
    out = {
        "min": x2.min(axis=0).tolist(),
        "max": x2.max(axis=0).tolist(),
        "mean": xf.mean(axis=0).tolist(),
        "std": xf.std(axis=0).tolist(),
        "count": [len(x)],
    }
    for k, q in QUANTILES.items():
        out[k] = np.quantile(xf, q, axis=0).tolist()
    return out


def pa_type(dtype: str, shape: tuple, fixed: bool) -> pa.DataType:
    base = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_()}[dtype]
    if shape == (1,):
        return base  # shape (1,) features are plain scalar columns
    assert len(shape) == 1
    return pa.list_(base, shape[0]) if fixed else pa.list_(base)


def hf_features_metadata() -> bytes:
    """Optional 'huggingface' schema metadata, identical to what datasets 4.x writes."""
    feats = {}
    for k, (dt, shape, _) in FEATURES.items():
        v = {"dtype": dt, "_type": "Value"}
        feats[k] = v if shape == (1,) else {"feature": v, "length": shape[0], "_type": "List"}
    return json.dumps({"info": {"features": feats}}).encode()


def write_dataset(root: Path, frames: dict[str, np.ndarray], plain_lists: bool = False) -> None:
    if root.exists():
        shutil.rmtree(root)
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    (root / "data" / "chunk-000").mkdir(parents=True)
    n = len(frames["index"])

    # ---- data/chunk-000/file-000.parquet : one row per frame, columns = all non-video features
    fields, arrays = [], []
    for k, (dt, shape, _) in FEATURES.items():
        t = pa_type(dt, shape, fixed=not plain_lists)
        col = frames[k]
        arr = pa.array(col.tolist() if col.ndim > 1 else col, type=t)
        fields.append(pa.field(k, t))
        arrays.append(arr)
    schema = pa.schema(fields, metadata=None if plain_lists else {b"huggingface": hf_features_metadata()})
    pq.write_table(pa.Table.from_arrays(arrays, schema=schema), root / "data/chunk-000/file-000.parquet")

    # ---- meta/tasks.parquet : pandas-style, index = task string, one int64 column task_index
    tasks = pa.table(
        {"task_index": pa.array(range(len(TASKS)), pa.int64()), "__index_level_0__": pa.array(TASKS, pa.string())}
    )
    pandas_md = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
        "attributes": {}, "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    tasks = tasks.replace_schema_metadata({b"pandas": json.dumps(pandas_md).encode()})
    pq.write_table(tasks, root / "meta/tasks.parquet")

    # ---- meta/episodes/chunk-000/file-000.parquet : one row per episode, ordered by episode_index
    rows: dict[str, list] = {k: [] for k in [
        "episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
        "dataset_from_index", "dataset_to_index"]}
    stat_cols: dict[str, list] = {}
    for e in range(N_EPISODES):
        sel = frames["episode_index"] == e
        idx = frames["index"][sel]
        rows["episode_index"].append(e)
        rows["tasks"].append(sorted({TASKS[t] for t in frames["task_index"][sel]}))
        rows["length"].append(int(sel.sum()))
        rows["data/chunk_index"].append(0)
        rows["data/file_index"].append(0)
        rows["dataset_from_index"].append(int(idx.min()))
        rows["dataset_to_index"].append(int(idx.max()) + 1)  # exclusive
        for k, (dt, _, _) in FEATURES.items():
            for s, v in feature_stats(frames[k][sel], dt).items():
                stat_cols.setdefault(f"stats/{k}/{s}", []).append(v)
    ep_arrays = {
        "episode_index": pa.array(rows["episode_index"], pa.int64()),
        "tasks": pa.array(rows["tasks"], pa.list_(pa.string())),
        **{k: pa.array(rows[k], pa.int64()) for k in list(rows)[2:]},
    }
    for col, vals in stat_cols.items():
        feat, stat = col.split("/")[1:]
        dt = FEATURES[feat][0]
        elem = pa.int64() if stat == "count" else (
            pa.bool_() if dt == "bool" and stat in ("min", "max") else
            pa.int64() if dt == "int64" and stat in ("min", "max") else pa.float64())
        ep_arrays[col] = pa.array(vals, pa.list_(elem))
    ep_arrays["meta/episodes/chunk_index"] = pa.array([0] * N_EPISODES, pa.int64())
    ep_arrays["meta/episodes/file_index"] = pa.array([0] * N_EPISODES, pa.int64())
    pq.write_table(pa.table(ep_arrays), root / "meta/episodes/chunk-000/file-000.parquet")

    # ---- meta/stats.json : dataset-wide stats, same per-feature structure
    stats = {k: feature_stats(frames[k], dt) for k, (dt, _, _) in FEATURES.items()}
    (root / "meta/stats.json").write_text(json.dumps(stats, indent=4))

    # ---- meta/info.json
    info = {
        "codebase_version": "v3.0",
        "robot_type": "testbot",
        "total_episodes": N_EPISODES,
        "total_frames": n,
        "total_tasks": len(TASKS),
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": FPS,
        "splits": {"train": f"0:{N_EPISODES}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None,
        "features": {k: {"dtype": dt, "shape": list(sh), "names": nm} for k, (dt, sh, nm) in FEATURES.items()},
    }
    (root / "meta/info.json").write_text(json.dumps(info, indent=4))


def check(root: Path, frames: dict[str, np.ndarray]) -> None:
    import huggingface_hub.constants as hfc
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    assert hfc.HF_HUB_OFFLINE, "HF_HUB_OFFLINE was not picked up"
    ds = LeRobotDataset(repo_id="local/test", root=root)
    n = len(frames["index"])
    assert len(ds) == n and ds.num_episodes == N_EPISODES and ds.fps == FPS, (len(ds), ds.num_episodes)
    for i in range(n):
        item = ds[i]
        for k, (dt, shape, _) in FEATURES.items():
            got = item[k].numpy()
            want = frames[k][i]
            assert got.shape == (() if shape == (1,) else shape), (k, got.shape)
            assert got.dtype == np.dtype(dt), (k, got.dtype)
            np.testing.assert_array_equal(got, want, err_msg=k)
        assert item["task"] == TASKS[frames["task_index"][i]], item["task"]

    # metadata as lerobot sees it
    assert ds.meta.total_frames == n and ds.meta.total_tasks == len(TASKS)
    assert list(ds.meta.tasks.index) == TASKS
    assert ds.meta.stats["observation.state"]["mean"].shape == (34,)
    assert ds.meta.stats["next.reward"]["q99"].shape == (1,)
    ep1 = ds.meta.episodes[1]
    assert (ep1["dataset_from_index"], ep1["dataset_to_index"]) == (EP_LEN, 2 * EP_LEN)

    # delta_timestamps (uses dataset_from/to_index for padding)
    ds_d = LeRobotDataset("local/test", root=root, delta_timestamps={"action": [0.0, 0.1, 0.2]})
    it = ds_d[EP_LEN - 2]  # 2nd-to-last frame of episode 0 -> last query padded
    assert it["action"].shape == (3, 2) and it["action_is_pad"].tolist() == [False, False, True]

    # episode subset
    ds_1 = LeRobotDataset("local/test", root=root, episodes=[1])
    assert len(ds_1) == EP_LEN and ds_1[0]["episode_index"].item() == 1 and ds_1[0]["index"].item() == EP_LEN

    # DataLoader batching
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
    assert batch["observation.state"].shape == (4, 34) and batch["next.done"].shape == (4,)
    print(f"OK: {n} frames / {N_EPISODES} episodes read back equal from {root}")


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    plain = "--plain-lists" in sys.argv
    root = Path(args[0] if args else "/tmp/lerobot_probe/out/local_test")
    frames = make_frames(np.random.default_rng(0))
    write_dataset(root, frames, plain_lists=plain)
    check(root, frames)


if __name__ == "__main__":
    main()
