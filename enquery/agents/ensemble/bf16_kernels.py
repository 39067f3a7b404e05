"""Adam and Polyak steps that also write the bf16 copy the next passes run on, in one pass.

On the bf16 path (:class:`~enquery.agents.ensemble.ensemble_td3.EnsembleTD3`) every optimiser
step was three memory-bound passes over a network: the copy's bf16 gradients into fp32 ``.grad``
tensors, PyTorch's fused Adam on the fp32 masters, and the masters back into the bf16 copy; each
Polyak step two (the lerp, then the target's copy). Memory traffic, not arithmetic, bounds them
(2 vCPUs, ~11 GB/s each), so the kernels here read the bf16 gradients as they are and write the
bf16 copy from the value still in a register: Adam's pass costs what PyTorch's fused Adam alone
costs, and the casts come free (``python -m enquery.bench.align``).

The arithmetic is PyTorch's: its fused CPU Adam (same float32 coefficients, same operation
order and fused multiply-adds, bias corrections in double; a tensor's last n % 16 elements,
which PyTorch finishes in scalar code, go to PyTorch's kernel) and its lerp (``t + w (p - t)``
as one fused multiply-add for w < 0.5); the casts round to nearest even, as
``Tensor.to(torch.bfloat16)`` does. The tests hold the results to PyTorch's bit for bit.
Numba compiles the kernels on first use (cached on disk).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, cast

import numba
import numpy as np
import torch
from llvmlite import ir
from numba import types
from numba.extending import intrinsic


def _bits_to_f32_typing(typingctx: Any, bits: Any) -> Any:
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], context.get_value_type(types.float32))
    return types.float32(types.uint32), codegen


_bits_to_f32: Any = intrinsic(_bits_to_f32_typing)


def _f32_to_bits_typing(typingctx: Any, value: Any) -> Any:
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], context.get_value_type(types.uint32))
    return types.uint32(types.float32), codegen


_f32_to_bits: Any = intrinsic(_f32_to_bits_typing)


def _fma_typing(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        f32 = context.get_value_type(types.float32)
        fn = builder.module.declare_intrinsic("llvm.fma", [f32], ir.FunctionType(f32, [f32] * 3))
        return builder.call(fn, args)
    return types.float32(types.float32, types.float32, types.float32), codegen


_fma: Any = intrinsic(_fma_typing)


@numba.njit(inline="always")
def _from_bf16(half: np.uint16) -> np.float32:
    return _bits_to_f32(np.uint32(half) << np.uint32(16))


@numba.njit(inline="always")
def _to_bf16(value: np.float32) -> np.uint16:
    """Round to nearest even; a NaN stays a (quiet) NaN."""
    bits = _f32_to_bits(value)
    if value != value:
        return np.uint16((bits >> np.uint32(16)) | np.uint32(0x40))
    rounding = np.uint32(0x7FFF) + ((bits >> np.uint32(16)) & np.uint32(1))
    return np.uint16((bits + rounding) >> np.uint32(16))


@numba.njit(cache=True, boundscheck=False, nogil=True, error_model="numpy")
def _adam(param: np.ndarray, grad: np.ndarray, exp_avg: np.ndarray, exp_avg_sq: np.ndarray,
          copy: np.ndarray, beta1: np.float32, beta2: np.float32, coef1: np.float32,
          coef2: np.float32, neg_step_size: np.float32, bc2_sqrt: np.float32, eps: np.float32) -> None:
    for i in range(param.size):
        g = _from_bf16(grad[i])
        m = _fma(coef1, g - exp_avg[i], exp_avg[i])  # exp_avg.lerp_(grad, 1 - beta1)
        v = _fma(coef2 * g, g, exp_avg_sq[i] * beta2)
        exp_avg[i] = m
        exp_avg_sq[i] = v
        p = param[i] + neg_step_size * m / (np.sqrt(v) / bc2_sqrt + eps)
        param[i] = p
        copy[i] = _to_bf16(p)


@numba.njit(cache=True, boundscheck=False, nogil=True, error_model="numpy")
def _lerp(target: np.ndarray, source: np.ndarray, copy: np.ndarray, weight: np.float32) -> None:
    for i in range(target.size):
        t = _fma(weight, source[i] - target[i], target[i])
        target[i] = t
        copy[i] = _to_bf16(t)


def _words(t: torch.Tensor) -> np.ndarray:
    """A contiguous bf16 tensor's storage as uint16 words (no copy)."""
    if t.dtype != torch.bfloat16 or not t.is_contiguous():
        raise ValueError(f"expected a contiguous bf16 tensor, got {t.dtype} {tuple(t.stride())}")
    return t.detach().view(torch.int16).numpy().view(np.uint16).reshape(-1)


def _floats(t: torch.Tensor) -> np.ndarray:
    if t.dtype != torch.float32 or not t.is_contiguous():
        raise ValueError(f"expected a contiguous fp32 tensor, got {t.dtype} {tuple(t.stride())}")
    return t.detach().numpy().reshape(-1)


# PyTorch's fused Adam runs 16-float vectors and finishes a tensor's last n % 16 elements in
# scalar code that rounds differently; those few elements go to PyTorch's own kernel.
_LANES = 16


