"""Bradley-Terry preference loss on summed per-step rewards, as pure tensor functions.

P[tau_1 > tau_2] = 1 / (1 + exp(R(tau_2) - R(tau_1))), R(tau) = sum_t R_hat(s_t, a_t); the loss
is the cross-entropy against the label p (1 = first preferred, 0 = second, 0.5 = equal).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812


def segment_returns(step_rewards: torch.Tensor, segment_ids: torch.Tensor,
                    segments: int) -> torch.Tensor:
    """Sum per-step rewards (N,) into ``segments`` returns by segment id (N,)."""
    out = torch.zeros(segments, dtype=step_rewards.dtype)
    return out.index_add(0, segment_ids, step_rewards)


def preference_logits(returns_a: torch.Tensor, returns_b: torch.Tensor) -> torch.Tensor:
    """R_hat(A) - R_hat(B) per pair: the Bradley-Terry logit of P[A preferred]."""
    return returns_a - returns_b


def bradley_terry_loss(returns_a: torch.Tensor, returns_b: torch.Tensor,
                       labels: torch.Tensor) -> torch.Tensor:
    """Mean cross-entropy of P[a > b] = sigmoid(R_a - R_b) against ``labels`` in [0, 1]."""
    return F.binary_cross_entropy_with_logits(preference_logits(returns_a, returns_b), labels)


def preference_accuracy(returns_a: torch.Tensor, returns_b: torch.Tensor,
                        labels: torch.Tensor) -> float:
    """Share of strict labels (0 or 1) whose preferred segment has the higher return; equal
    labels do not count."""
    strict = labels != 0.5
    if not bool(strict.any()):
        return float("nan")
    predicted = (returns_a > returns_b).float()
    return float((predicted[strict] == labels[strict]).float().mean())
