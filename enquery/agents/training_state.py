"""Resumable TD3 training state without pickle: weights, optimisers, replay buffer, counters.

Layout of a state folder (written atomically, so a kill leaves the previous state intact):
``policy.safetensors`` (actor, critics, targets), ``optimizers.safetensors`` (Adam moments and
the torch RNG), ``buffer.npz`` (the filled part of the replay buffer; read with
``allow_pickle=False``), ``env.npz`` (the episode in progress: robot pose, path, last
observation) and ``progress.json`` (counters, Adam hyperparameters, numpy RNG states, the
scene in progress). Saved between two ``learn`` calls, it holds everything the next step
depends on, so a resumed run continues bit for bit like an uninterrupted one.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from stable_baselines3 import TD3

from enquery.checkpoints.folder import CheckpointError, atomic_folder
from enquery.envs.social_nav import SocialNavEnv
from enquery.errors import InvalidInputError

_BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def flatten_optimizer(prefix: str, optimizer: torch.optim.Optimizer,
                       tensors: dict[str, torch.Tensor]) -> list[dict[str, Any]]:
    """Put ``optimizer``'s state tensors into ``tensors`` under ``prefix``; return its
    param groups (JSON-able) for :func:`restore_optimizer`."""
    state = optimizer.state_dict()
    for index, entries in state["state"].items():
        for key, value in entries.items():
            tensors[f"{prefix}.{index}.{key}"] = torch.as_tensor(value).clone()
    return state["param_groups"]


def restore_optimizer(prefix: str, optimizer: torch.optim.Optimizer,
                       tensors: dict[str, torch.Tensor], groups: list[dict[str, Any]]) -> None:
    """Load what :func:`flatten_optimizer` saved back into ``optimizer``."""
    state: dict[int, dict[str, torch.Tensor]] = {}
    for name, value in tensors.items():
        if name.startswith(prefix + "."):
            _, index, key = name.split(".", 2)
            state.setdefault(int(index), {})[key] = value
    optimizer.load_state_dict({"state": state, "param_groups": groups})


def _nav_env(model: TD3) -> SocialNavEnv:
    venv = model.get_env()
    envs = getattr(venv, "envs", None)
    if not envs or len(envs) != 1 or not isinstance(envs[0].unwrapped, SocialNavEnv):
        raise InvalidInputError("training state needs a TD3 on one SocialNavEnv (DummyVecEnv)")
    env = envs[0].unwrapped
    assert isinstance(env, SocialNavEnv)
    return env


def save_training_state(model: TD3, folder: Path, progress: dict[str, Any]) -> None:
    """Save between two ``model.learn`` calls (never from a callback: mid-step, the current
    transition is not in the buffer yet)."""
    buf = model.replay_buffer
    if buf is None:
        raise InvalidInputError("model has no replay buffer")
    filled = buf.buffer_size if buf.full else buf.pos
    tensors: dict[str, torch.Tensor] = {"torch_rng": torch.get_rng_state()}
    groups = {
        "actor": flatten_optimizer("actor", model.actor.optimizer, tensors),
        "critic": flatten_optimizer("critic", model.critic.optimizer, tensors),
    }
    np_state = cast(tuple[Any, ...], np.random.get_state(legacy=True))  # SB3's noise uses it
    noise = model.action_noise
    env_record, snapshot = _nav_env(model).snapshot()
    if model._last_obs is None or model._last_episode_starts is None:
        raise InvalidInputError("save the training state after learn() has started")
    env_arrays: dict[str, Any] = {**snapshot, "last_obs": np.asarray(model._last_obs),
                  "last_episode_starts": np.asarray(model._last_episode_starts)}
    record = {
        **progress,
        "num_timesteps": model.num_timesteps,
        "n_updates": model._n_updates,
        "episode_num": model._episode_num,
        "buffer_pos": int(buf.pos),
        "buffer_full": bool(buf.full),
        "buffer_filled": int(filled),
        "optimizer_groups": groups,
        "numpy_global_rng": [np_state[0], np_state[1].tolist(), *np_state[2:]],
        "noise": type(noise).__name__ if noise is not None else None,
        "env": env_record,
        "action_space_rng": model.action_space.np_random.bit_generator.state,
    }
    with atomic_folder(folder, kind="training-state") as tmp:
        save_file({k: v.contiguous() for k, v in model.policy.state_dict().items()},
                  str(tmp / "policy.safetensors"))
        save_file(tensors, str(tmp / "optimizers.safetensors"))
        np.savez(tmp / "buffer.npz", **{f: getattr(buf, f)[:filled] for f in _BUFFER_FIELDS})
        np.savez(tmp / "env.npz", **env_arrays)
        (tmp / "progress.json").write_text(json.dumps(record, indent=1))


def load_training_state(model: TD3, folder: Path) -> dict[str, Any]:
    """Restore ``model`` (built with the same configs) from ``folder``; return progress.json."""
    folder = Path(folder)
    try:
        record = json.loads((folder / "progress.json").read_text())
        model.policy.load_state_dict(load_file(str(folder / "policy.safetensors")))
        tensors = load_file(str(folder / "optimizers.safetensors"))
        with np.load(folder / "buffer.npz", allow_pickle=False) as data:
            arrays = {f: data[f] for f in _BUFFER_FIELDS}
        with np.load(folder / "env.npz", allow_pickle=False) as data:
            env_arrays = {k: data[k] for k in data.files}
        filled = int(record["buffer_filled"])
    except (OSError, ValueError, RuntimeError, KeyError, TypeError, EOFError,
            zipfile.BadZipFile) as exc:
        raise CheckpointError(f"{folder}: unreadable training state ({exc}); it cannot be "
                              "resumed: start again with --overwrite") from exc
    buf = model.replay_buffer
    assert buf is not None
    if filled > buf.buffer_size or any(len(a) != filled for a in arrays.values()):
        raise CheckpointError(f"{folder}: buffer.npz does not hold the {filled} transitions "
                              f"progress.json records (buffer_size {buf.buffer_size})")
    restore_optimizer("actor", model.actor.optimizer, tensors, record["optimizer_groups"]["actor"])
    restore_optimizer("critic", model.critic.optimizer, tensors,
                       record["optimizer_groups"]["critic"])
    torch.set_rng_state(tensors["torch_rng"])
    name, keys, pos, has_gauss, cached = record["numpy_global_rng"]
    np.random.set_state((name, np.array(keys, dtype=np.uint32), pos, has_gauss, cached))
    for f in _BUFFER_FIELDS:
        getattr(buf, f)[:filled] = arrays[f]
    buf.pos = record["buffer_pos"]
    buf.full = record["buffer_full"]
    model.num_timesteps = record["num_timesteps"]
    model._n_updates = record["n_updates"]
    model._episode_num = record["episode_num"]
    try:
        env = _nav_env(model)
        # Through the wrappers (SB3's Monitor must see a reset), then the saved episode.
        model.get_env().envs[0].reset(options={"scene": record["env"]["scene"]})  # type: ignore[union-attr]
        env.restore(record["env"], env_arrays)
        model._last_obs = env_arrays["last_obs"]
        model._last_episode_starts = env_arrays["last_episode_starts"]
        model.action_space.np_random.bit_generator.state = record["action_space_rng"]
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{folder}: the episode in progress cannot be restored ({exc})") from exc
    return record
