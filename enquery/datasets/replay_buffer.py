"""A TD3 replay buffer as one zstd parquet file.

Schema (one row per transition, in insertion order):

| column | Arrow type | meaning |
| --- | --- | --- |
| ``index`` | int64 | position in the buffer |
| ``observation`` | fixed_size_list<float32>[obs_dim] | s_t (normalised, see the env docstring) |
| ``action`` | fixed_size_list<float32>[2] | a_t in [-1, 1]^2 |
| ``reward`` | float32 | r_t as trained on (the env config in the metadata says which reward) |
| ``next_observation`` | fixed_size_list<float32>[obs_dim] | s_{t+1} |
| ``done`` | bool | episode ended at t+1 (terminal or time limit) |
| ``timeout`` | bool | ended by the time limit (bootstrap through it) |

The file's schema metadata holds ``enquery.env_config`` (JSON) and ``enquery.version``.
``datasets.Dataset.from_parquet(path)`` reads it as it is.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from enquery import __version__
from enquery.datasets.arrow import DatasetError, column_matrix, fixed_size_list, read_table
from enquery.errors import InvalidInputError
from enquery.fileio import atomic_path

FIELDS = ("observation", "action", "reward", "next_observation", "done", "timeout")


def _fixed(array: np.ndarray) -> pa.Array:
    return fixed_size_list(np.asarray(array, dtype=np.float32))


def write_replay_buffer(path: Path, arrays: dict[str, np.ndarray], env_config: dict[str, Any]) -> Path:
    """Write transitions atomically (temp file, fsync, rename)."""
    n = len(arrays["reward"])
    for name in FIELDS:
        if len(arrays[name]) != n:
            raise InvalidInputError(f"replay buffer field {name!r} has {len(arrays[name])} rows, "
                                    f"expected {n}")
    table = pa.table({
        "index": pa.array(np.arange(n, dtype=np.int64)),
        "observation": _fixed(arrays["observation"]),
        "action": _fixed(arrays["action"]),
        "reward": pa.array(np.asarray(arrays["reward"], dtype=np.float32).ravel()),
        "next_observation": _fixed(arrays["next_observation"]),
        "done": pa.array(np.asarray(arrays["done"], dtype=bool).ravel()),
        "timeout": pa.array(np.asarray(arrays["timeout"], dtype=bool).ravel()),
    })
    table = table.replace_schema_metadata({
        "enquery.env_config": json.dumps(env_config, sort_keys=True),
        "enquery.version": __version__,
    })
    with atomic_path(Path(path)) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return path


def read_replay_buffer(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Transitions as numpy arrays, and the env config they were collected under."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: replay buffer file not found")
    table = read_table(path, FIELDS)
    meta = table.schema.metadata or {}
    env_config = json.loads(meta.get(b"enquery.env_config", b"{}"))

    def fixed(name: str) -> np.ndarray:
        return column_matrix(table, name)

    arrays = {
        "observation": fixed("observation"),
        "action": fixed("action"),
        "reward": table.column("reward").to_numpy(),
        "next_observation": fixed("next_observation"),
        "done": table.column("done").to_numpy(),
        "timeout": table.column("timeout").to_numpy(),
    }
    return arrays, env_config
