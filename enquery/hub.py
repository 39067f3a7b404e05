"""The Python API for the four things users do with enquery's artefacts.

- :func:`load_preferences`: a published preference dataset as (A, B, label) pairs, a torch
  ``Dataset``;
- :func:`load_reward_model`: a saved R_hat, to score trajectories and pairs;
- :func:`record_episode`: a gymnasium episode of ``enquery/SocialNav-v0`` as a
  :class:`~enquery.rollouts.trajectory.Trajectory`, to score or compare;
- :func:`train_reward_model`: R_hat from a pinned snapshot of labels;
- :func:`load_policy` and :func:`record`: a saved policy, and a rerun recording of rollouts,
  pairs or a pool.

Datasets and models are named as on the command line, by one rule (:func:`enquery.paths.resolve`):
a shipped name (``"enq_labels_oracle"``, ``"reward_enq_oracle"``, ``"pi_raw"``, found in the
enquery home), a path, and for datasets an optional ``@vNNNN`` pin.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from enquery import paths
from enquery.agents.policy_io import LoadedPolicy
from enquery.datasets.versions import parse_ref
from enquery.errors import InvalidInputError
from enquery.queries.dataset import PreferenceSet, read_labels
from enquery.reward.model import RewardModel
from enquery.rollouts.trajectory import Trajectory

__all__ = ["PreferencePair", "Preferences", "load_policy", "load_preferences",
           "load_reward_model", "load_trajectories", "record", "record_episode",
           "resolve_dataset", "train_reward_model"]


def resolve_dataset(spec: str | Path) -> tuple[Path, str | None]:
    """``"name"``, ``"name@v0001"``, ``"path"`` or ``"path@v0001"`` -> (folder, version or
    None for the latest), by the rule every command follows (:func:`enquery.paths.resolve`)."""
    return parse_ref(paths.resolve(spec))


def load_policy(spec: str | Path) -> LoadedPolicy:
    """A saved TD3 policy by shipped name (``"pi_raw"``, ``"pi_aligned_enq15"``) or folder:
    ``policy.act(obs)`` maps observations (N, obs_dim) to actions (N, 2). Never unpickles."""
    from enquery.agents.policy_io import load_policy as read_policy

    return read_policy(paths.resolve_path(spec))


def record(source: str | Path, out: str | Path = "recording.rrd", episodes: int = 10,
           seed: int = 2026, reward_model: str | Path | None = None,
           overwrite: bool = False) -> Path:
    """A rerun recording (``.rrd``) of ``source``: a policy or ensemble (``episodes`` rollouts on
    the scenes of ``seed``), or a trajectory pool, query or label dataset (``"name@vNNNN"``,
    a path); with ``reward_model``, R_hat per step beside the reward. Open it with ``rerun
    OUT``. What ``enquery record`` writes."""
    from enquery.jobs.record import run_record

    model = paths.resolve_path(reward_model) if reward_model is not None else None
    result = run_record(paths.resolve(source), Path(out), episodes=episodes, seed=seed,
                        reward_model=model, overwrite=overwrite)
    return Path(result["out"])


@dataclass(frozen=True)
class PreferencePair:
    """One labelled query: ``label`` 1.0 = ``a`` preferred, 0.0 = ``b``, 0.5 = equal.
    Unpacks as ``a, b, label = pair``."""

    a: Trajectory
    b: Trajectory
    label: float
    query_id: int

    def __iter__(self) -> Iterator[Any]:
        return iter((self.a, self.b, self.label))


class Preferences(Dataset[PreferencePair]):
    """The labelled pairs of one version of a preference dataset, in query order.

    A torch ``Dataset`` (pass ``collate_fn=Preferences.collate`` to a ``DataLoader`` to keep
    the trajectories as they are); ``version`` and ``content_hash`` say which snapshot it is.
    """

    def __init__(self, labels: PreferenceSet) -> None:
        self.pairs = [PreferencePair(a, b, label, q) for q, a, b, label in labels.labelled()]
        self.root = labels.version.root
        self.version = labels.version.name
        self.content_hash = labels.version.content_hash
        self.teacher = str(labels.version.manifest.get("teacher", ""))

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index: int) -> PreferencePair:
        return self.pairs[index]

    def __iter__(self) -> Iterator[PreferencePair]:
        return iter(self.pairs)

    @staticmethod
    def collate(batch: list[PreferencePair]) -> list[PreferencePair]:
        """A ``DataLoader`` ``collate_fn`` that keeps a batch as a list of pairs."""
        return batch

    @staticmethod
    def collate_padded(batch: list[PreferencePair]) -> dict[str, torch.Tensor]:
        """A ``DataLoader`` ``collate_fn`` for training on tensors: each side's steps as
        ``obs_a`` (B, L, obs_dim) and ``act_a`` (B, L, 2), zero-padded to the batch's longest
        segment L, with ``mask_a`` (B, L) True on real steps (the same for ``b``), and
        ``label`` (B,): 1.0 = a preferred, 0.0 = b, 0.5 = equal. A segment's return under a
        per-step reward r is ``(r(obs_a, act_a) * mask_a).sum(1)``."""
        if not batch:
            raise InvalidInputError("collate_padded needs at least one pair")
        longest = max(len(t.actions) for p in batch for t in (p.a, p.b))
        out: dict[str, torch.Tensor] = {}
        for side in ("a", "b"):
            segments = [getattr(p, side) for p in batch]
            dim = segments[0].observations.shape[1]
            obs = torch.zeros(len(batch), longest, dim)
            act = torch.zeros(len(batch), longest, segments[0].actions.shape[1])
            mask = torch.zeros(len(batch), longest, dtype=torch.bool)
            for i, t in enumerate(segments):
                n = len(t.actions)  # steps: (obs_t, act_t) for t < n
                obs[i, :n] = torch.as_tensor(np.asarray(t.observations[:n], dtype=np.float32))
                act[i, :n] = torch.as_tensor(np.asarray(t.actions, dtype=np.float32))
                mask[i, :n] = True
            out[f"obs_{side}"], out[f"act_{side}"], out[f"mask_{side}"] = obs, act, mask
        out["label"] = torch.tensor([p.label for p in batch], dtype=torch.float32)
        return out

    def labels(self) -> np.ndarray:
        """The labels as a float array, in pair order."""
        return np.array([p.label for p in self.pairs])

    def to_imitation(self) -> tuple[list[tuple[Any, Any]], np.ndarray]:
        """``(pairs, preferences)`` in the format of the ``imitation`` library's preference
        comparisons (pairs of ``TrajectoryWithRew``, preferences as P[first preferred]).
        Needs ``pip install imitation --no-deps``: imitation 1.0.1 pins gymnasium 0.29 and
        stable-baselines3 2.2, so a plain install would downgrade both below enquery's; its
        data types need nothing beyond what enquery has (tested with imitation 1.0.1)."""
        try:
            from imitation.data.types import TrajectoryWithRew
        except ImportError as exc:
            raise InvalidInputError("to_imitation needs the imitation library: pip install "
                                    "imitation --no-deps (a plain install downgrades "
                                    "gymnasium and stable-baselines3)") from exc

        def convert(t: Trajectory) -> Any:
            return TrajectoryWithRew(obs=np.asarray(t.observations), acts=np.asarray(t.actions),
                                     infos=None, terminal=t.outcome != "unfinished",
                                     rews=np.asarray(t.rewards, dtype=np.float32))

        return [(convert(p.a), convert(p.b)) for p in self.pairs], self.labels()


def load_preferences(spec: str | Path) -> Preferences:
    """The labelled pairs of a preference dataset: ``load_preferences("enq_labels_oracle@v0001")``
    (a shipped name, a path, either with an optional ``@vNNNN``). Every file is hash-checked
    against its manifest before it is read."""
    return Preferences(read_labels(*resolve_dataset(spec)))


def load_trajectories(spec: str | Path) -> list[Trajectory]:
    """The trajectories of a pool dataset (``"enq_pool@v0001"``, or what ``enquery evaluate
    --save-rollouts DIR`` wrote), hash-checked."""
    from enquery.datasets.pool import read_pool

    return read_pool(*resolve_dataset(spec))[0]


def load_reward_model(spec: str | Path) -> RewardModel:
    """A saved reward model by shipped name (``"reward_enq_oracle"``) or folder."""
    return RewardModel.from_name(spec)


Policy = Callable[[np.ndarray], np.ndarray]
"""Observation (obs_dim,) -> normalised action (2,) in [-1, 1]."""


def record_episode(env: Any, policy: Policy, seed: int | None = None,
                   options: dict[str, Any] | None = None, policy_id: str = "") -> Trajectory:
    """Run one episode of a gymnasium ``enquery/SocialNav-v0`` env (wrappers allowed) with
    ``policy`` and return it as a :class:`Trajectory` (what reward models score, pools store
    and teachers compare). ``seed`` and ``options`` go to ``env.reset``."""
    if seed is not None and (not isinstance(seed, numbers.Integral) or isinstance(seed, bool)
                             or seed < 0):
        raise InvalidInputError(f"record_episode: seed must be an integer >= 0 or None, got "
                                f"{seed!r}")
    obs, info = env.reset(seed=seed, options=options)
    scene = getattr(env.unwrapped, "scene", None) or info.get("scene")
    if scene is None:
        raise InvalidInputError("record_episode needs an enquery/SocialNav-v0 env (its reset "
                                "info names the scene)")
    observations, actions, rewards, loops = [np.asarray(obs)], [], [], []
    poses = [info["pose"]]
    human, goal = [info["human_distance"]], [info["goal_distance"]]
    outcome = "unfinished"
    while True:
        returned = policy(obs)
        try:
            action = np.clip(np.asarray(returned, dtype=np.float32).reshape(2), -1.0, 1.0)
        except (TypeError, ValueError):
            raise InvalidInputError(f"record_episode: the policy returned {returned!r:.80}; "
                                    "expected an action of 2 numbers (v, omega) in [-1, 1]") from None
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(np.asarray(obs))
        actions.append(action)
        rewards.append(reward)
        loops.append(bool(info.get("loop", False)))
        poses.append(info["pose"])
        human.append(info["human_distance"])
        goal.append(info["goal_distance"])
        if terminated or truncated:
            outcome = ("success" if info.get("success") else "collision" if info.get("collision")
                       else "timeout" if info.get("timeout") or truncated else "unfinished")
            break
    return Trajectory(scene=scene, observations=np.stack(observations),
                      actions=np.stack(actions), rewards=np.asarray(rewards),
                      poses=np.asarray(poses), human_distance=np.asarray(human),
                      goal_distance=np.asarray(goal), loops=np.asarray(loops),
                      outcome=outcome, policy_id=policy_id)


def train_reward_model(preferences: str | Path, out: str | Path, overwrite: bool = False,
                       **settings: Any) -> RewardModel:
    """Train R_hat on a label dataset (``"enq_labels_oracle@v0001"``, a path, ...) with the
    default recipe (or ``settings``: fields of :class:`~enquery.reward.train.RewardTrainConfig`),
    save it with its card at ``out`` and return it."""
    from enquery.jobs.reward import run_train_reward
    from enquery.reward.train import RewardTrainConfig

    path, version = resolve_dataset(preferences)
    spec = f"{path}@{version}" if version else str(path)
    known = {f.name for f in dataclasses.fields(RewardTrainConfig)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise InvalidInputError(f"train_reward_model: unknown setting(s) {unknown}; the "
                                f"settings are RewardTrainConfig's fields: {sorted(known)}")
    run_train_reward(spec, Path(out), RewardTrainConfig(**settings), overwrite=overwrite)
    return RewardModel.load(Path(out))
