"""Aligning to the preference a person has: the navigation-feature reward learns teachers on
features other than the human's distance, its evidence test tells labels from coin flips, the
teacher's verdict (win rate against RAW) is counted as documented, and a run with no safe epoch
or no evidence ships RAW and says so."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats

from enquery import paths
from enquery.align.trainer import AlignConfig
from enquery.envs.config import OBS_GOAL_BEARING
from enquery.errors import InvalidInputError
from enquery.evaluate.preference import predicted_win_probability, win_rate
from enquery.queries.dataset import read_queries, slice_trajectory
from enquery.reward.features import PATH_COLUMN, PROGRESS_COLUMN
from enquery.reward.model import RewardModel
from enquery.reward.train import RewardTrainConfig, train_reward_model
from enquery.rollouts.trajectory import Trajectory
from enquery.teachers.simulated import STATISTICS, make_teacher


@pytest.fixture(scope="module")
def enq_segments() -> list[tuple[Trajectory, Trajectory]]:
    q = read_queries(paths.DATASETS / "enq_queries")
    return [(q.segment(p.a), q.segment(p.b)) for p in q.pairs]


def _draw(segments: list[tuple[Trajectory, Trajectory]], teacher: str, seed: int, n: int = 15
          ) -> tuple[list[tuple[Trajectory, Trajectory, float]], list[Trajectory]]:
    judge, rng = make_teacher(teacher), np.random.default_rng(seed)
    idx = rng.permutation(len(segments))
    train = [(a, b, judge(a, b, rng)) for a, b in (segments[i] for i in idx[:n])]
    held_out = [t for i in idx[n:] for t in segments[i]]
    return [p for p in train if p[2] is not None], held_out


@pytest.mark.parametrize("teacher", ["shorter-path", "smoother-path", "personal-space"])
def test_a_teacher_off_the_human_distance_is_learnt(enq_segments, teacher: str) -> None:
    """15 labelled pairs, five draws: the learned return difference ranks held-out pairs by
    the difference of the teacher's own statistic (positive Spearman every time, clearly so on
    average). Differences within a pair, as the labels compare: across scenes a return need
    not rank (the detour model charges a path's excess over the distance to its goal)."""
    rhos = []
    for seed in range(5):
        train, held_out = _draw(enq_segments, teacher, seed)
        model, _ = train_reward_model(train, RewardTrainConfig(seed=seed, permutations=0))
        pairs = list(zip(held_out[0::2], held_out[1::2], strict=True))
        predicted = [float(model.score(x).sum() - model.score(y).sum()) for x, y in pairs]
        truth = [STATISTICS[teacher](x) - STATISTICS[teacher](y) for x, y in pairs]
        rhos.append(stats.spearmanr(predicted, truth)[0])
    assert min(rhos) > 0.0 and float(np.mean(rhos)) > 0.4, rhos


@pytest.mark.slow
def test_the_evidence_test_tells_a_preference_from_coin_flips(enq_segments) -> None:
    """Oracle labels pass the default gate (p <= 0.2) in most draws, random labels rarely."""
    gate = 0.2
    oracle = [train_reward_model(_draw(enq_segments, "oracle", s)[0],
                                 RewardTrainConfig(seed=s, permutations=100))[0]
              .meta["evidence"]["p_value"] for s in range(6)]
    coin = [train_reward_model(_draw(enq_segments, "random", s)[0],
                               RewardTrainConfig(seed=s, permutations=100))[0]
            .meta["evidence"]["p_value"] for s in range(6)]
    assert sum(p <= gate for p in oracle) >= 4, oracle
    assert sum(p <= gate for p in coin) <= 1, coin


def test_a_feature_model_saves_and_scores_identically(tmp_path: Path, enq_segments) -> None:
    train, held_out = _draw(enq_segments, "oracle", 0)
    model, _ = train_reward_model(train, RewardTrainConfig(permutations=20, ensemble=2))
    model.save(tmp_path / "rm", "card")
    loaded = RewardModel.load(tmp_path / "rm")
    assert np.array_equal(model.score(held_out[0]), loaded.score(held_out[0]))
    assert loaded.meta["evidence"]["permutations"] == 20
    assert loaded.uncertainty(held_out[0].observations[:-1], held_out[0].actions).max() > 0


def test_the_default_evidence_test_keeps_the_all_feature_reward(enq_segments) -> None:
    """single_features = "test" (the default) changes the labels' p-value, never the reward:
    the same weights as "off"; "select" may put the reward on one feature."""
    train, held_out = _draw(enq_segments, "personal-space", 0)
    models = {mode: train_reward_model(train, RewardTrainConfig(permutations=20,
                                                                single_features=mode))[0]
              for mode in ("off", "test", "select")}
    assert RewardTrainConfig().single_features == "test"
    off, test = (models[m].score(held_out[0]) for m in ("off", "test"))
    assert np.array_equal(off, test)
    assert "column" not in models["test"].meta["evidence"]
    column = models["select"].meta["evidence"].get("column")
    weights = models["select"].nets[0].linear.weight.detach().numpy()[0]
    assert column is not None and np.flatnonzero(weights).tolist() == [column]


def test_obstacle_probes_change_the_evidence_never_the_reward(enq_segments) -> None:
    """probe_radii: the obstacle intrusion at a smaller radius enters the evidence test alone;
    the reward's weights and scores stay those without it; the card records the radii."""
    train, held_out = _draw(enq_segments, "obstacle-clearance", 0)
    plain, probed = (train_reward_model(train, RewardTrainConfig(permutations=20, probe_radii=r))[0]
                     for r in ((), (0.5, 0.35)))
    assert np.array_equal(plain.score(held_out[0]), probed.score(held_out[0]))
    assert probed.meta["evidence"]["probe_radii"] == [0.5, 0.35]
    assert "probe_radii" not in plain.meta["evidence"]
    assert probed.meta["evidence"]["p_value"] != plain.meta["evidence"]["p_value"]
    with pytest.raises(InvalidInputError, match="probe_radii"):
        RewardTrainConfig(probe_radii=(0.0,))
    assert RewardTrainConfig().probe_radii == (0.5,)  # the default since 2026-12-24


def test_the_path_model_is_applied_as_the_detour_slowing_down_cannot_dodge(enq_segments
                                                                             ) -> None:
    """path_model = "detour", the default: shorter-path labels put the reward on the path's
    measure alone in most draws, applied as the detour v (1 - cos b_g): no charge for heading
    straight for the goal at any speed, where the model on speed alone charges slow driving
    less. The fitted weight is the same either way; "off" keeps the all-feature reward."""
    chosen = 0
    for seed in range(4):
        train, _ = _draw(enq_segments, "shorter-path", seed)
        model, speed, off = (train_reward_model(train, RewardTrainConfig(
            seed=seed, permutations=0, path_model=m))[0] for m in ("detour", "speed", "off"))
        assert model.meta["evidence"]["path_model"] == "detour"
        assert off.meta["evidence"].get("column") is None and "path_model" not in off.meta["evidence"]
        if model.meta["evidence"].get("column") != PATH_COLUMN:
            continue
        chosen += 1
        w_detour, w_speed = (m.nets[0].linear.weight.detach()[0] / m.nets[0].feature_scale
                             for m in (model, speed))
        assert float(w_speed[PATH_COLUMN]) < 0
        assert float(w_detour[PATH_COLUMN]) == pytest.approx(float(w_speed[PATH_COLUMN]))
        assert float(w_detour[PROGRESS_COLUMN]) == pytest.approx(-float(w_speed[PATH_COLUMN]))
        obs = torch.as_tensor(np.array(train[0][0].observations[:1])).repeat(5, 1)
        obs[:, OBS_GOAL_BEARING] = 0.0  # heading for the goal
        actions = torch.stack([torch.linspace(-1.0, 1.0, 5), torch.zeros(5)], dim=1)
        with torch.no_grad():
            assert float(model.nets[0](obs, actions).abs().max()) < 1e-5  # any speed: no charge
            assert bool((speed.nets[0](obs, actions).diff() < 0).all())  # slower: charged less
            obs[:, OBS_GOAL_BEARING] = 0.5  # the goal 90 degrees to the left
            assert bool((model.nets[0](obs, actions).diff() < 0).all())
    assert chosen >= 3, chosen
    with pytest.raises(InvalidInputError, match="path_model"):
        RewardTrainConfig(path_model="length")


def test_win_rate_on_hand_made_pairs(enq_segments) -> None:
    """Scene i against scene i; only scenes both finish count; equal is one half; the same
    trajectory is equal whatever the judge says; a skip does not count."""
    finished = [t for pair in enq_segments for t in pair if t.outcome == "success"][:4]
    unfinished = slice_trajectory(finished[3], 0, 5)
    shorter = make_teacher("shorter-path")
    candidate = [finished[0], finished[1], finished[2], unfinished]
    reference = [finished[1], finished[0], finished[2], finished[3]]
    w = win_rate(shorter, candidate, reference)
    assert finished[0].path_length != finished[1].path_length
    # Scenes 0 and 1 are the same comparison mirrored: one win, one loss; scene 2 is equal.
    assert (w.scenes, w.wins, w.losses, w.equal) == (3, 1, 1, 1)
    assert w.rate == pytest.approx(0.5)
    skip = win_rate(lambda a, b, rng: None, candidate, reference)
    assert skip.skipped == 2 and skip.equal == 1 and skip.rate == 0.5
    assert predicted_win_probability(lambda t: 0.0, candidate, reference) == 0.5
    with pytest.raises(ValueError, match="same scenes"):
        win_rate(shorter, candidate, reference[:2])


def test_success_loss_counts_paired_scenes(enq_segments) -> None:
    """Only the scenes where one of the two fails count; the bound is above the observed loss
    and shrinks with agreement; identical outcomes give a loss of 0 bounded by 0."""
    import dataclasses

    from enquery.evaluate.metrics import success_loss

    ok = [t for pair in enq_segments for t in pair if t.outcome == "success"][:40]
    bad = [dataclasses.replace(t, outcome="collision") for t in ok]
    same = success_loss(ok, ok)
    assert (same.loss, same.upper_bound, same.lost, same.gained) == (0.0, 0.0, 0, 0)
    candidate = bad[:4] + ok[4:39] + bad[39:]  # loses scenes 0-3 and 39
    reference = ok[:39] + bad[39:]  # fails scene 39 itself
    loss = success_loss(candidate, reference, confidence=0.9)
    assert (loss.lost, loss.gained, loss.scenes) == (4, 0, 40)
    assert loss.loss == pytest.approx(0.1) and loss.upper_bound > 0.1
    assert success_loss(candidate, reference, 0.95).upper_bound > loss.upper_bound
    with pytest.raises(InvalidInputError, match="same scenes"):
        success_loss(candidate, reference[:3])


def _tiny_align(tmp_path: Path, model: RewardModel, cfg_changes: dict) -> tuple[object, Path]:
    from enquery.align.trainer import AlignConfig
    from enquery.evaluate.config import EvaluateConfig
    from enquery.jobs.align import align_with_models

    # The epoch rule's mechanics at a test's scale: offline, whole epochs only.
    cfg = AlignConfig(**{"epochs": 1, "updates_per_epoch": 5, "val_episodes": 3,
                         "online_steps": 0, "blends": (), **cfg_changes})
    out = tmp_path / "aligned"
    result = align_with_models(paths.RAW_POLICY, paths.RAW_BUFFER_DATASET,
                               [("EnQ", model, "test")], [out], cfg,
                               EvaluateConfig(episodes=3),
                               progress=False, judges={"oracle": make_teacher("oracle")})[0]
    return result, out


def _same_weights(a: Path, b: Path) -> bool:
    from safetensors.torch import load_file

    wa, wb = load_file(a / "model.safetensors"), load_file(b / "model.safetensors")
    return wa.keys() == wb.keys() and all(bool((wa[k] == wb[k]).all()) for k in wa)


def test_no_safe_epoch_ships_raw_and_says_so(tmp_path: Path, enq_segments, monkeypatch,
                                             capsys) -> None:
    """RAW's validation SR made unreachable: no epoch is within the margin, so the job ships
    RAW's weights, warns on the terminal, and the card and result say why."""
    import dataclasses

    import enquery.align.trainer as trainer

    real = trainer.evaluate_policy

    def unreachable(*args, **kwargs):
        result, trajectories = real(*args, **kwargs)
        return dataclasses.replace(result, success_rate=2.0), trajectories

    monkeypatch.setattr(trainer, "evaluate_policy", unreachable)
    model, _ = train_reward_model(_draw(enq_segments, "oracle", 0)[0],
                                  RewardTrainConfig(permutations=0))
    result, out = _tiny_align(tmp_path, model, {"evidence_gate": None})
    assert result.best_epoch == 0 and "no epoch kept the validation SR" in result.shipped_raw
    assert _same_weights(out, paths.RAW_POLICY)
    assert "RAW shipped" in (out / "README.md").read_text()
    assert "RAW's weights shipped" in capsys.readouterr().err
    assert result.win_rates["oracle"]["rate"] == 0.5  # RAW against RAW: every scene equal


def test_confirmation_on_fresh_scenes_ships_raw_when_the_choice_fails_it(
        tmp_path: Path, enq_segments, monkeypatch, capsys) -> None:
    """An epoch that keeps the floor on the validation scenes is validated again on fresh
    scenes (confirm_seed); it passes with the real rollouts, and when its rollouts on the fresh
    scenes only are made to fail, RAW ships, and the result, card and terminal say why."""
    import dataclasses

    import enquery.align.confirm as confirm_module

    model, _ = train_reward_model(_draw(enq_segments, "oracle", 0)[0],
                                  RewardTrainConfig(permutations=0))
    # The improvement check is off: the tiny alignment is for the confirmation step alone.
    confirm = {"evidence_gate": None, "improvement_level": None, "confirm_episodes": 3,
               "confirm_seed": 1_234}
    passed, out = _tiny_align(tmp_path / "pass", model, confirm)
    assert passed.best_epoch == 1 and passed.shipped_raw is None
    card = (out / "README.md").read_text()
    assert "Confirmation on 3 fresh scenes of seed 1234" in card and "it kept the floor" in card
    meta = json.loads((out / "config.json").read_text())["meta"]
    assert meta["confirmation"]["passed"] is True and meta["confirmation"]["episodes"] == 3

    real = confirm_module.evaluate_stacked

    def failing_on_fresh_scenes(act, members, config, seed, *args, **kwargs):
        out = real(act, members, config, seed, *args, **kwargs)
        if seed != 1_234:
            return out
        return [(result, [dataclasses.replace(t, outcome="collision") for t in trajectories])
                for result, trajectories in out]

    monkeypatch.setattr(confirm_module, "evaluate_stacked", failing_on_fresh_scenes)
    failed, out = _tiny_align(tmp_path / "fail", model, confirm)
    assert failed.best_epoch == 0 and "fresh scenes of seed 1234" in failed.shipped_raw
    assert _same_weights(out, paths.RAW_POLICY)
    card = (out / "README.md").read_text()
    assert "RAW shipped" in card and "did **not** keep the floor" in card
    assert "RAW's weights shipped" in capsys.readouterr().err
    with pytest.raises(InvalidInputError, match="confirm_seed"):
        AlignConfig(confirm_episodes=3, confirm_seed=1_000)


def test_a_failed_confirmation_falls_back_to_the_next_eligible_epoch(
        tmp_path: Path, enq_segments, monkeypatch) -> None:
    """With confirm_fallbacks, a choice that fails on the fresh scenes is followed by the run's
    next most aligned eligible epoch on the same scenes; it ships when it passes, and the
    record and card keep both tries."""
    import dataclasses

    import enquery.align.confirm as confirm_module

    model, _ = train_reward_model(_draw(enq_segments, "oracle", 0)[0],
                                  RewardTrainConfig(permutations=0))
    real = confirm_module.evaluate_stacked
    fresh_calls: list[int] = []

    def first_fresh_round_fails(act, members, config, seed, *args, **kwargs):
        out = real(act, members, config, seed, *args, **kwargs)
        if seed != 1_234:
            return out
        fresh_calls.append(seed)
        if len(fresh_calls) > 1:
            return out
        return [(result, [dataclasses.replace(t, outcome="collision") for t in trajectories])
                for result, trajectories in out]

    monkeypatch.setattr(confirm_module, "evaluate_stacked", first_fresh_round_fails)
    confirm = {"evidence_gate": None, "improvement_level": None, "confirm_episodes": 3,
               "confirm_seed": 1_234, "confirm_fallbacks": 1, "epochs": 2}
    result, out = _tiny_align(tmp_path, model, confirm)
    meta = json.loads((out / "config.json").read_text())["meta"]
    record = meta["confirmation"]
    assert len(fresh_calls) == 2 and record["passed"] is True
    assert [r["passed"] for r in record["earlier"]] == [False]
    first, second = record["earlier"][0]["epoch"], record["epoch"]
    assert {first, second} == {1, 2} and result.best_epoch == second
    assert result.shipped_raw is None
    assert f"Epoch {first} was tried there first" in (out / "README.md").read_text()
    with pytest.raises(InvalidInputError, match="confirm_fallbacks"):
        AlignConfig(confirm_fallbacks=-1)


def test_lambda_choices_align_a_run_per_lambda_and_ship_one(tmp_path: Path, enq_segments) -> None:
    model, _ = train_reward_model(_draw(enq_segments, "oracle", 0)[0],
                                  RewardTrainConfig(permutations=0))
    result, out = _tiny_align(tmp_path, model, {"evidence_gate": None, "lam_choices": (0.5,)})
    assert result.lam in (0.25, 0.5) and result.best_epoch in (0, 1)
    meta = json.loads((out / "config.json").read_text())["meta"]
    assert meta["lam_used"] == result.lam
    card = (out / "README.md").read_text()
    assert f"r* = {result.lam:g} *" in card and "lambda chosen per reward model among [0.25, 0.5]" in card


def test_labels_without_evidence_ship_raw_without_aligning(tmp_path: Path, enq_segments) -> None:
    model, _ = train_reward_model(_draw(enq_segments, "random", 3)[0],
                                  RewardTrainConfig(permutations=50))
    p = model.meta["evidence"]["p_value"]
    result, out = _tiny_align(tmp_path, model, {"evidence_gate": min(0.2, p / 2)})
    assert result.best_epoch == 0 and result.history == [] and "no preference" in result.shipped_raw
    assert _same_weights(out, paths.RAW_POLICY)


def test_evaluate_command_judges_against_raw(tmp_path: Path) -> None:
    import json

    from typer.testing import CliRunner

    from enquery.cli import app

    out = tmp_path / "eval.json"
    result = CliRunner().invoke(app, [
        "evaluate", str(paths.RAW_POLICY), "--evaluation.episodes", "3", "--evaluation.lidar", "planar",
        "--teacher", "oracle", "--reward-model", str(paths.CARDS / "reward_enq_oracle"),
        "--json", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    # pi_raw against itself: every finished scene is equal, P = 1/2.
    assert report["win_rates"]["oracle"]["rate"] == 0.5 and report["predicted_win"] == 0.5
    bad = CliRunner().invoke(app, ["evaluate", str(paths.RAW_POLICY), "--evaluation.episodes", "2",
                                   "--teacher", "nobody"])
    assert bad.exit_code == 2 and "unknown teacher 'nobody'" in bad.output


def test_the_improvement_check_ships_raw_when_the_reward_is_unsure(tmp_path: Path,
                                                                   enq_segments) -> None:
    """The epoch's P[better than RAW] under the reward's posterior is recorded and shown; a
    posterior made uninformative (a huge covariance) puts it near 0.5, under the 0.9 asked,
    so RAW ships and the result and card say why."""
    from enquery.reward.improvement import WEIGHT_COVARIANCE

    model, _ = train_reward_model(_draw(enq_segments, "oracle", 0)[0],
                                  RewardTrainConfig(permutations=0))
    check = {"evidence_gate": None, "improvement_level": 0.9}
    sure, out = _tiny_align(tmp_path / "sure", model, check)
    p = sure.history[0]["improvement"]
    assert p is not None and 0.0 <= p <= 1.0
    assert sure.best_epoch == (1 if p >= 0.9 else 0)
    off, _ = _tiny_align(tmp_path / "off", model,
                         {"evidence_gate": None, "improvement_level": None})
    assert off.history[0]["improvement"] == p and off.best_epoch == 1  # recorded, not a rule
    card = (out / "README.md").read_text()
    assert "P[better than RAW]" in card and f"| {p:.2f} |" in card
    cov = np.asarray(model.meta[WEIGHT_COVARIANCE])
    vague = RewardModel(model.nets, model.mean, model.std,
                        {**model.meta, WEIGHT_COVARIANCE: (cov * 1e8).tolist()})
    unsure, out = _tiny_align(tmp_path / "unsure", vague, check)
    assert abs(unsure.history[0]["improvement"] - 0.5) < 0.05
    assert unsure.best_epoch == 0 and "under the reward model's posterior" in unsure.shipped_raw
    assert _same_weights(out, paths.RAW_POLICY)
    assert "RAW shipped" in (out / "README.md").read_text()
    with pytest.raises(InvalidInputError, match="improvement_level"):
        AlignConfig(improvement_level=0.3)
