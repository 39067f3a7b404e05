"""The goal-modulated diversity regulariser (GMDR) of EnQuery, as pure tensor functions.

L_i = -kappa~ * alpha(d_g) * sum_{j != i} (a_i - a_j)^2,  kappa~ = kappa / |A|^2,
alpha(d_g) = m_dist * d_g + b_dist (paper: m = 1/8, b = 1/4), with the other members' actions
a_j = pi_j(s) on the same states held fixed.
"""

from __future__ import annotations

import torch

from enquery.configs.agents import GMDRConfig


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
