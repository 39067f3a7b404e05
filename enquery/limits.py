"""Upper bounds on work sizes, checked when a config is made: before any work starts.

A typo such as ``--align.epochs 1000000000000`` or ``--threads 100000`` would otherwise run
for ever or abort the process. The bounds are far above anything the paper or the experiments
use; raise them on purpose with ``ENQUERY_NO_LIMITS=1`` (every bound) or
``ENQUERY_LIMIT_<FIELD>=N`` (one, e.g. ``ENQUERY_LIMIT_EPOCHS=5000``).

A bound applies to every config field of that name (an int, or each int of a tuple), whatever
the config: ``episodes`` bounds evaluation, query and selection episodes alike.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

from enquery.errors import InvalidInputError

LIMITS: dict[str, int] = {
    # training lengths
    "epochs": 1_000, "updates_per_epoch": 10_000_000, "steps": 100_000_000,
    "learning_starts": 100_000_000, "eval_every": 100_000_000, "every": 100_000_000,
    "train_freq": 1_000_000, "policy_delay": 1_000, "permutations": 100_000,
    # counts of episodes, scenes, queries
    "episodes": 100_000, "eval_episodes": 100_000, "val_episodes": 100_000,
    "record_episodes": 10_000, "bl_episodes": 100_000, "enq_scenes": 100_000,
    "scenes": 100_000, "queries": 100_000, "candidate_pairs": 1_000_000,
    "bl_pairs": 1_000_000, "align_queries": 100_000, "counts": 100_000, "controls": 100_000,
    "max_scenes_per_query": 100_000, "segment_length": 100_000, "max_steps": 100_000,
    # how many models and repeats
    "ensemble": 256, "reward_ensemble": 256, "members": 64, "runs": 256, "runs_per_task": 256,
    "repeats": 1_000, "rounds": 1_000,
    # sizes of networks, batches and buffers; threads
    "net_arch": 8_192, "stream_width": 8_192, "stream_layers": 64, "batch_size": 1_000_000,
    "batch_pairs": 100_000, "buffer_size": 100_000_000, "threads": 256,
    # the simulated world
    "lidar_raw_rays": 100_000, "lidar_rays": 10_000, "num_obstacles": 1_000,
    # what `enquery artefacts` unpacks or copies (the shipped ones: ~65 MB in ~500 files)
    "archive_bytes": 512 << 20, "archive_members": 100_000,
    # the stream plot's grid cells, one rollout each (the default grid: 2,304)
    "streamplot_cells": 40_000,
}
NO_LIMITS_ENV = "ENQUERY_NO_LIMITS"


def limits_lifted() -> bool:
    """Whether ``ENQUERY_NO_LIMITS`` lifts every bound: only for 1, true or yes; unset, empty,
    0, false or no keep them; anything else is refused (a typo must not lift them)."""
    value = os.environ.get(NO_LIMITS_ENV)
    if value is None or value.lower() in ("", "0", "false", "no"):
        return False
    if value.lower() in ("1", "true", "yes"):
        return True
    raise InvalidInputError(f"{NO_LIMITS_ENV}={value!r}: use 1, true or yes to lift the bounds "
                            "on work sizes (0, false, no or unset keeps them)")


def limit(name: str) -> int | None:
    """The bound on fields called ``name`` (None: unbounded)."""
    if limits_lifted():
        return None
    variable = f"ENQUERY_LIMIT_{name.upper()}"
    override = os.environ.get(variable)
    if override is None or override == "":
        return LIMITS.get(name)
    if not (override.isascii() and override.isdigit()) or int(override) < 1:  # no sign, exponent, nan, inf
        raise InvalidInputError(f"{variable}={override!r}: the bound must be a positive "
                                "integer (digits only)")
    return int(override)


def check_limits(cfg: Any) -> None:
    """Raise naming the field when an int field of the dataclass ``cfg`` (not its nested
    configs: they check themselves when made) exceeds its bound."""
    for f in dataclasses.fields(cfg):
        bound = limit(f.name)
        if bound is None:
            continue
        value = getattr(cfg, f.name)
        values = value if isinstance(value, tuple | list) else (value,)
        for v in values:
            if isinstance(v, int) and not isinstance(v, bool) and v > bound:
                raise InvalidInputError(
                    f"{f.name} = {v} is above the bound {bound:,} on work sizes; set "
                    f"ENQUERY_LIMIT_{f.name.upper()} (or {NO_LIMITS_ENV}=1) to allow more")
