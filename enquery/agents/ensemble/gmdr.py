"""The goal-modulated diversity regulariser (GMDR) of EnQuery, as pure tensor functions.

L_i = -kappa~ * alpha(d_g) * sum_{j != i} (a_i - a_j)^2,  kappa~ = kappa / |A|^2,
alpha(d_g) = m_dist * d_g + b_dist (paper: m = 1/8, b = 1/4), with the other members' actions
a_j = pi_j(s) on the same states held fixed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from enquery.errors import InvalidInputError


@dataclass(frozen=True)
class GMDRConfig:
    """The goal-modulated diversity regularizer: its weight kappa and the goal-distance modulation."""
    kappa: float = 0.0625
    m_dist: float = 1.0 / 8.0
    b_dist: float = 1.0 / 4.0
    action_dim: int = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.kappa) and self.kappa >= 0 and self.action_dim >= 1
                and math.isfinite(self.m_dist) and math.isfinite(self.b_dist)):
            raise InvalidInputError(f"kappa must be a finite number >= 0: {self}")

    @property
    def kappa_tilde(self) -> float:
        """kappa divided by the squared action dimension (the per-entry weight)."""
        return self.kappa / self.action_dim**2


def goal_weight(goal_distance: torch.Tensor, config: GMDRConfig) -> torch.Tensor:
    """alpha(d_g): linear in the goal distance in metres."""
    return config.m_dist * goal_distance + config.b_dist


def pairwise_diversity(own: torch.Tensor, others: torch.Tensor) -> torch.Tensor:
    """sum_{j != i} |a_i - a_j|^2 for each member i and state.

    ``own``: (E, B, A), member i's actions on its states; ``others``: (E_j, E_i, B, A), member
    j's actions on member i's states. The j = i term is (a_i - a_i)^2 = 0 in value; it is kept
    out explicitly so that gradients never see it either.
    """
    members = own.shape[0]
    diff = own.unsqueeze(0) - others  # (E_j, E_i, B, A)
    squared = (diff * diff).sum(dim=-1)  # (E_j, E_i, B)
    mask = ~torch.eye(members, dtype=torch.bool, device=own.device)
    return (squared * mask[:, :, None]).sum(dim=0)  # (E_i, B)


def gmdr_loss(own: torch.Tensor, others: torch.Tensor, goal_distance: torch.Tensor,
              config: GMDRConfig) -> torch.Tensor:
    """Per-member GMDR loss (E,), averaged over each member's batch; ``others`` is detached."""
    diversity = pairwise_diversity(own, others.detach())
    return -config.kappa_tilde * (goal_weight(goal_distance, config) * diversity).mean(dim=1)
