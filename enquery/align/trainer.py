"""Batch TD3 updates on relabelled buffers, many alignment runs at once.

Each run starts from all of pi_raw's weights (actor, critics, targets) and takes plain TD3
updates (GMDR off) on its own reward column; K runs share one stacked network
(:class:`EnsembleTD3` with kappa = 0, whose update equals SB3's ``TD3.train``, tested). After
every epoch each run is validated, and each keeps its epoch of best validation success rate.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from enquery.agents.ensemble.batched_nets import StateDict
from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.ensemble.selection import member_policy
from enquery.agents.policy_io import LoadedPolicy
from enquery.agents.threads import torch_threads
from enquery.align.relabel import RelabelledBuffer
from enquery.envs.batch import NavBatch
from enquery.evaluate.runner import evaluate_policy


@dataclass(frozen=True)
class AlignConfig:
    lam: float = 0.06  # lambda, the paper's reward weighting factor
    normalisation: str = "buffer"  # of R_hat before mixing: "buffer" or "preferences"
    epochs: int = 3
    updates_per_epoch: int = 10_000  # the paper's epoch
    val_episodes: int = 100
    val_seed: int = 1_000  # validation scenes for the epoch choice; reports use another seed
    seed: int = 0
    threads: int = 1

    def __post_init__(self) -> None:
        if not 0.0 <= self.lam <= 1.0:
            raise ValueError(f"lambda must lie in [0, 1], got {self.lam}")
        if self.epochs < 1 or self.updates_per_epoch < 1 or self.val_episodes < 1:
            raise ValueError(f"epochs, updates per epoch and validation episodes must be >= 1: {self}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class AlignedRun:
    state: StateDict  # SB3 policy state dict of the chosen epoch
    best_epoch: int
    history: list[dict[str, float]]  # per epoch: validation SR, CR, TR, min d_h


def align_policies(raw: LoadedPolicy, buffer: RelabelledBuffer, cfg: AlignConfig,
                   progress: bool = True, desc: str = "align") -> tuple[list[AlignedRun], float]:
    """Align ``buffer.runs`` copies of ``raw``, one per reward column; returns runs and wall s."""
    with torch_threads(cfg.threads):
        return _align(raw, buffer, cfg, progress, desc)


def _align(raw: LoadedPolicy, buffer: RelabelledBuffer, cfg: AlignConfig, progress: bool,
           desc: str) -> tuple[list[AlignedRun], float]:
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng([cfg.seed, 0xA11])
    env_cfg, td3 = raw.env_config, raw.td3_config
    k = buffer.runs
    ens = EnsembleTD3(k, env_cfg.obs_dim, env_cfg.polar_dim, td3, GMDRConfig(kappa=0.0),
                      env_cfg.distance_scale)
    ens.load_members([dict(raw.model.policy.state_dict())] * k)
    nav = NavBatch(env_cfg)
    best: list[tuple[float, int, StateDict]] = [(-1.0, 0, {})] * k
    history: list[list[dict[str, float]]] = [[] for _ in range(k)]
    t0 = time.perf_counter()
    bar = tqdm(total=cfg.epochs * cfg.updates_per_epoch, desc=desc, disable=not progress,
               mininterval=2, unit="upd")
    for epoch in range(1, cfg.epochs + 1):
        for _ in range(cfg.updates_per_epoch):
            ens.update(buffer.sample(rng, td3.batch_size))
            bar.update(1)
        for i in range(k):
            result, _ = evaluate_policy(member_policy(ens, i), env_cfg, cfg.val_seed,
                                        cfg.val_episodes, batch=nav)
            history[i].append({"epoch": epoch, "success_rate": result.success_rate,
                               "collision_rate": result.collision_rate,
                               "timeout_rate": result.timeout_rate,
                               "min_human_distance": result.min_human_distance})
            if result.success_rate >= best[i][0]:  # ties go to the later, more aligned epoch
                state = {name: t.clone() for name, t in ens.member_state(i).items()}
                best[i] = (result.success_rate, epoch, state)
        bar.set_postfix(val_sr=round(float(np.mean([h[-1]["success_rate"] for h in history])), 3))
    bar.close()
    runs = [AlignedRun(state=b[2], best_epoch=b[1], history=h)
            for b, h in zip(best, history, strict=True)]
    return runs, time.perf_counter() - t0
