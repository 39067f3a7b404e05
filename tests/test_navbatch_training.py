"""pi_raw's fast trainer: many robots collecting in one NavBatch, the project's TD3 update."""

import csv
import dataclasses
import json

import numpy as np
import pytest
import torch

from enquery.agents.navbatch_td3 import NavBatchTD3
from enquery.agents.policy_io import load_policy
from enquery.agents.td3 import TD3Config
from enquery.configs.jobs import SB3_REFERENCE
from enquery.datasets.replay_buffer import FIELDS, read_replay_buffer
from enquery.envs import EnvConfig, RewardConfig
from enquery.envs.batch import NavBatch
from enquery.envs.scene import sample_scenes
from enquery.errors import InvalidInputError
from enquery.jobs.train_raw import TrainRawConfig, train_raw

SHAPED = dataclasses.replace(EnvConfig(), rewards=RewardConfig(progress_shaping=1.0))
SHORT = dataclasses.replace(SHAPED, max_steps=20)  # episodes end (and restart) within the tests
SB3_TRAINER = {k: v for k, v in SB3_REFERENCE.items() if k != "steps"}  # SB3's TD3.learn
SMALL_TD3 = TD3Config(buffer_size=2000, learning_starts=64, batch_size=32, train_freq=32)


@pytest.mark.parametrize("lidar", ["planar", "pybullet"])
def test_reset_rows_starts_new_episodes_and_leaves_the_others_alone(lidar):
    scenes = sample_scenes(3, 5, SHAPED)
    moving, untouched = NavBatch(SHAPED, lidar=lidar), NavBatch(SHAPED, lidar=lidar)
    moving.reset(scenes[:3])
    untouched.reset(scenes[:3])
    actions = np.array([[0.5, 0.2], [1.0, -0.3], [0.0, 0.9]])
    for _ in range(4):
        moving.step(actions)
        untouched.step(actions)
    obs = moving.reset_rows(np.array([2, 0]), [scenes[3], scenes[4]])
    fresh = NavBatch(SHAPED, lidar=lidar)
    fresh_obs = fresh.reset([scenes[4], scenes[3]])
    assert np.array_equal(obs[[0, 2]], fresh_obs)
    assert np.array_equal(obs[1], untouched.obs[1])
    assert moving.steps.tolist() == [0, 4, 0] and moving.scenes[0] == scenes[4]
    assert np.array_equal(moving.path[1], untouched.path[1])
    # The restarted robots now step as a fresh batch on their scenes does.
    a = np.array([[0.7, 0.1], [0.2, 0.2], [0.3, -0.5]])
    step_obs, reward, *_ = moving.step(a)
    fresh_step, fresh_reward, *_ = fresh.step(a[[0, 2]])
    assert np.array_equal(step_obs[[0, 2]], fresh_step) and np.array_equal(reward[[0, 2]], fresh_reward)
    with pytest.raises(InvalidInputError, match="one scene per row"):
        moving.reset_rows(np.array([5]), [scenes[0]])
    for nav in (moving, untouched, fresh):
        nav.close()


def _learner(robots=8, seed=0, total=384):
    return NavBatchTD3(SHORT, SMALL_TD3, seed, total, robots=robots)


def test_one_gradient_step_per_transition_after_learning_starts():
    learner = _learner()
    learner.learn(384)
    # Chunks of 32 transitions; updates once more than learning_starts (64) are stored, as SB3.
    assert learner.num_timesteps == 384 and learner.ens.n_updates == 384 - 64
    assert learner.buffer.size == 384
    assert sum(learner.episodes[k] for k in ("success", "collision", "timeout")) >= 8
    with pytest.raises(InvalidInputError, match="multiple of the 8 robots"):
        learner.learn(20)
    learner.close()


