import numpy as np
import pytest
import torch

from enquery.agents.ensemble.bf16_kernels import Bf16Adam, Bf16Polyak

# Sizes off the 16-lane vectors too (PyTorch's kernels finish those elements in scalar code),
# many of them: a rounding difference shows in a fraction of the elements and steps only.
SHAPES = [(4, 64, 35), (4, 64), (2, 300, 40), *[(n,) for n in range(1, 50)] * 4, (10, 2), (20, 1)]


def test_adam_equals_pytorchs_fused_adam_bit_for_bit():
    gen = torch.Generator().manual_seed(0)
    master = [torch.randn(s, generator=gen) for s in SHAPES]
    reference = [torch.nn.Parameter(m.clone()) for m in master]
    copies = [m.bfloat16().requires_grad_(True) for m in master]
    ours = Bf16Adam(master, copies, lr=3e-4, betas=(0.8, 0.99), eps=1e-6)
    theirs = torch.optim.Adam(reference, lr=3e-4, betas=(0.8, 0.99), eps=1e-6, fused=True)
    for step in range(20):
        grads = [(torch.randn(s, generator=gen) * 10.0 ** (step % 5 - 2)).bfloat16() for s in SHAPES]
        for c, g in zip(copies, grads, strict=True):
            c.grad = g.clone()
        for r, g in zip(reference, grads, strict=True):
            r.grad = g.float()
        ours.step()
        theirs.step()
        for m, r, c in zip(master, reference, copies, strict=True):
            assert torch.equal(m, r.detach()), step
            assert torch.equal(c.detach(), r.detach().bfloat16())  # the copy: PyTorch's cast
            assert c.grad is None  # dropped, so the next backward writes fresh gradients
    state = theirs.state[reference[0]]
    assert torch.equal(ours.exp_avg[0], state["exp_avg"])
    assert torch.equal(ours.exp_avg_sq[0], state["exp_avg_sq"])


def test_adam_needs_every_gradient_and_matching_copies():
    master = [torch.zeros(3), torch.zeros(2)]
    copies = [m.bfloat16().requires_grad_(True) for m in master]
    adam = Bf16Adam(master, copies, lr=1e-3)
    copies[0].grad = torch.ones(3, dtype=torch.bfloat16)
    with pytest.raises(RuntimeError, match="no gradient"):
        adam.step()
    with pytest.raises(ValueError, match="copy of its shape"):
        Bf16Adam(master, copies[::-1], lr=1e-3)
    with pytest.raises(ValueError, match="bf16"):
        Bf16Adam(master, master, lr=1e-3)


def test_polyak_equals_pytorchs_lerp_and_cast_bit_for_bit():
    gen = torch.Generator().manual_seed(1)
    targets = [torch.randn(s, generator=gen) for s in SHAPES]
    sources = [torch.randn(s, generator=gen) for s in SHAPES]
    reference = [t.clone() for t in targets]
    copies = [torch.empty(s, dtype=torch.bfloat16) for s in SHAPES]
    polyak = Bf16Polyak(targets, sources, copies)
    for _ in range(20):
        polyak.step(0.005)
        torch._foreach_lerp_(reference, sources, 0.005)
    for t, r, c in zip(targets, reference, copies, strict=True):
        assert torch.equal(t, r) and torch.equal(c, r.bfloat16())
    with pytest.raises(ValueError, match="tau"):
        polyak.step(0.5)


def test_bf16_rounding_of_special_values_is_pytorchs():
    values = torch.tensor([np.nan, np.inf, -np.inf, 3.4e38, -3.4e38, 1e-40, -0.0, 0.0,
                           1.00390625, 1.01171875, 65504.0, -2.5e-39])  # ties round to even
    copy = torch.empty(len(values), dtype=torch.bfloat16, requires_grad=True)
    adam = Bf16Adam([values.clone()], [copy], lr=0.0)  # lr 0 and zero gradients: p stays p
    copy.grad = torch.zeros(len(values), dtype=torch.bfloat16)
    adam.step()
    expected = values.bfloat16()
    assert torch.isnan(copy[0]) and torch.isnan(expected[0])
    assert torch.equal(copy.detach()[1:], expected[1:])
