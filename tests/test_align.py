"""Alignment by relabelling: the formula, lambda = 0, bad input, the table summary."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from enquery import paths
from enquery.agents.policy_io import load_policy
from enquery.align.choice import RAW_EPOCH
from enquery.align.relabel import RelabelledBuffer, learned_rewards, mix_rewards, relabel
from enquery.align.trainer import AlignConfig, align_policies
from enquery.datasets.replay_buffer import Transitions, load_transitions
from enquery.errors import InvalidInputError
from enquery.evaluate.runner import evaluate_policy
from enquery.jobs.align import AlignJob, run_align
from enquery.reward.model import RewardModel, RewardNet, RewardNetConfig


def toy_buffer(n: int = 6, obs_dim: int = 34) -> Transitions:
    rng = np.random.default_rng(0)
    return Transitions(observation=rng.normal(size=(n, obs_dim)).astype(np.float32),
                       next_observation=rng.normal(size=(n, obs_dim)).astype(np.float32),
                       action=rng.uniform(-1, 1, (n, 2)).astype(np.float32),
                       reward=np.arange(n, dtype=np.float32),
                       done=np.array([0, 0, 1, 0, 0, 1], dtype=bool)[:n],
                       timeout=np.array([0, 0, 0, 0, 0, 1], dtype=bool)[:n])


def test_mix_rewards_is_the_papers_formula() -> None:
    task = np.array([1.0, -1.2, 20.0, 0.0])
    learned = np.array([0.5, 2.0, -1.0, 3.0])
    out = mix_rewards(task, learned, 0.06)
    assert np.allclose(out, [0.06 * 0.5 + 0.94 * 1.0, 0.06 * 2.0 - 0.94 * 1.2,
                             -0.06 + 0.94 * 20.0, 0.18])
    assert np.array_equal(mix_rewards(task, learned, 0.0), task)
    with pytest.raises(ValueError, match="lambda"):
        mix_rewards(task, learned, 1.5)


def test_relabelled_toy_buffer_samples_each_runs_rewards() -> None:
    arrays = toy_buffer()
    net = RewardNet(RewardNetConfig())
    model = RewardModel([net], [0.0], [1.0], {})
    r_hat = learned_rewards(model, arrays.observation, arrays.action, "preferences")
    with torch.no_grad():
        direct = net(torch.from_numpy(arrays.observation), torch.from_numpy(arrays.action))
    assert np.allclose(r_hat, direct.numpy(), atol=1e-6)
    normed = learned_rewards(model, arrays.observation, arrays.action, "buffer")
    assert abs(normed.mean()) < 1e-6 and abs(normed.std() - 1) < 1e-6
    columns = np.stack([mix_rewards(arrays.reward, normed, lam) for lam in (0.0, 0.5)])
    buffer = RelabelledBuffer(arrays, columns)
    batch = buffer.sample(np.random.default_rng(1), 32)
    assert batch.rewards.shape == (2, 32, 1)
    obs = batch.observations.numpy()
    for run in range(2):
        idx = [int(np.flatnonzero((arrays.observation == o).all(1))[0]) for o in obs[run]]
        assert np.allclose(batch.rewards[run, :, 0].numpy(), columns[run][idx], atol=1e-5)
        # Time limits bootstrap: only terminal, non-timeout transitions are done.
        assert np.array_equal(batch.dones[run, :, 0].numpy(), [float(i == 2) for i in idx])


def test_reward_model_of_other_observation_size_fails_before_any_work(tmp_path: Path) -> None:
    model = RewardModel([RewardNet(RewardNetConfig(obs_dim=20))], [0.0], [1.0], {})
    model.save(tmp_path / "rm20", card="# test\n")
    with pytest.raises(ValueError, match=r"rm20/config\.json.*size 20.*size 34"):
        run_align(paths.RAW_POLICY, str(paths.DATASETS / "pi_raw_replay_buffer"), tmp_path / "rm20",
                  tmp_path / "out", AlignJob(AlignConfig(epochs=1, updates_per_epoch=1, val_episodes=1)))
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_lambda_zero_changes_nothing_material() -> None:
    """With lambda = 0 the relabelled buffer is pi_raw's own, and a few hundred TD3 updates on
    it keep the success rate (30 scenes; a broken update drives it far down)."""
    raw = load_policy(paths.RAW_POLICY)
    arrays = load_transitions(paths.DATASETS / "pi_raw_replay_buffer")
    scenes = 30
    before, _ = evaluate_policy(raw.act, raw.env_config, 2026, scenes)
    rewards = mix_rewards(arrays.reward, np.zeros(len(arrays)), 0.0)
    cfg = AlignConfig(lam=0.0, epochs=1, updates_per_epoch=300, val_episodes=5, online_steps=0,
                      blends=())  # offline: this buffer has no reward models to score with
    runs, _ = align_policies(raw, RelabelledBuffer(arrays, rewards[None]), cfg, progress=False)
    raw.model.policy.load_state_dict(runs[0].state)
    after, _ = evaluate_policy(raw.act, raw.env_config, 2026, scenes)
    assert before.success_rate >= 0.9
    assert after.success_rate >= before.success_rate - 0.1
    assert runs[0].best_epoch == 1 and len(runs[0].history) == 1


def test_table_summary_marks_and_means(tmp_path: Path) -> None:
    from enquery.experiments.alignment_table import TableConfig, render_markdown, summarise

    rng = np.random.default_rng(0)

    def cell(method: str, n: int, mean: float, runs: int) -> dict:
        rows = []
        for r in range(runs):
            d = rng.normal(mean, 0.3, 100)
            rows.append({"repeat": r, "best_epoch": 1, "episode_min_human_distance": d.tolist(),
                         "evaluation": {"min_human_distance": float(d.mean()), "success_rate": 0.9,
                                        "collision_rate": 0.05, "timeout_rate": 0.05,
                                        "path_length": 5.0}})
        return {"method": method, "queries": n, "runs": rows}

    cells = [cell("EnQ", 15, 3.0, 2), cell("EnQ", 60, 2.99, 2), cell("BL", 15, 1.0, 2),
             cell("BL", 60, 1.0, 2), cell("RAW", 0, 1.2, 1)]
    table = summarise(json.loads(json.dumps(cells)), TableConfig())
    rows = {r["name"]: r for r in table["rows"]}
    assert rows["BL-15"]["significance"] == "***" and rows["RAW"]["significance"] == "***"
    assert rows["EnQ-60"]["p_value"] > 0.05
    assert abs(rows["EnQ-15"]["min_human_distance"] - 3.0) < 0.1
    assert "| EnQ-15 |" in render_markdown(table)


@pytest.mark.slow
def test_tiny_table_end_to_end_and_resume(tmp_path: Path) -> None:
    from enquery.experiments.alignment_table import TableConfig, published_labels, run_table

    cfg = TableConfig(queries=(4,), repeats=2, runs_per_task=2, eval_episodes=4, controls=(4,),
                      align=AlignConfig(epochs=2, updates_per_epoch=10, val_episodes=3))
    args = (tmp_path, cfg, paths.RAW_POLICY, str(paths.DATASETS / "pi_raw_replay_buffer"),
            published_labels(paths.DATASETS))
    table = run_table(*args, workers=1, progress=False, figures=False)
    assert [r["name"] for r in table["rows"]] == ["EnQ-4", "BL-4", "EnQ-4 random labels",
                                                  "BL-4 random labels", "RAW"]
    assert all(r["runs"] == (1 if r["name"] == "RAW" else 2) for r in table["rows"])
    assert (tmp_path / "policies" / "EnQ-4_r1" / "model.safetensors").is_file()
    assert (tmp_path / "policies" / "EnQ-4-random_r1" / "model.safetensors").is_file()
    cells = sorted(p.name for p in (tmp_path / "cells").glob("*.json"))
    assert cells == ["BL-4-random_r0-1.json", "BL-4_r0-1.json", "EnQ-4-random_r0-1.json",
                     "EnQ-4_r0-1.json", "RAW.json"]
    stamp = {p: p.stat().st_mtime_ns for p in (tmp_path / "cells").glob("*.json")}
    again = run_table(*args, workers=1, progress=False, figures=False)  # resumes: nothing to do
    assert again == table
    assert all(p.stat().st_mtime_ns == t for p, t in stamp.items())
    # A table of fewer rows finds the cells it shares (a cell's key holds no list of rows).
    enq = run_table(tmp_path, replace(cfg, methods=("EnQ",)), *args[2:], workers=1,
                    progress=False, figures=False)
    assert [r["name"] for r in enq["rows"]] == ["EnQ-4", "EnQ-4 random labels", "RAW"]
    assert all(p.stat().st_mtime_ns == t for p, t in stamp.items())
    # A damaged cell record is redone, and only that one.
    damaged = tmp_path / "cells" / "BL-4_r0-1.json"
    damaged.write_text(damaged.read_text().replace('"repeat": 1', '"repeat": 7', 1))
    third = run_table(*args, workers=1, progress=False, figures=False)
    assert third == table
    assert damaged.stat().st_mtime_ns != stamp[damaged]
    assert all(p.stat().st_mtime_ns == t for p, t in stamp.items() if p != damaged)
    # Another setting reruns the cells it touches (here every aligned cell, not RAW).
    changed = replace(cfg, align=replace(cfg.align, lam=0.5))
    run_table(tmp_path, changed, *args[2:], workers=1, progress=False, figures=False)
    raw_cell = tmp_path / "cells" / "RAW.json"
    assert raw_cell.stat().st_mtime_ns == stamp[raw_cell]
    assert (tmp_path / "cells" / "EnQ-4_r0-1.json").stat().st_mtime_ns != stamp[
        tmp_path / "cells" / "EnQ-4_r0-1.json"]


def test_align_command_writes_a_card_naming_its_inputs(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from enquery.cli import app

    out = tmp_path / "aligned"
    result = CliRunner().invoke(app, [
        "align", "--reward-model", str(paths.CARDS / "reward_enq_oracle"), "--out", str(out),
        "--align.epochs", "2", "--align.updates-per-epoch", "5", "--align.val-episodes", "2",
        "--align.online-steps", "5", "--evaluation.episodes", "2"])
    assert result.exit_code == 0, result.output
    card = (out / "README.md").read_text()
    assert "datasets/pi_raw_replay_buffer@v0001" in card and "reward_enq_oracle" in card
    assert "0.25 * (R_hat - c), c the 0.9-quantile" in card and "TD3+BC updates (alpha 20)" in card
    assert "Chosen epoch" in card and "highest mean learned gain over RAW" in card
    assert "each collision in the buffer charged" in card and "with probability >= 0.6" in card
    assert "with new experience (5 steps per epoch" in card  # the recipe's, at a test's scale
    assert card.count("## Evaluation") == 1 and "## Usage" in card
    assert f"| threads_used | `{len(__import__('os').sched_getaffinity(0))}` |" in card
    from huggingface_hub import ModelCard

    data = ModelCard.load(out / "README.md").data  # lineage a hub reader sees
    shipped = json.loads((paths.CARDS / "reward_enq_oracle" / "config.json").read_text())
    trained_on = shipped["meta"]["trained_on"]
    assert data.base_model == "cards/pi_raw" and data.library_name == "enquery"
    assert data.datasets == ["datasets/pi_raw_replay_buffer@v0001",
                             f"{trained_on['dataset']}@{trained_on['version']}"]
    lineage = data.to_dict()["enquery"]
    assert lineage["reward_model"].endswith("reward_enq_oracle")
    assert lineage["preferences_content_hash"] == trained_on["content_hash"]
    policy = load_policy(out)
    assert policy.meta["best_epoch"] in (0, 1, 2) and len(policy.meta["history"]) == 2
    assert all("learned_gain" in h for h in policy.meta["history"])
    assert "learned gain over RAW |" in card
    assert json.loads((out / "evaluation.json").read_text())["episodes"] == 2
    by_return = CliRunner().invoke(app, [
        "align", "--reward-model", str(paths.CARDS / "reward_enq_oracle"), "--out",
        str(tmp_path / "return"), "--align.epochs", "1", "--align.updates-per-epoch", "5",
        "--align.val-episodes", "2", "--evaluation.episodes", "2",
        "--align.choice-measure", "return", "--align.online-steps", "3"])
    assert by_return.exit_code == 0, by_return.output
    card = (tmp_path / "return" / "README.md").read_text()
    assert "highest mean learned return" in card and "with new experience (3 steps per epoch" in card
    literal = CliRunner().invoke(app, [
        "align", "--reward-model", str(paths.CARDS / "reward_enq_oracle"), "--out",
        str(tmp_path / "literal"), "--align.epochs", "1", "--align.updates-per-epoch", "5",
        "--align.val-episodes", "2", "--evaluation.episodes", "2", "--recipe", "paper"])
    assert literal.exit_code == 0, literal.output
    card = (tmp_path / "literal" / "README.md").read_text()
    assert "0.06 * R_hat(s, a)" in card and "best success rate" in card and "TD3+BC" not in card
    assert "collision in the buffer charged" not in card


def test_epoch_rules_on_a_toy_history() -> None:
    from enquery.align.choice import RAW_EPOCH, choose_epoch

    history = [  # epoch 3 lingers: most learned return, but its SR falls below the floor
        {"epoch": 1, "success_rate": 0.97, "learned_return": -40.0},
        {"epoch": 2, "success_rate": 0.95, "learned_return": -25.0},
        {"epoch": 3, "success_rate": 0.70, "learned_return": -5.0},
        {"epoch": 4, "success_rate": 0.92, "learned_return": -30.0},
    ]
    assert choose_epoch(history, "success") == 1
    assert choose_epoch(history, "reward", raw_success=0.97, sr_margin=0.03) == 2
    assert choose_epoch(history, "reward", raw_success=0.72, sr_margin=0.03) == 3
    # No epoch within the margin of RAW: RAW ships (epoch 0), never the best of the unsafe.
    assert choose_epoch(history, "reward", raw_success=1.0, sr_margin=0.02) == RAW_EPOCH
    tied = [{"epoch": 1, "success_rate": 0.9, "learned_return": 0.0},
            {"epoch": 2, "success_rate": 0.9, "learned_return": 0.0}]
    assert choose_epoch(tied, "success") == 2 and choose_epoch(tied, "reward", 0.9) == 2
    with pytest.raises(ValueError, match="epoch_rule"):
        choose_epoch(history, "best")


def test_the_improvement_check_leaves_out_epochs_the_reward_is_unsure_of() -> None:
    from enquery.align.choice import RAW_EPOCH, choose_epoch

    history = [
        {"epoch": 1, "success_rate": 0.97, "learned_return": -40.0, "improvement": 0.95},
        {"epoch": 2, "success_rate": 0.97, "learned_return": -25.0, "improvement": 0.6},
        {"epoch": 3, "success_rate": 0.97, "learned_return": -30.0, "improvement": None},
    ]
    assert choose_epoch(history, "reward", 0.97) == 2  # off: the most aligned safe epoch
    # Epoch 2 is the most aligned, but its reward is not sure it beats RAW; epoch 3 is not
    # known (a model without a posterior) and stays eligible.
    assert choose_epoch(history, "reward", 0.97, improvement_level=0.9) == 3
    assert choose_epoch(history[:2], "reward", 0.97, improvement_level=0.9) == 1
    assert choose_epoch(history[1:2], "reward", 0.97, improvement_level=0.9) == RAW_EPOCH


def test_the_gain_measure_does_not_pay_an_epoch_for_lingering() -> None:
    """A timed-out rollout sums the learned term to the time limit: under "return" the epoch
    that lingers where R_hat is high on one scene of thirty outranks the one that finishes
    every scene better than RAW; under "gain" (paired, on the scenes both finish) it does not."""
    from types import SimpleNamespace

    from enquery.align.choice import aligned_score, choose_epoch, learned_gain

    def rollouts(outcomes: list[str], returns: list[float]) -> list[SimpleNamespace]:
        return [SimpleNamespace(outcome=o, value=r) for o, r in zip(outcomes, returns, strict=True)]

    def score(t: SimpleNamespace) -> float:
        return float(t.value)

    raw = rollouts(["success"] * 30, [-50.0] * 30)
    finishes = rollouts(["success"] * 30, [-40.0] * 30)  # 10 better on every scene
    lingers = rollouts(["timeout"] + ["success"] * 29, [2000.0] + [-48.0] * 29)
    history = []
    for epoch, ts in ((1, finishes), (2, lingers)):
        values = [score(t) for t in ts]
        history.append({"epoch": epoch, "success_rate": sum(t.outcome == "success" for t in ts) / 30,
                        "learned_return": sum(values) / 30,
                        "learned_gain": learned_gain(score, ts, values, raw)})
    assert history[1]["learned_return"] > history[0]["learned_return"]
    assert history[0]["learned_gain"] == pytest.approx(10.0)
    assert history[1]["learned_gain"] == pytest.approx(2.0)  # its 29 finished scenes only
    assert choose_epoch(history, "reward", 1.0, sr_margin=0.04) == 2
    assert choose_epoch(history, "reward", 1.0, sr_margin=0.04, measure="gain") == 1
    # No scene both finish: not known, so never preferred; no scorer: no gain either way.
    assert learned_gain(score, rollouts(["timeout"], [9.0]), [9.0], raw[:1]) is None
    assert aligned_score({"learned_gain": None}, "gain") == float("-inf")
    assert learned_gain(None, finishes, [0.0] * 30, raw) == 0.0
    with pytest.raises(InvalidInputError, match="measure"):
        aligned_score(history[0], "win")


def test_step_cost_makes_the_learned_term_a_cost_on_most_states() -> None:
    from enquery.align.relabel import learned_term

    arrays = load_transitions(paths.RAW_BUFFER_DATASET)
    obs, act = arrays.observation[:5000], arrays.action[:5000]
    model = RewardModel([RewardNet(RewardNetConfig(inputs="human"))], [0.0], [1.0], {})
    term, scorer = learned_term(model, obs, act, "buffer", step_cost_quantile=0.9)
    assert abs(float((term < 0).mean()) - 0.9) < 0.01
    assert np.allclose(scorer.per_step(obs[:50], act[:50]), term[:50], atol=1e-5)
    plain, _ = learned_term(model, obs, act, "buffer", None)
    assert abs(plain.mean()) < 1e-6 and abs(plain.std() - 1) < 1e-4


@pytest.mark.slow
def test_improved_recipe_keeps_the_task_when_the_learned_reward_is_zero() -> None:
    """R_hat = 0 everywhere, lambda 0.25 with the step cost, TD3+BC on, the reward epoch rule:
    the relabelled task reward is pi_raw's own (scaled), and the success rate stays (on
    average over three runs: one 300-update run's SR over 30 scenes varies by ~0.05)."""
    raw = load_policy(paths.RAW_POLICY)
    arrays = load_transitions(paths.RAW_BUFFER_DATASET)
    zero = RewardModel([RewardNet(RewardNetConfig(inputs="human"))], [0.0], [1.0], {})
    for p in zero.nets[0].head[-1].parameters():
        torch.nn.init.zeros_(p)
    from enquery.align.relabel import relabel

    cfg = AlignConfig(lam=0.25, epochs=1, updates_per_epoch=300, val_episodes=10, bc_alpha=10.0)
    buffer = relabel(arrays, [zero] * 3, cfg.lam, cfg.normalisation, cfg.step_cost_quantile)
    assert np.allclose(buffer.rewards[0].numpy(), 0.75 * arrays.reward, atol=1e-5)
    before, _ = evaluate_policy(raw.act, raw.env_config, 1001, 30)
    runs, _ = align_policies(raw, buffer, cfg, progress=False)
    after = []
    for run in runs:
        raw.model.policy.load_state_dict(run.state)
        after.append(evaluate_policy(raw.act, raw.env_config, 1001, 30)[0].success_rate)
    assert np.mean(after) >= before.success_rate - 0.1, after
    assert runs[0].raw_success_rate is not None