def test_saved_and_restored_training_equals_an_uninterrupted_run(tmp_path):
    whole = _learner()
    whole.learn(384)
    first = _learner()
    first.learn(160)
    first.save_state(tmp_path / "state", {"run": {"note": "kept"}})
    first.learn(8)  # the state on disk is what counts, not what happened after it
    second = _learner()
    assert second.load_state(tmp_path / "state")["run"] == {"note": "kept"}
    second.learn(384 - 160)
    for key, value in whole.state_dict().items():
        assert torch.equal(value, second.state_dict()[key]), key
    assert whole.episodes == second.episodes
    for f in ("observation", "action", "reward", "next_observation", "terminal", "timeout"):
        assert np.array_equal(getattr(whole.buffer, f), getattr(second.buffer, f)), f
    other = _learner(robots=4)
    with pytest.raises(ValueError, match="4 robots"):
        other.load_state(tmp_path / "state")
    for learner in (whole, first, second, other):
        learner.close()


def test_fewer_updates_per_step_carry_their_fractions():
    learner = NavBatchTD3(SHORT, SMALL_TD3, 0, 384, robots=8, updates_per_step=0.3)
    learner.learn(384)
    # 320 transitions past learning_starts at 0.3 updates each: 96, the fractions carried over
    # from chunk to chunk instead of rounded away (32 * 0.3 = 9.6 per chunk).
    assert learner.ens.n_updates == 96 and 0 <= learner.update_credit < 1
    learner.close()


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_resume_is_exact_in_either_precision_at_a_fractional_update_rate(tmp_path, precision):
    def make():
        return NavBatchTD3(SHORT, SMALL_TD3, 0, 384, robots=8, updates_per_step=0.3,
                           precision=precision)

    whole = make()  # each learner seeds torch's global generator: made one after the other
    whole.learn(384)
    first = make()
    first.learn(168)
    first.save_state(tmp_path / "state", {"run": {}})
    second = make()
    second.load_state(tmp_path / "state")
    second.learn(384 - 168)
    for key, value in whole.state_dict().items():
        assert torch.equal(value, second.state_dict()[key]), key
    other = NavBatchTD3(SHORT, SMALL_TD3, 0, 384, robots=8,
                        precision="fp32" if precision == "bf16" else "bf16")
    with pytest.raises(ValueError, match="another precision"):
        other.load_state(tmp_path / "state")
    for learner in (whole, first, second, other):
        learner.close()


def test_train_raw_stops_at_the_first_evaluation_its_rule_accepts(tmp_path):
    cfg = TrainRawConfig(steps=384, eval_every=96, eval_episodes=2, trainer="navbatch", robots=8,
                         threads=1, stop_at_success=0.0)
    seen = []

    def rule(steps, result, policy):  # accepts the second evaluation it is shown
        seen.append((steps, result.success_rate, policy(np.zeros((1, SHAPED.obs_dim))).shape))
        return len(seen) == 2

    policy = train_raw(tmp_path / "run", cfg, SHAPED, SMALL_TD3, should_stop=rule)
    assert [s for s, *_ in seen] == [96, 192] and seen[0][2] == (1, 2)
    meta = load_policy(policy).meta["run"]
    assert meta["stopped_at"] == 192 and meta["updates"] == 192 - 64
    with (tmp_path / "run" / "learning_curve.csv").open() as f:
        assert [int(r["steps"]) for r in csv.DictReader(f)] == [96, 192]
    assert len(read_replay_buffer(tmp_path / "run" / "replay_buffer.parquet")) == 192
    # A bar no evaluation meets never asks the rule and trains to the end.
    train_raw(tmp_path / "high", dataclasses.replace(cfg, stop_at_success=1.0, steps=192),
              SHAPED, SMALL_TD3, should_stop=lambda *a: pytest.fail("asked"))


