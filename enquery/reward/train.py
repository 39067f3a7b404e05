"""Training R_hat on preferences.

Two budgets: the paper's (``steps = 0``: 10 epochs at learning rate 1e-4 over batches of 16
pairs, a 20 % validation split, the best validation epoch kept), and a fixed number of
optimisation steps (``steps > 0``), which a small preference set needs: at N_Q = 15 the paper's
budget is about ten Adam steps, too few to move the net far from its random initialisation.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from enquery.configs.reward import PATH_MODELS, SINGLE_FEATURES, RewardTrainConfig  # noqa: F401
from enquery.errors import InvalidInputError
from enquery.reward.bradley_terry import bradley_terry_loss, preference_accuracy, segment_returns
from enquery.reward.features import (
    CLEARANCE_COLUMN,
    PATH_COLUMN,
    PROGRESS_COLUMN,
    TIME_FEATURE,
    nav_features,
)
from enquery.reward.improvement import WEIGHT_COVARIANCE
from enquery.reward.linear import fit_weights, select_and_test, weight_covariance
from enquery.reward.model import RewardModel, RewardNet, RewardNetConfig
from enquery.rollouts.trajectory import Trajectory

LabelledPair = tuple[Trajectory, Trajectory, float]


@dataclass(frozen=True)
class EncodedPairs:
    """All steps of all A and B segments, with the segment each step belongs to."""

    obs_a: torch.Tensor
    act_a: torch.Tensor
    seg_a: torch.Tensor
    obs_b: torch.Tensor
    act_b: torch.Tensor
    seg_b: torch.Tensor
    labels: torch.Tensor

    def __len__(self) -> int:
        return int(self.labels.shape[0])


def encode(pairs: Sequence[LabelledPair]) -> EncodedPairs:
    """Pairs as the tensors the Bradley-Terry loss reads: each side's steps concatenated, with
    the pair index of every step, and the labels."""
    if not pairs:
        raise InvalidInputError("no labelled pairs: a reward model needs at least one preference")

    def side(k: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        segs = [p[0] if k == 0 else p[1] for p in pairs]
        obs = np.concatenate([s.observations[:-1] for s in segs])
        act = np.concatenate([s.actions for s in segs])
        ids = np.concatenate([np.full(len(s), i) for i, s in enumerate(segs)])
        return (torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(act, dtype=torch.float32),
                torch.as_tensor(ids, dtype=torch.long))

    labels = torch.tensor([float(p[2]) for p in pairs], dtype=torch.float32)
    return EncodedPairs(*side(0), *side(1), labels)


RewardFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def returns(net: RewardFn, data: EncodedPairs) -> tuple[torch.Tensor, torch.Tensor]:
    """Summed R_hat per pair for side A and side B of the encoded pairs."""
    n = len(data)
    ra = segment_returns(net(data.obs_a, data.act_a), data.seg_a, n)
    rb = segment_returns(net(data.obs_b, data.act_b), data.seg_b, n)
    return ra, rb


def evaluate(net: RewardFn, pairs: Sequence[LabelledPair]) -> dict[str, float]:
    """Bradley-Terry loss and accuracy of ``model`` on labelled ``pairs`` (equal labels count
    half)."""
    data = encode(pairs)
    with torch.no_grad():
        ra, rb = returns(net, data)
        return {"loss": float(bradley_terry_loss(ra, rb, data.labels)),
                "accuracy": preference_accuracy(ra, rb, data.labels)}


def split(pairs: Sequence[LabelledPair], fraction: float,
          rng: np.random.Generator) -> tuple[list[LabelledPair], list[LabelledPair]]:
    """A seeded train/test split of labelled pairs (``fraction`` held out)."""
    order = rng.permutation(len(pairs))
    n_val = round(fraction * len(pairs)) if len(pairs) > 1 else 0
    n_val = min(max(n_val, 1 if len(pairs) > 1 else 0), len(pairs) - 1)
    return [pairs[i] for i in order[n_val:]], [pairs[i] for i in order[:n_val]]


def train_reward_model(pairs: Sequence[LabelledPair], config: RewardTrainConfig | None = None,
                       net_config: RewardNetConfig | None = None,
                       meta: dict[str, object] | None = None
                       ) -> tuple[RewardModel, list[dict[str, Any]]]:
    """Train on ``pairs`` (a validation split held out), keeping each net's best validation
    epoch; with ``config.ensemble`` > 1 the members differ by seed (init and batch order)."""
    cfg = config or RewardTrainConfig()
    if not pairs:
        raise InvalidInputError("no labelled pairs: a reward model needs at least one preference")
    obs_dim = pairs[0][0].observations.shape[1]
    net_cfg = net_config or RewardNetConfig(obs_dim=obs_dim, inputs=cfg.inputs,
                                            normalise_inputs=cfg.normalise_inputs,
                                            path_feature=cfg.path_feature,
                                            clearance_radius=cfg.clearance_radius)
    if net_cfg.obs_dim != obs_dim:
        raise InvalidInputError(f"preferences have observations of size {obs_dim}, the reward net "
                         f"expects {net_cfg.obs_dim}")
    if net_cfg.inputs == "features":
        return _train_linear(list(pairs), cfg, net_cfg, meta)
    train, val = (split(pairs, cfg.val_fraction, np.random.default_rng(cfg.seed))
                  if cfg.val_fraction > 0 else (list(pairs), []))
    nets, means, stds, histories, best_epochs = [], [], [], [], []
    states = encode(train)
    train_obs = np.concatenate([t.observations[:-1] for p in train for t in p[:2]])
    for member in range(cfg.ensemble):
        net, history, best_epoch = _train_one(train, val, cfg, net_cfg, cfg.seed + 1000 * member,
                                              train_obs)
        with torch.no_grad():
            raw = torch.cat([net(states.obs_a, states.act_a), net(states.obs_b, states.act_b)])
        if not bool(torch.isfinite(raw).all()):
            raise InvalidInputError(f"reward net {member} diverged (non-finite rewards); lower "
                                    "the learning rate")
        nets.append(net)
        means.append(float(raw.mean()))
        stds.append(max(float(raw.std()) if raw.numel() > 1 else 1.0, 1e-8))
        histories.append(history)
        best_epochs.append(best_epoch)
    info = {"best_epoch": best_epochs[0] if cfg.ensemble == 1 else best_epochs,
            "train_pairs": len(train), "val_pairs": len(val), **(meta or {})}
    return RewardModel(nets, means, stds, info), histories[0]


def _train_one(train: list[LabelledPair], val: list[LabelledPair], cfg: RewardTrainConfig,
               net_cfg: RewardNetConfig, seed: int, train_obs: np.ndarray
               ) -> tuple[RewardNet, list[dict[str, Any]], int]:
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    net = RewardNet(net_cfg)
    net.fit_input_normalisation(train_obs)
    if cfg.steps > 0:
        return _train_steps(net, train, val, cfg, rng)
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    history: list[dict[str, Any]] = []
    best: tuple[float, int, dict[str, torch.Tensor]] | None = None
    for epoch in range(1, cfg.epochs + 1):
        order = rng.permutation(len(train))
        for lo in range(0, len(train), cfg.batch_pairs):
            batch = encode([train[i] for i in order[lo: lo + cfg.batch_pairs]])
            ra, rb = returns(net, batch)
            loss = bradley_terry_loss(ra, rb, batch.labels)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        val_metrics = evaluate(net, val) if val else evaluate(net, train)
        history.append({"epoch": epoch, "train": evaluate(net, train), "val": val_metrics})
        if best is None or val_metrics["loss"] < best[0]:
            best = (val_metrics["loss"], epoch, copy.deepcopy(net.state_dict()))
    assert best is not None
    net.load_state_dict(best[2])
    net.eval()
    return net, history, best[1]


def _train_steps(net: RewardNet, train: list[LabelledPair], val: list[LabelledPair],
                 cfg: RewardTrainConfig, rng: np.random.Generator
                 ) -> tuple[RewardNet, list[dict[str, Any]], int]:
    """``cfg.steps`` AdamW steps on random batches of pairs (the whole set when it is smaller
    than a batch); with a validation split the step of lowest validation loss (checked every
    tenth of the budget) is kept, else the last."""
    optimizer = torch.optim.AdamW(net.parameters(), lr=cfg.learning_rate,
                                  weight_decay=cfg.weight_decay)
    full = encode(train) if len(train) <= cfg.batch_pairs else None
    check = max(1, cfg.steps // 10)
    history: list[dict[str, Any]] = []
    best: tuple[float, int, dict[str, torch.Tensor]] | None = None
    for step in range(1, cfg.steps + 1):
        batch = full if full is not None else encode(
            [train[i] for i in rng.choice(len(train), cfg.batch_pairs, replace=False)])
        ra, rb = returns(net, batch)
        loss = bradley_terry_loss(ra, rb, batch.labels)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step % check == 0 or step == cfg.steps:
            val_metrics = evaluate(net, val) if val else None
            history.append({"step": step, "train": evaluate(net, train), "val": val_metrics})
            if val_metrics is not None and (best is None or val_metrics["loss"] < best[0]):
                best = (val_metrics["loss"], step, copy.deepcopy(net.state_dict()))
    chosen = cfg.steps
    if best is not None:
        net.load_state_dict(best[2])
        chosen = best[1]
    net.eval()
    return net, history, chosen


def _segment_sums(net: RewardNet, pairs: Sequence[LabelledPair]) -> tuple[np.ndarray, np.ndarray]:
    """Summed scaled features of every A and B segment, (n, K) each."""
    return (np.stack([net.feature_sum(a) for a, _, _ in pairs]),
            np.stack([net.feature_sum(b) for _, b, _ in pairs]))


def _single_candidates(k: int) -> tuple[int, ...]:
    # Not the time feature: alone it is a constant per step, which the reward's normalisation
    # and the alignment's step cost remove, so a duration preference would align to nothing.
    return tuple(i for i in range(k) if i != TIME_FEATURE)


def _probe_sums(pairs: Sequence[LabelledPair], net_cfg: RewardNetConfig,
                radii: Sequence[float]) -> np.ndarray | None:
    """A - B differences of the obstacle intrusion summed at each probe radius, (n, E)."""
    if not radii:
        return None

    def sums(t: Trajectory) -> np.ndarray:
        obs = torch.as_tensor(np.array(t.observations[:-1]))
        act = torch.as_tensor(np.array(t.actions))
        with torch.no_grad():
            return np.array([float(nav_features(obs, act, net_cfg.feature_scales(), clearance_radius=r)
                                   [:, CLEARANCE_COLUMN].double().sum()) for r in radii])

    return np.stack([sums(a) - sums(b) for a, b, _ in pairs])


def _detour_shaping(scale: np.ndarray, column: int | None, cfg: RewardTrainConfig,
                    net_cfg: RewardNetConfig) -> np.ndarray | None:
    """The map from the fitted weights to the reward's for a "detour" path model, w v to
    w (v - v cos b_g) in the scaled features' units; None where the two are the same."""
    if column != PATH_COLUMN or cfg.path_model != "detour" or net_cfg.path_feature != "speed":
        return None
    shaping = np.eye(len(scale))
    shaping[PROGRESS_COLUMN, PATH_COLUMN] = -scale[PROGRESS_COLUMN] / scale[PATH_COLUMN]
    return shaping