class Bf16Adam:
    """Adam (PyTorch's defaults: no weight decay, no amsgrad) on fp32 master weights, stepped
    by the gradients of their bf16 copies, which each step rewrites from the new masters."""

    def __init__(self, master: Sequence[torch.Tensor], copy: Sequence[torch.Tensor], lr: float,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:
        if len(master) != len(copy) or any(m.shape != c.shape for m, c in zip(master, copy, strict=True)):
            raise ValueError("each master weight needs a bf16 copy of its shape")
        self.master, self.copy = list(master), list(copy)
        self.lr, self.betas, self.eps = lr, betas, eps
        self.exp_avg = [torch.zeros_like(m) for m in self.master]
        self.exp_avg_sq = [torch.zeros_like(m) for m in self.master]
        self._heads = [m.numel() - m.numel() % _LANES for m in self.master]
        self._arrays = [(_floats(m)[:h], _floats(a)[:h], _floats(s)[:h], _words(c)[:h])
                        for m, a, s, c, h in zip(self.master, self.exp_avg, self.exp_avg_sq,
                                                 self.copy, self._heads, strict=True)]
        # The tails: which tensors have one, and views past the head of (master, exp_avg,
        # exp_avg_sq, copy).
        self._tailed = [i for i, (m, h) in enumerate(zip(self.master, self._heads, strict=True))
                        if h < m.numel()]
        self._tails = [[t.detach().view(-1)[self._heads[i]:] for t in
                        (self.master[i], self.exp_avg[i], self.exp_avg_sq[i], self.copy[i])]
                       for i in self._tailed]
        self._tail_steps = [torch.zeros((), dtype=torch.float32) for _ in self._tailed]
        self.steps = 0

    def state_tensors(self, prefix: str, tensors: dict[str, torch.Tensor]) -> dict[str, Any]:
        """Put the moments into ``tensors`` under ``prefix``; return the step count (JSON-able)
        for :meth:`load_state_tensors`."""
        for i, (avg, sq) in enumerate(zip(self.exp_avg, self.exp_avg_sq, strict=True)):
            tensors[f"{prefix}.{i}.exp_avg"] = avg.clone()
            tensors[f"{prefix}.{i}.exp_avg_sq"] = sq.clone()
        return {"bf16_adam_steps": self.steps}

    @torch.no_grad()
    def load_state_tensors(self, prefix: str, tensors: dict[str, torch.Tensor],
                           record: dict[str, Any]) -> None:
        """Restore what :meth:`state_tensors` saved (in place: the kernels hold views)."""
        for i, (avg, sq) in enumerate(zip(self.exp_avg, self.exp_avg_sq, strict=True)):
            avg.copy_(tensors[f"{prefix}.{i}.exp_avg"])
            sq.copy_(tensors[f"{prefix}.{i}.exp_avg_sq"])
        self.steps = int(record["bf16_adam_steps"])

    @torch.no_grad()
    def step(self) -> None:
        """One step from the copies' ``.grad`` (then dropped, so the next backward writes fresh
        ones); every copy must have one, as every parameter of a network's loss does here."""
        grads = [c.grad for c in self.copy]
        if any(g is None for g in grads):
            raise RuntimeError("a bf16 copy's parameter got no gradient")
        words = [_words(cast(torch.Tensor, g).contiguous()) for g in grads]
        self.steps += 1
        beta1, beta2 = self.betas
        # As PyTorch's fused Adam: the step's scalars in double, then float32.
        f32 = np.float32
        scalars = (f32(beta1), f32(beta2), f32(1 - beta1), f32(1 - beta2),
                   f32(-self.lr / (1 - beta1 ** self.steps)), f32(math.sqrt(1 - beta2 ** self.steps)),
                   f32(self.eps))
        for (param, exp_avg, exp_avg_sq, copy), grad, head in zip(self._arrays, words, self._heads,
                                                                   strict=True):
            _adam(param, grad[:head], exp_avg, exp_avg_sq, copy, *scalars)
        if self._tailed:
            for t in self._tail_steps:
                t.fill_(self.steps)
            tail_grads = [cast(torch.Tensor, grads[i]).reshape(-1)[self._heads[i]:].float()
                          for i in self._tailed]
            params, exp_avgs, exp_avg_sqs, copies = (list(views) for views in zip(*self._tails, strict=True))
            torch._fused_adam_(params, tail_grads, exp_avgs, exp_avg_sqs, [], self._tail_steps,
                               lr=self.lr, beta1=beta1, beta2=beta2, weight_decay=0.0,
                               eps=self.eps, amsgrad=False, maximize=False)
            torch._foreach_copy_(copies, params)
        for c in self.copy:
            c.grad = None


class Bf16Polyak:
    """Polyak averaging t <- t + tau (p - t) of fp32 targets that also rewrites their bf16 copies."""

    def __init__(self, targets: Sequence[torch.Tensor], sources: Sequence[torch.Tensor],
                 copies: Sequence[torch.Tensor]) -> None:
        if not len(targets) == len(sources) == len(copies):
            raise ValueError("each target needs a source and a bf16 copy")
        self._arrays = [(_floats(t), _floats(s), _words(c))
                        for t, s, c in zip(targets, sources, copies, strict=True)]

    def step(self, tau: float) -> None:
        if not 0 <= tau < 0.5:  # PyTorch's lerp takes the other form from 0.5 on
            raise ValueError(f"tau must lie in [0, 0.5), got {tau}")
        for target, source, copy in self._arrays:
            _lerp(target, source, copy, np.float32(tau))
