"""How sure a reward model's labels make us that one policy beats another.

A linear Bradley-Terry reward's weights are known only as well as a few labels pin them down:
their Laplace posterior N(w, Sigma) (:func:`enquery.reward.linear.weight_covariance`). An
aligned policy whose trajectories score higher than RAW's under w may do so through the
weights the labels barely constrain (a model fitted to "shorter paths" from 15 pairs that also
happens to pay for passing close to obstacles); such a policy is what the alignment finds when
it optimises w, and what the teacher then dislikes. The check asks for the improvement under
the whole posterior: with Delta_i the summed feature difference (candidate - reference) on
scene i, the mean gain g = w . mean(Delta) is normal with variance
mean(Delta)' Sigma mean(Delta) + Var_i(w . Delta_i) / n (the weights' uncertainty and the
scenes' sampling), and the check's figure is P[g > 0]. The return is the model's own (no
normalisation: the fitted time weight says what a step is worth), over the scenes both reach
the goal (failures are the SR floor's business).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from enquery.reward.model import RewardModel
from enquery.rollouts.trajectory import Trajectory

WEIGHT_COVARIANCE = "weight_covariance"  # the model meta's key (member 0's weights)


@dataclass(frozen=True)
class Improvement:
    """The model's posterior view of candidate against reference on paired scenes."""

    probability: float  # P[mean gain > 0] under the weights' posterior and the scenes' sampling
    gain: float  # the mean return gain under the fitted weights (the model's own units)
    sd_weights: float
    sd_scenes: float
    scenes: int

    def to_dict(self) -> dict[str, float | int]:
        """A JSON-able dict."""
        return asdict(self)


def improvement(model: RewardModel, candidate: Sequence[Trajectory],
                reference: Sequence[Trajectory]) -> Improvement | None:
    """``candidate[i]`` against ``reference[i]`` (the same scene i) under ``model``'s posterior;
    None for a model without one (the critic-shaped nets, checkpoints from before it was
    recorded) or when no scene has both reaching the goal."""
    cov = model.meta.get(WEIGHT_COVARIANCE)
    net = model.nets[0]
    if net.config.inputs != "features" or cov is None:
        return None
    pairs = [(c, r) for c, r in zip(candidate, reference, strict=True)
             if c.outcome == "success" and r.outcome == "success"]
    if not pairs:
        return None
    w = net.linear.weight.detach().double().numpy()[0]
    delta = np.stack([net.feature_sum(c) - net.feature_sum(r) for c, r in pairs])
    mean = delta.mean(axis=0)
    gain = float(w @ mean)
    var_w = max(float(mean @ np.asarray(cov, dtype=np.float64) @ mean), 0.0)
    var_s = float((delta @ w).var() / len(pairs))
    sd = math.sqrt(var_w + var_s)
    if sd > 0:
        probability = 0.5 * (1.0 + math.erf(gain / (sd * math.sqrt(2.0))))
    else:  # the same trajectories: no reason to prefer either
        probability = 0.5 if gain == 0 else float(gain > 0)
    return Improvement(probability, gain, math.sqrt(var_w), math.sqrt(var_s), len(pairs))
