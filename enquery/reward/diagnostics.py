"""What a reward model learnt: the shortcuts show up here, not only in a downstream table.

Computed on states the model was not trained on (e.g. a replay buffer's), in units of R_hat's
standard deviation over those states with their own actions:

- ``speed_effect``: mean R_hat(s, v = max) - R_hat(s, v = 0) at each state's own turn rate; a
  model that learnt "fast is good" has a large positive value, "slow is good" a negative one.
- ``turn_effect``: mean |R_hat(s, omega = +max) - R_hat(s, omega = -max)| at the state's speed.
- ``spearman_human_distance``: rank correlation of R_hat(s, a) with the human distance d_h, the
  oracle teacher's own feature (it prefers the larger minimum d_h).
- ``length_bias``: rank correlation of a segment's predicted return with its length over the
  labelled segments (a per-step reward that is positive on average pays for long episodes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import stats

from enquery.reward.model import RewardModel
from enquery.rollouts.trajectory import Trajectory


@dataclass(frozen=True)
class RewardDiagnostics:
    """What a reward model learnt, measured on states it was not trained on (speed and turn
    effects, rank correlation with d_h)."""
    states: int
    state_source: str
    speed_effect: float
    turn_effect: float
    spearman_human_distance: float
    length_bias: float | None

    def to_dict(self) -> dict[str, Any]:
        """The diagnostics as a JSON-able dict."""
        return asdict(self)

    def markdown(self) -> str:
        """The diagnostics as a markdown table for a card."""
        rows = [("states (not trained on)", f"{self.states} of {self.state_source}"),
                ("R_hat change v = 0 -> v max [std]", f"{self.speed_effect:+.2f}"),
                ("R_hat change omega -max -> +max, absolute [std]", f"{self.turn_effect:.2f}"),
                ("Spearman(R_hat, d_h)", f"{self.spearman_human_distance:+.2f}"),
                ("Spearman(segment return, length)",
                 "-" if self.length_bias is None else f"{self.length_bias:+.2f}")]
        return ("| diagnostic | value |\n| --- | --- |\n"
                + "\n".join(f"| {k} | {v} |" for k, v in rows))


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return 0.0
    return float(stats.spearmanr(a, b).statistic)


def diagnose(model: RewardModel, obs: np.ndarray, actions: np.ndarray, human_distance: np.ndarray,
             source: str, segments: Sequence[Trajectory] = ()) -> RewardDiagnostics:
    """Diagnostics of ``model`` on states ``obs`` with their actions (normalised, in [-1, 1])
    and human distances in metres; ``segments`` (the labelled ones) for the length bias."""
    obs = np.asarray(obs, dtype=np.float32)
    actions = np.asarray(actions, dtype=np.float32)
    r = model.rewards(obs, actions)
    scale = max(float(r.std()), 1e-8)

    def at(v: float | None = None, w: float | None = None) -> np.ndarray:
        a = actions.copy()
        if v is not None:
            a[:, 0] = v
        if w is not None:
            a[:, 1] = w
        return model.rewards(obs, a)

    speed = float((at(v=1.0) - at(v=-1.0)).mean()) / scale
    turn = float(np.abs(at(w=1.0) - at(w=-1.0)).mean()) / scale
    length_bias = None
    if len(segments) >= 3 and len({len(s) for s in segments}) > 1:
        returns = np.array([model.score(s).sum() for s in segments])
        length_bias = _spearman(returns, np.array([len(s) for s in segments], dtype=float))
    return RewardDiagnostics(len(obs), source, speed, turn,
                             _spearman(r, np.asarray(human_distance, dtype=float)), length_bias)
