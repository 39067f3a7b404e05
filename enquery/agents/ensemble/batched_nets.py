"""The TD3 actor and critics of N_E members as one set of stacked weights.

Every layer holds a weight of shape (E, out, in), so one ``baddbmm`` runs a layer for all members
at once: the ensemble trains in one process with batched forward and backward passes instead of
E separate networks. Weights are laid out exactly like SB3's ``TD3Policy`` state dict, so a member
goes in from, and comes back out as, an ordinary SB3 policy (see :func:`stack_policies` and
:func:`member_state_dict`).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import cast

import torch
from torch import nn

StateDict = dict[str, torch.Tensor]


class BatchedLinear(nn.Module):
    def __init__(self, members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(members, out_features, in_features))
        self.bias = nn.Parameter(torch.zeros(members, out_features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (E, N, in) -> (E, N, out), computed as (W x^T + b)^T: the weight's gradient then
        comes out in the weight's own (E, out, in) layout, where x W^T would give it
        transposed and autograd would copy every weight gradient once more."""
        return torch.baddbmm(self.bias.unsqueeze(2), self.weight, x.transpose(1, 2)).transpose(1, 2)


class BatchedMLP(nn.Module):
    """Linear layers with ReLU between them (and after the last one when ``last_relu``)."""

    def __init__(self, members: int, sizes: Sequence[int], last_relu: bool) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            BatchedLinear(members, a, b) for a, b in itertools.pairwise(sizes))
        self.last_relu = last_relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1 or self.last_relu:
                x = torch.relu(x)
        return x


class BatchedTwoStream(nn.Module):
    def __init__(self, members: int, obs_dim: int, polar_dim: int, width: int, layers: int) -> None:
        super().__init__()
        self.polar_dim = polar_dim
        self.polar = BatchedMLP(members, [polar_dim] + [width] * layers, last_relu=True)
        self.lidar = BatchedMLP(members, [obs_dim - polar_dim] + [width] * layers, last_relu=True)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.polar(obs[..., : self.polar_dim]),
                          self.lidar(obs[..., self.polar_dim:])], dim=-1)


class BatchedActor(nn.Module):
    def __init__(self, members: int, obs_dim: int, polar_dim: int, width: int, layers: int,
                 net_arch: Sequence[int], action_dim: int = 2) -> None:
        super().__init__()
        self.features = BatchedTwoStream(members, obs_dim, polar_dim, width, layers)
        self.mu = BatchedMLP(members, [2 * width, *net_arch, action_dim], last_relu=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.mu(self.features(obs)))


class BatchedCritic(nn.Module):
    def __init__(self, members: int, obs_dim: int, polar_dim: int, width: int, layers: int,
                 net_arch: Sequence[int], action_dim: int = 2, n_critics: int = 2) -> None:
        super().__init__()
        self.features = BatchedTwoStream(members, obs_dim, polar_dim, width, layers)
        self.q = nn.ModuleList(
            BatchedMLP(members, [2 * width + action_dim, *net_arch, 1], last_relu=False)
            for _ in range(n_critics))

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> list[torch.Tensor]:
        x = torch.cat([self.features(obs), actions], dim=-1)
        return [q(x) for q in self.q]

    def q1(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        # As in SB3: the actor's gradient reaches the critic only through the actions.
        with torch.no_grad():
            features = self.features(obs)
        return self.q[0](torch.cat([features, actions], dim=-1))


def _linears(prefix: str, mlp: nn.Module) -> list[tuple[str, BatchedLinear]]:
    # SB3's Sequential interleaves ReLUs, so its linear layers sit at even indices.
    assert isinstance(mlp, BatchedMLP)
    return [(f"{prefix}.{2 * i}", cast(BatchedLinear, layer)) for i, layer in enumerate(mlp.layers)]


def _pairs(prefix: str, batched: BatchedActor | BatchedCritic) -> list[tuple[str, BatchedLinear]]:
    """(SB3 key prefix, batched layer) for every linear layer of an actor or critic."""
    feats = batched.features
    out = (_linears(f"{prefix}.features_extractor.polar", feats.polar)
           + _linears(f"{prefix}.features_extractor.lidar", feats.lidar))
    if isinstance(batched, BatchedActor):
        return out + _linears(f"{prefix}.mu", batched.mu)
    for q_index, q in enumerate(batched.q):
        out += _linears(f"{prefix}.qf{q_index}", q)
    return out


def layer_map(actor: BatchedActor, critic: BatchedCritic, actor_target: BatchedActor,
              critic_target: BatchedCritic) -> list[tuple[str, BatchedLinear]]:
    return (_pairs("actor", actor) + _pairs("critic", critic)
            + _pairs("actor_target", actor_target) + _pairs("critic_target", critic_target))


@torch.no_grad()
def stack_policies(layers: list[tuple[str, BatchedLinear]], states: Sequence[StateDict]) -> None:
    """Copy SB3 policy state dicts, one per member, into the batched layers."""
    for key, layer in layers:
        layer.weight.copy_(torch.stack([s[f"{key}.weight"] for s in states]))
        layer.bias.copy_(torch.stack([s[f"{key}.bias"] for s in states]))


@torch.no_grad()
def member_state_dict(layers: list[tuple[str, BatchedLinear]], member: int) -> StateDict:
    """Member ``member`` as an SB3 ``TD3Policy`` state dict."""
    out: StateDict = {}
    for key, layer in layers:
        out[f"{key}.weight"] = layer.weight[member].clone()
        out[f"{key}.bias"] = layer.bias[member].clone()
    return out