def test_validation_lidar_and_choice_measure_are_checked() -> None:
    with pytest.raises(InvalidInputError, match="val_lidar must be one of"):
        AlignConfig(val_lidar="sonar")
    with pytest.raises(InvalidInputError, match="choice_measure must be one of"):
        AlignConfig(choice_measure="win")


def test_a_blend_ships_where_no_full_epoch_keeps_the_sr_floor() -> None:
    """With ``blends``, the most aligned candidate that keeps the floor ships: a blend of RAW and
    the most aligned epoch when every full epoch lost SR, RAW when no blend kept it either, and
    the full epoch when it beats every blend."""
    from enquery.align.trainer import _choose

    def rec(epoch: int, sr: float, ret: float, alpha: float | None = None) -> dict:
        r = {"epoch": epoch, "success_rate": sr, "collision_rate": 0.0, "timeout_rate": 0.0,
             "min_human_distance": 1.0, "learned_return": ret, "learned_gain": ret}
        return r if alpha is None else {**r, "alpha": alpha}

    raw = {"w": torch.zeros(2)}
    states = [{"w": torch.ones(2)}, {"w": 2 * torch.ones(2)}]
    history = [rec(1, 0.90, 1.0), rec(2, 0.85, 2.0)]
    cfg = AlignConfig(blends=(0.25, 0.5))
    blends = [(rec(2, 0.97, 0.8, 0.25), {"w": 0.5 * torch.ones(2)}),
              (rec(2, 0.93, 1.5, 0.5), {"w": torch.ones(2)})]
    run = _choose(history, states, blends, raw, 0.98, cfg)
    assert (run.best_epoch, run.alpha, run.shipped_raw) == (2, 0.25, None)
    assert torch.equal(run.state["w"], 0.5 * torch.ones(2)) and run.chosen()["alpha"] == 0.25
    failed = [(rec(2, 0.90, 0.8, 0.25), {"w": 0.5 * torch.ones(2)})]
    assert _choose(history, states, failed, raw, 0.98, cfg).best_epoch == RAW_EPOCH
    good = [rec(1, 0.97, 1.0), rec(2, 0.96, 2.0)]
    assert _choose(good, states, blends, raw, 0.98, cfg).alpha == 1.0
    with pytest.raises(ValueError, match="blends"):
        AlignConfig(blends=(1.5,))