def test_a_stop_waits_for_its_second_look_on_fresh_scenes(tmp_path, monkeypatch):
    """With ``stop_confirm_episodes`` a validation evaluation that meets the bar stops the run
    only when the policy meets it again on the confirmation scenes; each look is recorded.
    (The evaluator's success rates are set here so that the bar is met by a tiny run: the
    first confirmation fails, the second passes.)"""
    import enquery.jobs.train_raw as job

    cfg = TrainRawConfig(steps=384, eval_every=96, eval_episodes=2, trainer="navbatch", robots=8,
                         threads=1, stop_at_success=0.95, stop_confirm_episodes=3,
                         stop_confirm_seed=77, actor_learning_rate=3e-4,
                         precision="fp32")  # whose saved optimiser groups name their rates
    real, looks = job.evaluate_policy, []

    def evaluate(policy, env_cfg, seed, episodes, batch=None):
        result, rollouts = real(policy, env_cfg, seed, episodes, batch=batch)
        if seed == cfg.stop_confirm_seed:
            looks.append(episodes)
        sr = 0.5 if seed == cfg.stop_confirm_seed and len(looks) == 1 else 1.0
        return dataclasses.replace(result, success_rate=sr), rollouts

    monkeypatch.setattr(job, "evaluate_policy", evaluate)
    policy = train_raw(tmp_path / "run", cfg, SHAPED, SMALL_TD3)
    meta = load_policy(policy)
    assert looks == [3, 3] and meta.meta["run"]["stopped_at"] == 192
    assert [c["success_rate"] for c in meta.meta["run"]["stop_confirmations"]] == [0.5, 1.0]
    # the run trained its actor at its own rate; the policy keeps the td3 section it was given
    assert meta.td3_config.actor_learning_rate is None and meta.meta["run"][
        "actor_learning_rate"] == 3e-4
    groups = json.loads((tmp_path / "run/state/progress.json").read_text())["optimizer_groups"]
    assert groups["actor"][0]["lr"] == 3e-4 and groups["critic"][0]["lr"] == SMALL_TD3.learning_rate


def test_the_sb3_trainer_stops_too(tmp_path):
    cfg = TrainRawConfig(**SB3_TRAINER, steps=300, eval_every=100, eval_episodes=2, threads=1)
    policy = train_raw(tmp_path / "run", cfg, SHAPED, SMALL_TD3,
                       should_stop=lambda steps, *_: steps == 200)
    meta = load_policy(policy).meta["run"]
    # SB3 updates in chunks of train_freq (32) once past learning_starts: at 96, 128, 160, 192
    assert meta["stopped_at"] == 200 and meta["updates"] == 4 * 32
    # SB3's learn ends its train_freq chunk after the evaluation's step (as every chunk does)
    assert 200 <= len(read_replay_buffer(tmp_path / "run" / "replay_buffer.parquet")) < 200 + 32


@pytest.mark.parametrize("penalty", [0.0, 1.0])
def test_the_saturation_penalty_pulls_a_cornered_actor_back(penalty):
    """An actor pushed deep into tanh's flat tail (pre-activations ~8) gets no gradient from
    the critic and stays there; the hinge penalty brings it back under its threshold."""
    learner = NavBatchTD3(SHORT, SMALL_TD3, 0, 400, robots=8, saturation_penalty=penalty)
    learner.learn(96)
    bias = [p for _, p in learner.ens.actor.mu.named_parameters()][-1]
    with torch.no_grad():
        bias.add_(8.0)
    learner.ens._refresh_copies()
    obs = torch.from_numpy(learner.buffer.observation[:64])[None]
    before = learner.ens.actor.pre_tanh(obs).abs().mean().item()
    for _ in range(100):  # 50 actor steps (policy delay 2)
        learner.ens.update(learner.buffer.sample(learner.rng, 32))
    after = learner.ens.actor.pre_tanh(obs).abs().mean().item()
    assert before > 7
    assert (after < 2.0) if penalty else (after > 7)
    learner.close()


def test_the_buffer_wraps_like_sb3s_and_exports_oldest_first():
    td3 = dataclasses.replace(SMALL_TD3, buffer_size=100)
    learner = NavBatchTD3(SHORT, td3, 0, 1000, robots=8)
    learner.learn(128)
    assert learner.buffer.size == 100 and learner.buffer.pos == 28
    exported = learner.buffer.transitions({})
    # The newest transition is last: the current observations are its next observations'
    # successors, so the last 8 rows are the latest step's robots.
    assert np.array_equal(exported.observation[-8:], learner.buffer.observation[20:28])
    assert len(exported) == 100
    learner.close()


