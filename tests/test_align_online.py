"""Alignment with new experience: the growing buffer draws from pi_raw's relabelled transitions
and each run's own, new transitions get the same r*, and a tiny online alignment runs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from enquery import paths
from enquery.align.online import GrowingBuffer, collect_schedule
from enquery.align.relabel import RelabelledBuffer, relabel
from enquery.align.trainer import AlignConfig
from enquery.errors import InvalidInputError
from enquery.reward.model import RewardModel, RewardNet, RewardNetConfig
from tests.test_align import toy_buffer


def test_the_schedule_spreads_the_steps_over_the_updates() -> None:
    for updates, steps in ((1000, 1000), (1000, 250), (7, 3), (5, 12), (4, 0)):
        counts = collect_schedule(updates, steps)
        assert counts.sum() == steps and len(counts) == updates
        assert counts.max() - counts.min() <= 1


def test_the_growing_buffer_draws_each_runs_own_transitions() -> None:
    arrays = toy_buffer()
    base = RelabelledBuffer(arrays, np.zeros((2, len(arrays))))
    grown = GrowingBuffer(base, capacity=6)
    for _ in range(6):  # run r's own transitions: observations r + 10, reward r + 1
        obs = np.stack([np.full(34, r + 10.0, dtype=np.float32) for r in range(2)])
        grown.add(obs, np.zeros((2, 2), np.float32), np.array([1.0, 2.0], np.float32), obs,
                  np.array([1.0, 0.0], np.float32))
    batch = grown.sample(np.random.default_rng(0), 4000)
    for run in range(2):
        own = (batch.observations[run, :, 0] == run + 10.0)
        share = float(own.float().mean())
        assert abs(share - 0.5) < 0.05  # 6 own of 12 transitions
        assert bool((batch.rewards[run, own, 0] == run + 1.0).all())
        assert bool((batch.rewards[run, ~own, 0] == 0.0).all())
        assert bool((batch.dones[run, own, 0] == (1.0 if run == 0 else 0.0)).all())
        assert bool((batch.next_observations[run, own] == run + 10.0).all())
        shared_obs = batch.observations[run, ~own]
        assert all(bool((torch.from_numpy(arrays.observation) == o).all(1).any()) for o in shared_obs[:50])


def test_online_alignment_stores_new_experience_with_the_same_reward(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from enquery.agents.policy_io import load_policy
    from enquery.align import trainer
    from enquery.datasets.replay_buffer import load_transitions

    raw = load_policy(paths.RAW_POLICY)
    arrays = load_transitions(paths.RAW_BUFFER_DATASET)
    model = RewardModel([RewardNet(RewardNetConfig(inputs="features"))], [0.0], [1.0], {})
    with torch.no_grad():
        model.nets[0].linear.weight[0, 0] = 1.0  # R_hat = d_h
    buffer = relabel(arrays, [model, model], [0.25, 0.5], "buffer", 0.9)
    cfg = AlignConfig(epochs=2, updates_per_epoch=20, val_episodes=2, online_steps=15,
                      evidence_gate=None)
    seen: list[GrowingBuffer] = []
    real = trainer.GrowingBuffer

    def keep(*args, **kwargs):
        seen.append(real(*args, **kwargs))
        return seen[-1]

    monkeypatch.setattr(trainer, "GrowingBuffer", keep)
    runs, _ = trainer.align_policies(raw, buffer, cfg, progress=False)
    assert len(runs) == 2 and all(len(r.history) == 2 for r in runs)
    grown = seen[0]
    assert grown.added == 30
    for run, lam in enumerate((0.25, 0.5)):
        obs, act = grown.obs[run, :30].numpy(), grown.actions[run, :30].numpy()
        learned = buffer.scorers[run].per_step(obs, act)
        task = grown.task_rewards[run, :30].numpy()
        np.testing.assert_allclose(grown.rewards[run, :30].numpy(),
                                   lam * learned + (1 - lam) * task, rtol=1e-5, atol=1e-5)
        # A transition's next observation is the following one's observation, except where
        # the episode ended and the env was reset.
        nxt, done = grown.next_obs[run, :29].numpy(), grown.dones[run, :29].numpy()
        cont = np.all(np.isclose(nxt, obs[1:]), axis=1)
        assert cont[done == 0].mean() > 0.9
    assert not np.allclose(grown.obs[0, :30], grown.obs[1, :30])  # each run its own scenes
    with pytest.raises(InvalidInputError, match="online_steps"):
        AlignConfig(online_steps=-1)
    with pytest.raises(InvalidInputError, match="conservative_weight"):
        AlignConfig(conservative_weight=-0.5)
    with pytest.raises(InvalidInputError, match="online alignment needs"):
        trainer.align_policies(raw, RelabelledBuffer(arrays, buffer.rewards.numpy()), cfg,
                               progress=False)


def test_table_ii_drives_one_step_per_update_blends_and_the_paper_recipe_neither() -> None:
    from enquery.experiments.alignment_table import TableConfig
    from enquery.recipes import with_recipe

    cfg = TableConfig()
    assert cfg.align.online_steps == cfg.align.updates_per_epoch == 1_000
    assert cfg.align.epochs == 15 and cfg.align.val_episodes == 200
    assert cfg.align.blends == (0.25, 0.5, 0.75)
    from enquery.experiments.panel_config import PanelConfig

    assert PanelConfig().align == cfg.align  # the panel measures Table II's recipe
    paper = with_recipe(cfg, "paper").align
    assert paper.online_steps == 0 and paper.blends == ()  # the paper ships a whole epoch
    assert AlignConfig() == replace(cfg.align, threads=AlignConfig().threads)  # one recipe
