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

In memory a buffer is :class:`Transitions` (frozen, validated), and :func:`load_transitions` is
its one reader: a parquet file, or a buffer dataset ``DATASET[@vNNNN]`` whose file is checked
against its version's manifest (``BUFFER_FILE`` inside the version).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from enquery import __version__, paths
from enquery.datasets.arrow import DatasetError, column_matrix, fixed_size_list, read_table
from enquery.datasets.versions import open_version, parse_ref
from enquery.errors import InvalidInputError
from enquery.fileio import atomic_path

FIELDS = ("observation", "action", "reward", "next_observation", "done", "timeout")
BUFFER_FILE = "replay_buffer.parquet"  # inside a buffer dataset's version


@dataclass(frozen=True)
class Transitions:
    """A replay buffer: n transitions (s, a, r, s', done, timeout), validated on creation."""

    observation: np.ndarray  # (n, obs_dim) float32
    action: np.ndarray  # (n, 2) float32 in [-1, 1]
    reward: np.ndarray  # (n,) float32, the reward trained on
    next_observation: np.ndarray  # (n, obs_dim) float32
    done: np.ndarray  # (n,) bool: the episode ended at t + 1 (terminal or time limit)
    timeout: np.ndarray  # (n,) bool: ended by the time limit (bootstrap through it)
    env_config: dict[str, Any] = field(default_factory=dict, compare=False)  # as collected
    label: str = field(default="", compare=False)  # where it came from, for cards
    file: Path | None = field(default=None, compare=False)  # the parquet file it was read from

    def __post_init__(self) -> None:
        n = len(self.reward)
        for name in FIELDS:
            value = np.asarray(getattr(self, name))
            if len(value) != n:
                raise InvalidInputError(f"{self.label or 'replay buffer'}: field {name!r} has "
                                        f"{len(value)} rows, expected {n}")
        obs, nxt = np.asarray(self.observation), np.asarray(self.next_observation)
        if obs.ndim != 2 or nxt.shape != obs.shape or np.asarray(self.action).shape != (n, 2):
            raise InvalidInputError(f"{self.label or 'replay buffer'}: observations {obs.shape}, "
                                    f"next {nxt.shape}, actions "
                                    f"{np.asarray(self.action).shape}: not (n, d), (n, d), (n, 2)")
        for name in ("observation", "action", "reward", "next_observation"):
            if not np.isfinite(np.asarray(getattr(self, name))).all():
                raise InvalidInputError(f"{self.label or 'replay buffer'}: {name} holds NaN or "
                                        "inf values")

    def __len__(self) -> int:
        return len(self.reward)

    @property
    def obs_dim(self) -> int:
        """The size of one observation."""
        return int(np.asarray(self.observation).shape[1])

    @property
    def terminal(self) -> np.ndarray:
        """Ended at t + 1 by a terminal state (not by the time limit): the TD target's done."""
        return np.asarray(self.done).ravel() & ~np.asarray(self.timeout).ravel()


def _fixed(array: np.ndarray) -> pa.Array:
    return fixed_size_list(np.asarray(array, dtype=np.float32))


def write_replay_buffer(path: Path, transitions: Transitions) -> Path:
    """Write transitions (and the env config they were collected under) atomically (temp file,
    fsync, rename)."""
    n = len(transitions)
    arrays = {name: getattr(transitions, name) for name in FIELDS}
    env_config = transitions.env_config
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


def read_replay_buffer(path: Path, label: str = "") -> Transitions:
    """The transitions of one parquet file (no manifest check: :func:`load_transitions` is the
    reader of published buffers)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: replay buffer file not found")
    table = read_table(path, FIELDS)
    meta = table.schema.metadata or {}
    env_config = json.loads(meta.get(b"enquery.env_config", b"{}"))
    return Transitions(
        observation=column_matrix(table, "observation"), action=column_matrix(table, "action"),
        reward=table.column("reward").to_numpy(),
        next_observation=column_matrix(table, "next_observation"),
        done=table.column("done").to_numpy(), timeout=table.column("timeout").to_numpy(),
        env_config=env_config, label=label or paths.shown(path), file=path)


def resolve_buffer(spec: str | Path) -> tuple[Path, str]:
    """A parquet file, or DATASET[@vNNNN] holding ``replay_buffer.parquet`` (its manifest checked);
    returns the file and a label naming the version (for cards)."""
    p, version = parse_ref(spec)
    if p.is_file() and not version:
        return p, paths.shown(p)
    if not p.is_dir():
        raise DatasetError(f"{p}: no replay buffer file or dataset folder")
    v = open_version(p, version)
    file = v.file(BUFFER_FILE)
    if not file.is_file():
        raise DatasetError(f"{file}: dataset {p} version {v.name} holds no {BUFFER_FILE}")
    return file, f"{paths.shown(p)}@{v.name}"


def load_transitions(spec: str | Path) -> Transitions:
    """A replay buffer: a parquet file, or a buffer dataset DATASET[@vNNNN] (hash-checked)."""
    file, label = resolve_buffer(spec)
    return read_replay_buffer(file, label)
