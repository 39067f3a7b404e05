"""The ceiling benchmark records every matrix product of an update and counts its FLOPs right."""

from __future__ import annotations

import json

import pytest
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from enquery.bench.ceiling import (
    MatmulRecorder,
    product_flops,
    replay_seconds,
    shipped_ensemble_ms_per_step,
)
from enquery.checkpoints import CONFIG_FILE, CheckpointError
from enquery.checkpoints.folder import FORMAT_VERSION


def test_recorder_sees_forward_and_backward_products_and_counts_their_flops() -> None:
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(7, 5), nn.ReLU(), nn.Linear(5, 3))
    x = torch.randn(4, 7)
    stacked = torch.randn(2, 4, 6, requires_grad=True)
    w = torch.randn(2, 6, 3, requires_grad=True)
    recorder, counter = MatmulRecorder(), FlopCounterMode(display=False)
    with recorder, counter:
        (net(x).sum() + torch.bmm(stacked, w).sum()).backward()
    # forward: 2 addmm + 1 bmm; backward: the weights' and the hidden input's gradients (the
    # first layer's input needs none) and both bmm operands' gradients
    assert len(recorder.calls) == 3 + 3 + 2
    assert product_flops(recorder.calls) == counter.get_total_flops()
    assert replay_seconds(recorder.calls, repeats=2) > 0.0


def test_shipped_ensemble_rate_is_read_from_its_card(tmp_path) -> None:
    card = {"format_version": FORMAT_VERSION, "kind": "td3-ensemble",
            "training": {"wall_s": 50.0, "config": {"steps": 1000}}}
    (tmp_path / CONFIG_FILE).write_text(json.dumps(card))
    assert shipped_ensemble_ms_per_step(tmp_path) == 50.0
    assert shipped_ensemble_ms_per_step() > 0.0  # the shipped card's own record
    del card["training"]["wall_s"]
    (tmp_path / CONFIG_FILE).write_text(json.dumps(card))
    with pytest.raises(CheckpointError, match=r"config\.json: no recorded training wall time"):
        shipped_ensemble_ms_per_step(tmp_path)
