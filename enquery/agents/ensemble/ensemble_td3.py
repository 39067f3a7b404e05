"""TD3 updates for all ensemble members at once, with GMDR on the actor loss.

The update is SB3's ``TD3.train`` step written for stacked members: the same target-policy
smoothing, clipped double-Q target, summed MSE critic loss, delayed actor update and Polyak
averaging. With kappa = 0 a member's update equals SB3's on the same batch (tested).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, cast

import torch
from torch import nn

from enquery.agents.ensemble.batched_nets import (
    BatchedActor,
    BatchedCritic,
    StateDict,
    member_state_dict,
    sb3_views,
    stack_policies,
)
from enquery.agents.ensemble.gmdr import GMDRConfig, gmdr_loss
from enquery.agents.td3 import TD3Config
from enquery.configs.agents import OPTIMIZERS, PRECISIONS
from enquery.errors import InvalidInputError

if TYPE_CHECKING:
    from enquery.agents.ensemble.bf16_kernels import Bf16Polyak


@dataclass(frozen=True)
class Batch:
    """One batch per member: tensors of shape (E, B, ...)."""

    observations: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor  # (E, B, 1)
    next_observations: torch.Tensor
    dones: torch.Tensor  # (E, B, 1), terminal and not a time limit


def bf16_is_fast() -> bool:
    """Whether this CPU multiplies bfloat16 in hardware (AMX or AVX512-BF16). Without it
    PyTorch emulates bf16 products, ~40x slower than fp32 (measured on an AVX2-only EPYC)."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line for line in f if line.startswith("flags")), "").split()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def resolve_precision(precision: str) -> str:
    """"auto": bf16 where the CPU multiplies it in hardware, else fp32."""
    if precision == "auto":
        return "bf16" if bf16_is_fast() else "fp32"
    return precision


class _Bf16Copy:
    """A network's bf16 copy that its passes run on, with the fp32 master weights that the
    optimiser steps. The values are those of ``torch.autocast`` on the master (tested): the
    same casts, made once per optimiser step into preallocated tensors instead of once per
    autocast region into fresh ones. With ``master_grads`` the copy's gradients go back into
    preallocated fp32 ``.grad`` tensors for a PyTorch optimiser; without, a
    :class:`~enquery.agents.ensemble.bf16_kernels.Bf16Adam` reads them where they are."""

    def __init__(self, master: nn.Module, copy: nn.Module, master_grads: bool = True) -> None:
        self.net = copy.to(torch.bfloat16)
        self.master: list[torch.Tensor] = [*master.parameters()]
        self.params: list[torch.Tensor] = [*self.net.parameters()]
        self.master_grads = [torch.zeros_like(p) for p in self.master] if master_grads else []
        if master_grads:
            for p, grad in zip(self.master, self.master_grads, strict=True):
                p.grad = grad  # the optimiser reads these; never set to None on this path
        self.refresh()

    @torch.no_grad()
    def refresh(self) -> None:
        torch._foreach_copy_(self.params, self.master)

    @torch.no_grad()
    def grads_to_master(self) -> None:
        """Every copy parameter's gradient into the master's (each network's loss reaches all
        of its parameters), then drop them so the next backward writes fresh ones."""
        grads = [p.grad for p in self.params]
        if any(g is None for g in grads):
            raise RuntimeError("a bf16 copy's parameter got no gradient")
        torch._foreach_copy_(self.master_grads, cast(list[torch.Tensor], grads))
        for p in self.params:
            p.grad = None


class _Optimizer(Protocol):
    def step(self) -> Any: ...


SATURATION_HINGE = 2.0  # pre-tanh size beyond which the saturation penalty acts