def test_train_raw_with_the_navbatch_trainer_resumes_exactly(tmp_path):
    cfg = TrainRawConfig(steps=384, eval_every=96, eval_episodes=2, trainer="navbatch", robots=8,
                         threads=1)
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    train_raw(whole, cfg, SHAPED, SMALL_TD3, command="test")
    train_raw(parts, dataclasses.replace(cfg, steps=192), SHAPED, SMALL_TD3)
    train_raw(parts, cfg, SHAPED, SMALL_TD3, resume=True)
    a, b = (load_policy(p / "policy") for p in (whole, parts))
    for key, value in a.model.policy.state_dict().items():
        assert torch.equal(value, b.model.policy.state_dict()[key]), key
    with (parts / "learning_curve.csv").open() as f:
        assert [int(r["steps"]) for r in csv.DictReader(f)] == [96, 192, 288, 384]
    ra, rb = (read_replay_buffer(p / "replay_buffer.parquet") for p in (whole, parts))
    assert len(ra) == 384 and all(np.array_equal(getattr(ra, k), getattr(rb, k)) for k in FIELDS)
    card = (whole / "policy" / "README.md").read_text()
    assert "8 robots collected at once in a NavBatch" in card and "1 torch thread" in card
    assert a.meta["run"]["trainer"] == "navbatch" and a.meta["run"]["threads_used"] == 1
    with pytest.raises(ValueError, match="other settings"):
        train_raw(parts, dataclasses.replace(cfg, **SB3_TRAINER), SHAPED, SMALL_TD3, resume=True)


def test_navbatch_trainer_settings_are_validated():
    with pytest.raises(InvalidInputError, match="multiples of robots"):
        TrainRawConfig(steps=1000, robots=64, trainer="navbatch")
    with pytest.raises(InvalidInputError, match="trainer must be one of"):
        TrainRawConfig(trainer="fast")
    TrainRawConfig(**SB3_TRAINER, steps=1000, robots=64)  # the SB3 trainer ignores robots
    with pytest.raises(InvalidInputError, match="navbatch trainer's"):
        TrainRawConfig(**{**SB3_TRAINER, "updates_per_step": 0.5})
    # the default recipe is the navbatch trainer's: asking for SB3 alone says what else to set
    assert TrainRawConfig().trainer == "navbatch"
    with pytest.raises(InvalidInputError, match=r"--raw\.precision fp32 --raw\.saturation-penalty 0"):
        TrainRawConfig(trainer="sb3")
    with pytest.raises(InvalidInputError, match="updates_per_step must be in"):
        TrainRawConfig(trainer="navbatch", updates_per_step=0.0)
    with pytest.raises(InvalidInputError, match="precision must be one of"):
        TrainRawConfig(trainer="navbatch", precision="fp8")


@pytest.mark.slow
def test_navbatch_trainer_learns_the_trivial_scene():
    """The trivial-scene learning test of ``tests/test_training.py`` for the NavBatch trainer:
    five seeds, 600 transitions each from 8 robots; the success rate on 16 fixed scenes rises
    from 0 to (nearly) 1 in at least four."""
    from test_training import trivial_task

    from enquery.envs import Scene
    from enquery.rollouts.rollout import rollout

    config, scenes, td3 = trivial_task()

    def trivial(rng):
        return Scene(start=(0.0, 0.0, float(rng.uniform(-0.2, 0.2))), goal=(0.58, 0.0),
                     human=(1.0, 4.0), obstacles=())

    def success(learner):
        return float(np.mean([t.outcome == "success" for t in rollout(learner.act, scenes, config)]))

    before, after = [], []
    for seed in range(5):
        learner = NavBatchTD3(config, td3, seed, 600, robots=8, scenes=trivial)
        before.append(success(learner))
        learner.learn(600)
        after.append(success(learner))
        learner.close()
    print(f"success before {before}, after 600 transitions {after}")
    assert max(before) <= 0.1, before
    assert sum(a >= 0.9 for a in after) >= 4, after