def test_each_reward_model_ships_its_best_lambda() -> None:
    """With ``lam_choices`` each model ships the candidate over lambdas of highest validation
    learned return among those that moved (the smaller lambda on ties), and RAW with every
    lambda's reason when none moved; the relabelled columns use each candidate's lambda."""
    from enquery.align.choice import AlignedRun, best_over_lambdas

    def run(epoch: int, ret: float, reason: str | None = None) -> AlignedRun:
        history = [{"epoch": 1, "success_rate": 1.0, "learned_return": ret}]
        return AlignedRun({"w": torch.full((1,), float(epoch))}, epoch, history, 1.0, reason)

    lams = (0.25, 0.5)
    assert best_over_lambdas([run(1, 1.0), run(1, 3.0)], lams).lam == 0.5
    assert best_over_lambdas([run(1, 2.0), run(1, 2.0)], lams).lam == 0.25
    assert best_over_lambdas([run(1, 1.0), run(RAW_EPOCH, 0.0, "floor")], lams).lam == 0.25
    none = best_over_lambdas([run(RAW_EPOCH, 0.0, "a"), run(RAW_EPOCH, 0.0, "b")], lams)
    assert none.best_epoch == RAW_EPOCH and none.shipped_raw == "at lambda 0.25: a; at lambda 0.5: b"
    with pytest.raises(ValueError, match="lam_choices"):
        AlignConfig(lam=0.25, lam_choices=(0.25,))
    arrays = toy_buffer()
    model = RewardModel([RewardNet(RewardNetConfig())], [0.0], [1.0], {})
    buffer = relabel(arrays, [model, model], [0.0, 0.5])
    assert np.array_equal(buffer.rewards[0].numpy(), arrays.reward)
    assert not np.array_equal(buffer.rewards[1].numpy(), arrays.reward)


def test_a_single_alignment_uses_every_core_and_says_how_many() -> None:
    """``enquery align`` runs on every core (threads 0), the count is resolved from the cores
    this process may use, and torch's own count is restored after the block."""
    import os

    from enquery.agents.threads import resolve_threads, torch_threads
    from enquery.jobs.align import AlignJob

    assert AlignJob().align.threads == 0 and AlignConfig().threads == 1
    cores = len(os.sched_getaffinity(0))
    assert resolve_threads(0) == cores and resolve_threads(3) == 3
    before = torch.get_num_threads()
    with torch_threads(0):
        assert torch.get_num_threads() == cores
    assert torch.get_num_threads() == before
    with pytest.raises(ValueError, match="threads"):
        AlignConfig(threads=-1)