class EnsembleTD3:
    """``precision="bf16"`` runs the networks' matrix products in bfloat16 (the CPU's AMX
    tiles), with fp32 master weights, fp32 losses and fp32 Adam state; ``optimizer=
    "fused-adam"`` steps all parameters of a network in one fused kernel. Both change float
    rounding, so the defaults stay fp32 and the looped Adam that SB3 uses (see
    ``cards/benchmarks.md`` for what they buy and the A/B of learning quality).

    bf16 with the fused Adam runs by default on the kernels of
    :mod:`~enquery.agents.ensemble.bf16_kernels`, which give PyTorch's fused Adam and lerp bit
    for bit and write the bf16 copies in the same pass; ``bf16_kernels=False`` runs PyTorch's
    own ops instead (the same values; for the benchmark and the tests)."""

    def __init__(self, members: int, obs_dim: int, polar_dim: int, td3: TD3Config,
                 gmdr: GMDRConfig, distance_scale: float, bc_alpha: float = 0.0,
                 precision: str = "fp32", optimizer: str = "adam", bf16_kernels: bool = True,
                 conservative: float = 0.0, saturation_penalty: float = 0.0) -> None:
        if precision not in PRECISIONS or optimizer not in OPTIMIZERS:
            raise InvalidInputError(f"precision must be one of {PRECISIONS} and optimizer one of "
                                    f"{OPTIMIZERS}, got {precision!r}, {optimizer!r}")
        precision = resolve_precision(precision)
        self.precision, self.optimizer = precision, optimizer
        self.members, self.td3, self.gmdr = members, td3, gmdr
        # > 0: TD3+BC (Fujimoto & Gu 2021): the actor loss is -alpha Q / mean|Q| plus the squared
        # distance of its action to the batch's, which keeps offline updates near the data.
        self.bc_alpha = bc_alpha
        if conservative < 0:
            raise InvalidInputError(f"the conservative weight must be >= 0, got {conservative}")
        # > 0: a conservative critic (CQL's gap with the actor's own action as the proposal):
        # each critic's loss adds this weight times mean Q(s, pi(s)) - Q(s, a_buffer), which
        # lowers the value of actions the buffer does not hold, where offline TD3 extrapolates.
        self.conservative = conservative
        # > 0: the actor's loss adds this weight times mean(relu(|u| - 2)^2) of its pre-tanh
        # outputs u: a saturated tanh passes no gradient, so an actor driven into an action
        # corner by a young critic stays there (circling in place); the hinge only acts
        # beyond tanh(2) = 0.96 of full scale, so every action stays reachable.
        if not saturation_penalty >= 0:
            raise InvalidInputError(f"the saturation penalty must be >= 0, got {saturation_penalty}")
        self.saturation_penalty = saturation_penalty
        self.distance_scale = distance_scale  # obs[..., 0] * scale = goal distance in metres
        args = (members, obs_dim, polar_dim, td3.stream_width, td3.stream_layers, td3.net_arch)
        self.actor, self.actor_target = BatchedActor(*args), BatchedActor(*args)
        self.critic, self.critic_target = BatchedCritic(*args), BatchedCritic(*args)
        self.views = sb3_views(self.actor, self.critic, self.actor_target, self.critic_target)
        actor_lr = td3.learning_rate if td3.actor_learning_rate is None else td3.actor_learning_rate
        # bf16: every pass runs on bf16 copies, refreshed after each optimiser (or Polyak) step.
        self._bf16: tuple[_Bf16Copy, _Bf16Copy] | None = None
        self._targets_bf16: tuple[BatchedActor, BatchedCritic] | None = None
        self._kernels = precision == "bf16" and optimizer == "fused-adam" and bf16_kernels
        self._polyak_kernel: Bf16Polyak | None = None
        self.actor_optimizer: _Optimizer
        self.critic_optimizer: _Optimizer
        if precision == "bf16":
            grads = not self._kernels
            self._bf16 = (_Bf16Copy(self.actor, BatchedActor(*args), master_grads=grads),
                          _Bf16Copy(self.critic, BatchedCritic(*args), master_grads=grads))
            self._targets_bf16 = (BatchedActor(*args).to(torch.bfloat16).requires_grad_(False),
                                  BatchedCritic(*args).to(torch.bfloat16).requires_grad_(False))
        if self._kernels:
            # Imported here: numba (~0.3 s to import) only where the kernels run.
            from enquery.agents.ensemble.bf16_kernels import Bf16Adam, Bf16Polyak

            assert self._bf16 is not None and self._targets_bf16 is not None
            actor_copy, critic_copy = self._bf16
            self.actor_optimizer = Bf16Adam(actor_copy.master, actor_copy.params, lr=actor_lr)
            self.critic_optimizer = Bf16Adam(critic_copy.master, critic_copy.params,
                                             lr=td3.learning_rate)
            if td3.tau < 0.5:  # the lerp form the kernel gives bit for bit
                self._polyak_kernel = Bf16Polyak(
                    [*self.critic_target.parameters(), *self.actor_target.parameters()],
                    [*self.critic.parameters(), *self.actor.parameters()],
                    [*self._targets_bf16[1].parameters(), *self._targets_bf16[0].parameters()])
        else:
            fused = True if optimizer == "fused-adam" else None
            self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=actor_lr, fused=fused)
            self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=td3.learning_rate,
                                                     fused=fused)
        self.n_updates = 0

    @torch.no_grad()
    def _refresh_target_copies(self) -> None:
        if self._targets_bf16 is not None:
            actor, critic = self._targets_bf16
            torch._foreach_copy_([*actor.parameters(), *critic.parameters()],
                                 [*self.actor_target.parameters(), *self.critic_target.parameters()])

    def _refresh_copies(self) -> None:
        for copy in self._bf16 or ():
            copy.refresh()
        self._refresh_target_copies()

    def _pass_nets(self) -> tuple[BatchedActor, BatchedCritic]:
        """The actor and critic that the passes run on: the bf16 copies, or the fp32 masters."""
        if self._bf16 is None:
            return self.actor, self.critic
        actor, critic = self._bf16[0].net, self._bf16[1].net
        assert isinstance(actor, BatchedActor) and isinstance(critic, BatchedCritic)
        return actor, critic

    def _inputs(self, x: torch.Tensor) -> torch.Tensor:
        return x.to(torch.bfloat16) if self._bf16 is not None else x

    def _step(self, optimizer: _Optimizer, loss: torch.Tensor, copy: int) -> None:
        """Backward, optimiser step, and (bf16) the fresh copy of the network it stepped."""
        if self._bf16 is None:
            assert isinstance(optimizer, torch.optim.Optimizer)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            return
        loss.backward()
        if self._kernels:  # reads the copy's gradients, writes the fresh copy
            optimizer.step()
            return
        self._bf16[copy].grads_to_master()
        optimizer.step()
        self._bf16[copy].refresh()

    def load_members(self, states: list[StateDict]) -> None:
        if len(states) != self.members:
            raise InvalidInputError(f"expected {self.members} member state dicts, got {len(states)}")
        stack_policies(self.views, states)
        self._refresh_copies()

    def member_state(self, member: int) -> StateDict:
        return member_state_dict(self.views, member)

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic actions: obs (E, N, obs_dim) -> (E, N, 2), always in fp32 (the
        policy that is saved and evaluated)."""
        return self.actor(obs).contiguous()

    def update(self, batch: Batch, noise: torch.Tensor | None = None) -> dict[str, float]:
        """One gradient step for every member. ``noise`` overrides the target smoothing noise."""
        td3 = self.td3
        self.n_updates += 1
        with torch.no_grad():
            if noise is None:
                noise = batch.actions.clone().normal_(0, td3.target_policy_noise)
            noise = noise.clamp(-td3.target_noise_clip, td3.target_noise_clip)
            if self._targets_bf16 is not None:  # the same values autocast would give
                actor_target, critic_target = self._targets_bf16
                next_obs = batch.next_observations.to(torch.bfloat16)
                next_actions = (actor_target(next_obs).float() + noise).clamp(-1, 1)
                next_q = critic_target.q_values(next_obs, next_actions.to(torch.bfloat16))
            else:
                next_actions = (self.actor_target(batch.next_observations) + noise).clamp(-1, 1)
                next_q = self.critic_target.q_values(batch.next_observations, next_actions)
            next_q = next_q.float().min(dim=1).values.unsqueeze(-1)  # (E, B, 1)
            target = batch.rewards + (1 - batch.dones) * td3.gamma * next_q
        critic_loss = self.critic_loss(batch, target)
        self._step(self.critic_optimizer, critic_loss.sum(), copy=1)
        out = {"critic_loss": float(critic_loss.detach().mean())}
        if self.n_updates % td3.policy_delay == 0:
            out.update(self._actor_step(batch))
            self._polyak()
        return out

    def critic_loss(self, batch: Batch, target: torch.Tensor) -> torch.Tensor:
        """Per member: the sum over the critics of the batch-mean squared TD error, as SB3's
        (plus, with ``conservative``, the weighted gap between the actor's and the buffer's
        actions' values, both in one pass over the doubled batch)."""
        actor, critic = self._pass_nets()
        obs, actions = self._inputs(batch.observations), self._inputs(batch.actions)
        if self.conservative <= 0:
            current = critic.q_values(obs, actions).float()
            return ((current - target.transpose(1, 2)) ** 2).mean(dim=2).sum(dim=1)
        with torch.no_grad():
            own = actor(obs)
        b = obs.shape[1]
        both = critic.q_values(torch.cat([obs, obs], dim=1), torch.cat([actions, own], dim=1)).float()
        current, proposed = both[..., :b], both[..., b:]
        td = ((current - target.transpose(1, 2)) ** 2).mean(dim=2).sum(dim=1)
        gap = (proposed - current).mean(dim=2).sum(dim=1)
        return td + self.conservative * gap

    def _actor_step(self, batch: Batch) -> dict[str, float]:
        obs = batch.observations  # (E, B, D)
        e, b, d = obs.shape
        actor, critic = self._pass_nets()
        obs_in = self._inputs(obs)
        if self.saturation_penalty > 0:
            pre = actor.pre_tanh(obs_in).float()
            own = torch.tanh(pre)
            saturation = ((pre.abs() - SATURATION_HINGE).clamp_min(0) ** 2).mean(dim=(1, 2))
        else:
            own = actor(obs_in).float()  # (E, B, A): member i on its own batch, with gradient
            saturation = torch.zeros(e)
        if self.gmdr.kappa > 0:
            # The others' actions are fixed targets: one gradient-free pass of every actor
            # over every member's states, (E_j, E_i * B, D) -> (E_j, E_i, B, A).
            with torch.no_grad():
                everyone = actor(obs_in.reshape(1, e * b, d).expand(e, e * b, d)).float()
            distance = obs[..., 0] * self.distance_scale
            diversity = gmdr_loss(own, everyone.reshape(e, e, b, -1), distance, self.gmdr)
        else:
            diversity = torch.zeros(e)
        q = critic.q1(obs_in, self._inputs(own)).float()
        q_loss = -q.mean(dim=(1, 2))
        if self.bc_alpha > 0:
            scale = self.bc_alpha / q.detach().abs().mean(dim=(1, 2)).clamp_min(1e-6)
            bc = ((own - batch.actions) ** 2).mean(dim=(1, 2))
            loss = scale * q_loss + bc + diversity
        else:
            loss = q_loss + diversity
        if self.saturation_penalty > 0:
            loss = loss + self.saturation_penalty * saturation
        self._step(self.actor_optimizer, loss.sum(), copy=0)
        return {"actor_loss": float(q_loss.detach().mean()),
                "gmdr_loss": float(diversity.detach().mean())}

    @torch.no_grad()
    def _polyak(self) -> None:
        tau = self.td3.tau
        if self._polyak_kernel is not None:  # also writes the targets' bf16 copies
            self._polyak_kernel.step(tau)
            return
        params: list[torch.Tensor] = [*self.critic.parameters(), *self.actor.parameters()]
        targets: list[torch.Tensor] = [*self.critic_target.parameters(), *self.actor_target.parameters()]
        # SB3's polyak_update, t <- (1 - tau) t + tau p, as one pass over the weights.
        torch._foreach_lerp_(targets, params, tau)
        self._refresh_target_copies()