def _train_linear(pairs: list[LabelledPair], cfg: RewardTrainConfig, net_cfg: RewardNetConfig,
                  meta: dict[str, object] | None) -> tuple[RewardModel, list[dict[str, Any]]]:
    """The "features" recipe: scale each feature by its std over the training states, choose
    the L2 strength by leave-one-out log-likelihood, test the labels' evidence, fit on all
    pairs (ensemble member k > 0 on a bootstrap resample of the pairs)."""
    template = RewardNet(net_cfg)
    obs = torch.as_tensor(np.concatenate([t.observations[:-1] for p in pairs for t in p[:2]]))
    act = torch.as_tensor(np.concatenate([t.actions for p in pairs for t in p[:2]]))
    with torch.no_grad():
        phi = template.scaled_features(obs, act)
        std = phi.double().std(dim=0) if len(phi) > 1 else torch.ones(phi.shape[1], dtype=torch.float64)
        scale = torch.where(std > 1e-6, std, torch.ones_like(std)).float()
        template.feature_scale.copy_(scale)
    sum_a, sum_b = _segment_sums(template, pairs)
    D = sum_a - sum_b
    y = np.array([float(p[2]) for p in pairs])
    singles = () if cfg.single_features == "off" else _single_candidates(D.shape[1])
    evidence = select_and_test(D, y, cfg.l2_grid, cfg.permutations,
                               np.random.default_rng([cfg.seed, 0xE71D]), singles=singles,
                               choose_single=cfg.single_features == "select",
                               probes=(None if cfg.single_features == "off"
                                       else _probe_sums(pairs, net_cfg, cfg.probe_radii)),
                               choosable=(PATH_COLUMN,) if cfg.path_model != "off" else ())
    shaping = _detour_shaping(scale.double().numpy(), evidence.column, cfg, net_cfg)
    nets, means, stds = [], [], []
    for member in range(cfg.ensemble):
        idx = (np.arange(len(y)) if member == 0 else
               np.random.default_rng([cfg.seed, member]).integers(0, len(y), len(y)))
        w = fit_weights(D[idx], y[idx], evidence.alpha, evidence.column)
        w = w if shaping is None else shaping @ w
        net = RewardNet(net_cfg)
        with torch.no_grad():
            net.feature_scale.copy_(scale)
            net.linear.weight.copy_(torch.as_tensor(w, dtype=torch.float32)[None, :])
            raw = net(obs, act)
        net.eval()
        nets.append(net)
        means.append(float(raw.mean()))
        stds.append(max(float(raw.std()) if raw.numel() > 1 else 1.0, 1e-8))
    record = {**evidence.to_dict(), "single_features": cfg.single_features,
              **({"probe_radii": list(cfg.probe_radii)} if cfg.probe_radii else {}),
              **({"path_model": cfg.path_model} if cfg.path_model != "off" else {})}
    # The posterior of member 0's weights: how sure the labels make the alignment that a
    # policy beats RAW (enquery.reward.improvement).
    covariance = weight_covariance(D, y, evidence.alpha, evidence.column)
    if shaping is not None:
        covariance = shaping @ covariance @ shaping.T
    info = {"best_epoch": 0, "train_pairs": len(pairs), "val_pairs": 0, "evidence": record,
            WEIGHT_COVARIANCE: covariance.tolist(), **(meta or {})}
    return RewardModel(nets, means, stds, info), [{"evidence": record}]
