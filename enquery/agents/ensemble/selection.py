"""Per-member model selection on validation scenes during ensemble training.

pi_raw keeps its best periodic evaluation; the ensemble does the same per member. A TD3 member
can collapse late in training (one of four did between T = 10k and 25k in the shipped run), so
each member keeps the snapshot of its best validation success rate, ties going to the later
snapshot (more GMDR training, hence more diversity). Validation scenes come from their own seed,
never the seed that reports use.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from enquery.agents.ensemble.batched_nets import StateDict
from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3
from enquery.configs.agents import SelectionConfig
from enquery.envs.batch import NavBatch
from enquery.envs.config import EnvConfig
from enquery.evaluate.runner import evaluate_policy


def member_policy(ens: EnsembleTD3, member: int) -> Any:
    """Deterministic policy function of one member of a batched ensemble."""

    def act(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(obs, dtype=torch.float32)[None].expand(ens.members, -1, -1)
        return ens.act(x)[member].numpy()

    return act


@dataclass
class BestMembers:
    """``on_step`` callback of :func:`train_ensemble` that tracks each member's best snapshot."""

    config: SelectionConfig
    env_config: EnvConfig
    best_rate: list[float] = field(default_factory=list)
    best_step: list[int] = field(default_factory=list)
    states: list[StateDict] = field(default_factory=list)
    curve: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._nav = NavBatch(self.env_config)

    def __call__(self, step: int, ens: EnsembleTD3) -> None:
        if self.config.every == 0 or step % self.config.every:
            return
        if not self.states:
            self.best_rate = [-1.0] * ens.members
            self.best_step = [0] * ens.members
            self.states = [{} for _ in range(ens.members)]
        rates = []
        for i in range(ens.members):
            result, _ = evaluate_policy(member_policy(ens, i), self.env_config, self.config.seed,
                                        self.config.episodes, batch=self._nav)
            rates.append(result.success_rate)
            if result.success_rate >= self.best_rate[i]:
                self.best_rate[i], self.best_step[i] = result.success_rate, step
                self.states[i] = {k: v.clone() for k, v in ens.member_state(i).items()}
        self.curve.append({"step": step, "success_rate": rates})

    def apply(self, ens: EnsembleTD3) -> None:
        """Load the selected snapshots into ``ens`` (a no-op when nothing was validated)."""
        if self.states:
            ens.load_members(self.states)

    def record(self) -> dict[str, Any]:
        return {"every": self.config.every, "episodes": self.config.episodes,
                "seed": self.config.seed, "best_step": self.best_step,
                "best_validation_success": self.best_rate, "curve": self.curve}
