"""The TD3 actor and critics of N_E members as one set of stacked weights, few large products.

Every layer holds the weights of all members, so one ``baddbmm`` runs it for all of them: the
ensemble (or a stack of alignment runs) trains in one process with batched forward and backward
passes. Activations stay in column layout, (E, features, batch), so that ``W x + b`` chains
without copies and each weight's gradient comes out in the weight's own layout.

Fewer, larger products matter more on a CPU than the arithmetic (each op costs tens of
microseconds of dispatch), so two structures are fused:

- the two feature streams (polar and lidar) run as one block-diagonal MLP: layer 1 maps the
  whole observation to (polar | lidar) units, later layers are block-diagonal; the off-diagonal
  blocks are zero and stay zero (their gradients are masked, so Adam never moves them);
- the critics' first layers, which read the same input, are one product; their later layers run
  as one batch of E x n_critics matrices.

The values are those of SB3's ``TD3Policy`` networks, and a member goes in from, and comes back
out as, an ordinary SB3 policy state dict (:func:`stack_policies`, :func:`member_state_dict`).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import torch
from torch import nn

StateDict = dict[str, torch.Tensor]
# An SB3 state-dict key and the view of one member's tensor that it names.
MemberView = tuple[str, Callable[[int], torch.Tensor]]


def _linear(weight: torch.Tensor, bias: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """(E, out, in), (E, out), (E, in, N) -> (E, out, N)."""
    return torch.baddbmm(bias.unsqueeze(-1), weight, x)


def _q_head(weight: torch.Tensor, bias: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """A critic's output layer, always in fp32 (bf16 weights and inputs are cast up; ~0.1 % of
    the critic's products). A bf16 Q value of ~13 is rounded to steps of 1/16, half the spread
    of Q over a 0.1 change of action that the actor climbs: in bf16 the actor's gradient was
    half noise (cards/benchmarks.md, "bf16 and the Q head"). In fp32 this is ``_linear``."""
    if x.dtype != torch.bfloat16:
        return _linear(weight, bias, x)
    return _linear(weight.float(), bias.float(), x.float())


class _GradientMask:
    """Keeps a block-diagonal weight block-diagonal: zero gradient off the blocks."""

    def __init__(self, mask: torch.Tensor) -> None:
        self.mask = mask

    def __call__(self, grad: torch.Tensor) -> torch.Tensor:
        if self.mask.dtype != grad.dtype:  # a bf16 copy of the network (0 and 1 stay exact)
            self.mask = self.mask.to(grad.dtype)
        return grad * self.mask


class BatchedTwoStream(nn.Module):
    """The polar and lidar streams of the two-stream extractor as one block-diagonal MLP."""

    def __init__(self, members: int, obs_dim: int, polar_dim: int, width: int, layers: int) -> None:
        super().__init__()
        self.width = width
        self.weights, self.biases = nn.ParameterList(), nn.ParameterList()
        for i in range(layers):
            fan_in, polar_in = (obs_dim, polar_dim) if i == 0 else (2 * width, width)
            mask = torch.zeros(2 * width, fan_in)
            mask[:width, :polar_in] = 1
            mask[width:, polar_in:] = 1
            weight = nn.Parameter(torch.zeros(members, 2 * width, fan_in))
            weight.register_hook(_GradientMask(mask))
            self.weights.append(weight)
            self.biases.append(nn.Parameter(torch.zeros(members, 2 * width)))
        self.splits = [(obs_dim, polar_dim)] + [(2 * width, width)] * (layers - 1)

    def forward(self, obs_t: torch.Tensor) -> torch.Tensor:
        """(E, obs_dim, N) -> (E, 2 * width, N): polar features, then lidar features."""
        x = obs_t
        for weight, bias in zip(self.weights, self.biases, strict=True):
            x = torch.relu_(_linear(weight, bias, x))
        return x

    def views(self, prefix: str) -> list[MemberView]:
        w, out = self.width, []
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            polar_in = self.splits[i][1]
            # SB3's Sequential interleaves ReLUs, so its linear layers sit at even indices.
            key = f"{prefix}.features_extractor.{{}}.{2 * i}"
            out += [(key.format("polar") + ".weight", _view(weight, slice(None, w), slice(None, polar_in))),
                    (key.format("polar") + ".bias", _view(bias, slice(None, w))),
                    (key.format("lidar") + ".weight", _view(weight, slice(w, None), slice(polar_in, None))),
                    (key.format("lidar") + ".bias", _view(bias, slice(w, None)))]
        return out


def _view(tensor: torch.Tensor, *index: slice | int) -> Callable[[int], torch.Tensor]:
    return lambda member: tensor[(member, *index)]


class BatchedMLP(nn.Module):
    """Linear layers with ReLU between them, in column layout."""

    def __init__(self, members: int, sizes: Sequence[int]) -> None:
        super().__init__()
        self.weights = nn.ParameterList(
            nn.Parameter(torch.zeros(members, b, a)) for a, b in itertools.pairwise(sizes))
        self.biases = nn.ParameterList(nn.Parameter(torch.zeros(members, b)) for b in sizes[1:])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        last = len(self.weights) - 1
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = _linear(weight, bias, x)
            if i < last:
                x = torch.relu_(x)
        return x

    def views(self, prefix: str) -> list[MemberView]:
        out: list[MemberView] = []
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            out += [(f"{prefix}.{2 * i}.weight", _view(weight)), (f"{prefix}.{2 * i}.bias", _view(bias))]
        return out


class BatchedActor(nn.Module):
    def __init__(self, members: int, obs_dim: int, polar_dim: int, width: int, layers: int,
                 net_arch: Sequence[int], action_dim: int = 2) -> None:
        super().__init__()
        self.features = BatchedTwoStream(members, obs_dim, polar_dim, width, layers)
        self.mu = BatchedMLP(members, [2 * width, *net_arch, action_dim])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """(E, N, obs_dim) -> (E, N, action_dim)."""
        return torch.tanh(self.mu(self.features(obs.transpose(1, 2)))).transpose(1, 2)

    def pre_tanh(self, obs: torch.Tensor) -> torch.Tensor:
        """The pre-activations whose tanh :meth:`forward` returns, (E, N, action_dim)."""
        return self.mu(self.features(obs.transpose(1, 2))).transpose(1, 2)

    def views(self, prefix: str) -> list[MemberView]:
        return self.features.views(prefix) + self.mu.views(f"{prefix}.mu")


class BatchedCritic(nn.Module):
    """n_critics Q heads on one feature extractor (SB3's ``share_features_extractor=False``
    critic: the critics share the critic's extractor, not the actor's)."""

    def __init__(self, members: int, obs_dim: int, polar_dim: int, width: int, layers: int,
                 net_arch: Sequence[int], action_dim: int = 2, n_critics: int = 2) -> None:
        super().__init__()
        self.members, self.n_critics = members, n_critics
        self.fp32_head = True  # False: the output layer in its copy's dtype (the bench's A/B)
        self.features = BatchedTwoStream(members, obs_dim, polar_dim, width, layers)
        sizes = [2 * width + action_dim, *net_arch, 1]
        self.hidden = sizes[1]
        # Layer 1 of all critics as one (E, n_critics * hidden, in) product; later layers as
        # E * n_critics matrices, member-major.
        self.weights = nn.ParameterList([nn.Parameter(torch.zeros(members, n_critics * sizes[1], sizes[0]))])
        self.biases = nn.ParameterList([nn.Parameter(torch.zeros(members, n_critics * sizes[1]))])
        for a, b in itertools.pairwise(sizes[1:]):
            self.weights.append(nn.Parameter(torch.zeros(members * n_critics, b, a)))
            self.biases.append(nn.Parameter(torch.zeros(members * n_critics, b)))

    def q_values(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """(E, N, obs_dim), (E, N, A) -> (E, n_critics, N)."""
        e, n = obs.shape[:2]
        x = torch.cat([self.features(obs.transpose(1, 2)), actions.transpose(1, 2)], dim=1)
        x = torch.relu_(_linear(self.weights[0], self.biases[0], x))
        x = x.reshape(e * self.n_critics, self.hidden, n)
        last = len(self.weights) - 1
        for i in range(1, last + 1):
            head = i == last and self.fp32_head
            x = (_q_head if head else _linear)(self.weights[i], self.biases[i], x)
            if i < last:
                x = torch.relu_(x)
        return x.reshape(e, self.n_critics, n)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> list[torch.Tensor]:
        """Each critic's Q values, (E, N, 1), as SB3's critic returns them."""
        q = self.q_values(obs, actions)
        return [q[:, j, :, None] for j in range(self.n_critics)]

    def q1(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """The first critic only, (E, N, 1), for the actor loss: the gradient reaches the
        actions only. SB3 also fills the critic's gradients here and zeroes them before the
        next critic step; detached weights skip that work and change no result."""
        with torch.no_grad():
            features = self.features(obs.transpose(1, 2))
        x = torch.cat([features, actions.transpose(1, 2)], dim=1)
        h = self.hidden
        x = torch.relu_(_linear(self.weights[0].detach()[:, :h], self.biases[0].detach()[:, :h], x))
        last = len(self.weights) - 1
        for i in range(1, last + 1):
            c = self.n_critics
            head = i == last and self.fp32_head
            x = (_q_head if head else _linear)(self.weights[i].detach()[::c],
                                               self.biases[i].detach()[::c], x)
            if i < last:
                x = torch.relu_(x)
        return x.transpose(1, 2)

    def views(self, prefix: str) -> list[MemberView]:
        out = self.features.views(prefix)
        h = self.hidden
        for j in range(self.n_critics):
            key = f"{prefix}.qf{j}"
            out += [(f"{key}.0.weight", _view(self.weights[0], slice(j * h, (j + 1) * h))),
                    (f"{key}.0.bias", _view(self.biases[0], slice(j * h, (j + 1) * h)))]
            for i in range(1, len(self.weights)):
                out += [(f"{key}.{2 * i}.weight", self._head_view(self.weights[i], j)),
                        (f"{key}.{2 * i}.bias", self._head_view(self.biases[i], j))]
        return out


    def _head_view(self, tensor: torch.Tensor, critic: int) -> Callable[[int], torch.Tensor]:
        return lambda member: tensor[member * self.n_critics + critic]


def sb3_views(actor: BatchedActor, critic: BatchedCritic, actor_target: BatchedActor,
              critic_target: BatchedCritic) -> list[MemberView]:
    """Every tensor of an SB3 ``TD3Policy`` state dict, as a view into the stacked weights."""
    return (actor.views("actor") + critic.views("critic")
            + actor_target.views("actor_target") + critic_target.views("critic_target"))


@torch.no_grad()
def stack_policies(views: list[MemberView], states: Sequence[StateDict]) -> None:
    """Copy SB3 policy state dicts, one per member, into the batched layers."""
    for key, view in views:
        for member, state in enumerate(states):
            view(member).copy_(state[key])


@torch.no_grad()
def member_state_dict(views: list[MemberView], member: int) -> StateDict:
    """Member ``member`` as an SB3 ``TD3Policy`` state dict."""
    return {key: view(member).clone() for key, view in views}
