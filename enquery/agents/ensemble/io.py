"""Ensemble folders: one policy checkpoint per member plus the ensemble's config and card.

Layout: ``config.json`` (kind ``td3-ensemble``, the member folder names, GMDR and training
settings), ``README.md`` (model card) and ``member_<i>/`` (ordinary policy checkpoints that
``enquery evaluate`` and SB3 export accept on their own).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from enquery import __version__
from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3
from enquery.agents.policy_io import LoadedPolicy, load_policy, policy_config
from enquery.checkpoints.folder import (
    CARD_FILE,
    CONFIG_FILE,
    FORMAT_VERSION,
    CheckpointError,
    atomic_folder,
    read_config,
    write_checkpoint,
)
from enquery.envs.config import EnvConfig

ENSEMBLE_KIND = "td3-ensemble"


def save_ensemble(ens: EnsembleTD3, raw: LoadedPolicy, target: Path, settings: dict[str, Any],
                  card: str, member_card: str,
                  extra_files: dict[str, bytes] | None = None) -> Path:
    """Write an ensemble folder: one policy checkpoint per member and the ensemble's config and
    card."""
    members = [f"member_{i}" for i in range(ens.members)]
    config = {
        "format_version": FORMAT_VERSION, "kind": ENSEMBLE_KIND, "enquery_version": __version__,
        "members": members, "observation_dim": raw.env_config.obs_dim,
        "env": raw.env_config.to_dict(), **settings,
    }
    with atomic_folder(target, kind=ENSEMBLE_KIND) as tmp:
        for i, name in enumerate(members):
            meta = {"ensemble_member": i, **settings}
            write_checkpoint(tmp / name, policy_config(raw.env_config, raw.td3_config, meta),
                             ens.member_state(i), member_card.replace("{member}", str(i)))
        (tmp / CONFIG_FILE).write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
        (tmp / CARD_FILE).write_text(card)
        for name, data in (extra_files or {}).items():
            (tmp / name).write_bytes(data)
    return Path(target)


def is_ensemble(folder: Path) -> bool:
    """Whether ``folder`` holds an ensemble (its config.json says so)."""
    path = Path(folder) / CONFIG_FILE
    try:
        return json.loads(path.read_text()).get("kind") == ENSEMBLE_KIND
    except (OSError, ValueError, AttributeError):  # ValueError: not JSON, not UTF-8
        return False


def load_ensemble(folder: Path) -> tuple[list[LoadedPolicy], dict[str, Any]]:
    """All members; each must be a valid policy for the ensemble's observation size."""
    folder = Path(folder)
    config = read_config(folder, kind=ENSEMBLE_KIND)
    where = folder / CONFIG_FILE
    names = config.get("members")
    if not isinstance(names, list) or len(names) < 2:
        raise CheckpointError(f"{where}: 'members' must list at least two member folders")
    twice = sorted({n for n in names if isinstance(n, str) and names.count(n) > 1})
    if twice:  # the same member twice makes queries of two identical trajectories
        raise CheckpointError(f"{where}: 'members' lists {twice} more than once")
    try:
        env_config = EnvConfig.from_dict(config["env"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{where}: invalid 'env' ({exc})") from exc
    members = []
    for name in names:
        # Members live inside the ensemble's folder: a config cannot point the loader elsewhere.
        if not (isinstance(name, str) and name and Path(name).name == name
                and name not in (".", "..")):
            raise CheckpointError(f"{where}: member {name!r} is not a sub-folder name of {folder}")
        member = load_policy(folder / name)
        if member.env_config.obs_dim != env_config.obs_dim:
            raise CheckpointError(
                f"{folder / name / CONFIG_FILE}: member observation size "
                f"{member.env_config.obs_dim} differs from the ensemble's {env_config.obs_dim}")
        # Members roll out in the ensemble's env: one trained for other dynamics, sensor or
        # rewards would make queries of a task it never learned.
        mine, theirs = member.env_config.to_dict(), env_config.to_dict()
        if mine != theirs:
            differ = sorted(_differing(mine, theirs))
            raise CheckpointError(f"{folder / name / CONFIG_FILE}: the member's env differs from "
                                  f"the ensemble's ({', '.join(differ[:4])})")
        members.append(member)
    return members, config


def _differing(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> list[str]:
    """The dotted keys whose values differ between two nested dicts."""
    out = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict):
            out += _differing(x, y, f"{prefix}{key}.")
        elif x != y:
            out.append(f"{prefix}{key}: {x!r} against {y!r}")
    return out
