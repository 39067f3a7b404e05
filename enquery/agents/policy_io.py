"""TD3 policies as checkpoint folders (config.json + model.safetensors + card), and SB3 .zip."""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import TD3

from enquery import __version__
from enquery.agents.td3 import TD3Config, make_td3
from enquery.checkpoints.folder import (
    CONFIG_FILE,
    WEIGHTS_FILE,
    CheckpointError,
    check_state_dict,
    read_config,
    read_weights,
    write_checkpoint,
)
from enquery.envs.config import EnvConfig
from enquery.envs.social_nav import SocialNavEnv
from enquery.rollouts.rollout import PolicyFn

POLICY_KIND = "td3-policy"
_SB3_CONFIG = "enquery_config.json"  # our config, carried inside exported SB3 zips


def actor_fn(model: TD3) -> PolicyFn:
    """The deterministic actor of ``model`` as a batched numpy policy."""
    actor = model.policy.actor

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()

    return act


@dataclass
class LoadedPolicy:
    """A policy checkpoint loaded: the SB3 model, its configs and metadata, and ``act``
    (observations -> deterministic actions)."""
    model: TD3
    env_config: EnvConfig
    td3_config: TD3Config
    meta: dict[str, Any] = field(default_factory=dict)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic normalised actions for a batch of observations (numpy in, numpy out)."""
        return actor_fn(self.model)(obs)


def policy_config(env_config: EnvConfig, td3_config: TD3Config,
                  meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``config.json`` of a policy checkpoint."""
    return {
        "kind": POLICY_KIND,
        "enquery_version": __version__,
        "observation_dim": env_config.obs_dim,
        "action_dim": 2,
        "env": env_config.to_dict(),
        "td3": td3_config.to_dict(),
        "meta": meta or {},
    }


def build_model(env_config: EnvConfig, td3_config: TD3Config, seed: int = 0,
                buffer_size: int | None = None) -> TD3:
    """A fresh TD3 for ``env_config``; ``buffer_size`` overrides the config (1 for inference)."""
    cfg = td3_config
    if buffer_size is not None:
        cfg = TD3Config.from_dict({**cfg.to_dict(), "buffer_size": buffer_size})
    return make_td3(SocialNavEnv(env_config), cfg, seed, polar_dim=env_config.polar_dim)


def save_policy(model: TD3, path: Path, env_config: EnvConfig, td3_config: TD3Config,
                card: str, meta: dict[str, Any] | None = None,
                extra_files: dict[str, bytes] | None = None) -> Path:
    """Write a policy checkpoint folder (weights of actor, critics and their targets)."""
    return save_policy_state(dict(model.policy.state_dict()), path, env_config, td3_config, card,
                             meta, extra_files)


def save_policy_state(state: dict[str, torch.Tensor], path: Path, env_config: EnvConfig,
                      td3_config: TD3Config, card: str, meta: dict[str, Any] | None = None,
                      extra_files: dict[str, bytes] | None = None) -> Path:
    """:func:`save_policy` from an SB3 ``TD3Policy`` state dict (a trainer's own networks)."""
    return write_checkpoint(path, policy_config(env_config, td3_config, meta), state, card,
                            extra_files)


def _configs(path: Path, config: dict[str, Any]) -> tuple[EnvConfig, TD3Config]:
    try:
        env_config = EnvConfig.from_dict(config["env"])
        td3_config = TD3Config.from_dict(config["td3"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path / CONFIG_FILE}: invalid env or td3 section ({exc})") from exc
    declared = config.get("observation_dim")
    if declared != env_config.obs_dim:
        raise CheckpointError(
            f"{path / CONFIG_FILE}: observation_dim {declared} disagrees with its env section "
            f"({env_config.obs_dim})")
    return env_config, td3_config


def load_policy(path: Path, buffer_size: int = 1, seed: int = 0) -> LoadedPolicy:
    """Rebuild a policy from its folder; never unpickles. Errors name the offending file."""
    path = Path(path)
    config = read_config(path, kind=POLICY_KIND)
    env_config, td3_config = _configs(path, config)
    weights = read_weights(path)
    model = build_model(env_config, td3_config, seed=seed, buffer_size=buffer_size)
    check_state_dict(path / WEIGHTS_FILE, model.policy.state_dict(), weights)
    model.policy.load_state_dict(weights)
    return LoadedPolicy(model, env_config, td3_config, config.get("meta", {}))


def export_sb3_zip(policy_dir: Path, zip_path: Path) -> Path:
    """Write an SB3 ``.zip`` (``TD3.load`` opens it) with our config inside it."""
    loaded = load_policy(policy_dir)
    zip_path = Path(zip_path)
    zip_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = zip_path.with_name(f".{zip_path.name}.tmp")
    loaded.model.save(tmp)
    saved = tmp if tmp.exists() else tmp.with_suffix(tmp.suffix + ".zip")
    with zipfile.ZipFile(saved, "a") as zf:
        zf.writestr(_SB3_CONFIG, (Path(policy_dir) / CONFIG_FILE).read_text())
    saved.replace(zip_path)
    return zip_path


def import_sb3_zip(zip_path: Path, env_config: EnvConfig | None = None,
                   td3_config: TD3Config | None = None) -> LoadedPolicy:
    """Read the weights of an SB3 TD3 ``.zip`` safely (``torch.load(weights_only=True)``).

    Our own exports carry their config; for a foreign zip pass the configs it was made with.
    """
    zip_path = Path(zip_path)
    try:
        with zipfile.ZipFile(zip_path) as zf:
            names = set(zf.namelist())
            if "policy.pth" not in names:
                raise CheckpointError(f"{zip_path}: no policy.pth; not an SB3 model zip")
            state = torch.load(io.BytesIO(zf.read("policy.pth")), weights_only=True)
            ours = json.loads(zf.read(_SB3_CONFIG)) if _SB3_CONFIG in names else None
    except zipfile.BadZipFile as exc:
        raise CheckpointError(f"{zip_path}: not a zip file ({exc})") from exc
    if ours is not None:
        env_config, td3_config = _configs(zip_path, ours)
    env_config = env_config or EnvConfig()
    td3_config = td3_config or TD3Config()
    model = build_model(env_config, td3_config, buffer_size=1)
    check_state_dict(zip_path, model.policy.state_dict(), state)
    model.policy.load_state_dict(state)
    return LoadedPolicy(model, env_config, td3_config, (ours or {}).get("meta", {}))
