import csv
import dataclasses
import json

import numpy as np
import pytest

from enquery.agents.ensemble.ensemble_td3 import bf16_is_fast
from enquery.agents.policy_io import build_model, load_policy
from enquery.agents.td3 import TD3Config
from enquery.configs.jobs import SB3_REFERENCE
from enquery.datasets.replay_buffer import (
    FIELDS,
    DatasetError,
    Transitions,
    read_replay_buffer,
    write_replay_buffer,
)
from enquery.envs import EnvConfig, RewardConfig
from enquery.jobs.train_raw import TrainRawConfig, train_raw

SHAPED = dataclasses.replace(EnvConfig(), rewards=RewardConfig(progress_shaping=1.0))
# SB3's TD3.learn (the reference trainer), at a test's own steps
SB3_TRAINER = {k: v for k, v in SB3_REFERENCE.items() if k != "steps"}


def test_train_raw_runs_resumes_and_writes_artefacts(tmp_path):
    cfg = TrainRawConfig(steps=192, eval_every=96, eval_episodes=3)
    td3 = TD3Config(buffer_size=1000, learning_starts=64, batch_size=32, train_freq=32)
    out = tmp_path / "run"
    train_raw(out, cfg, SHAPED, td3, command="test")
    train_raw(out, dataclasses.replace(cfg, steps=288), SHAPED, td3, resume=True, command="test")
    with (out / "learning_curve.csv").open() as f:
        steps = [int(r["steps"]) for r in csv.DictReader(f)]
    assert steps == [96, 192, 288]
    policy = load_policy(out / "policy")
    assert policy.meta["run"]["best_step"] in steps
    assert (out / "policy" / "learning_curve.png").stat().st_size > 1000
    buf = read_replay_buffer(out / "replay_buffer.parquet")
    env_config = buf.env_config
    assert env_config == SHAPED.to_dict()
    assert buf.obs_dim == SHAPED.obs_dim
    assert len(buf) >= 280  # at most the checkpointing step's transition is lost
    with pytest.raises(ValueError, match="other settings"):
        train_raw(out, dataclasses.replace(cfg, seed=5), SHAPED, td3, resume=True)


def test_replay_buffer_round_trip_and_bad_file(tmp_path):
    rng = np.random.default_rng(0)
    arrays = {
        "observation": rng.random((20, 34), dtype=np.float32),
        "action": rng.uniform(-1, 1, (20, 2)).astype(np.float32),
        "reward": rng.random(20).astype(np.float32),
        "next_observation": rng.random((20, 34), dtype=np.float32),
        "done": rng.random(20) < 0.1,
        "timeout": np.zeros(20, dtype=bool),
    }
    path = write_replay_buffer(tmp_path / "buf.parquet", Transitions(**arrays, env_config={"a": 1}))
    back = read_replay_buffer(path)
    assert back.env_config == {"a": 1}
    for k, v in arrays.items():
        assert np.array_equal(getattr(back, k), v), k
    with pytest.raises(ValueError, match="NaN"):
        Transitions(**{**arrays, "reward": np.full(20, np.nan, np.float32)})
    with pytest.raises(ValueError, match="19 rows"):
        Transitions(**{**arrays, "done": arrays["done"][:19]})
    from datasets import Dataset

    ds = Dataset.from_parquet(str(path))
    assert ds.num_rows == 20 and np.allclose(ds[3]["observation"], arrays["observation"][3])
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(DatasetError, match=r"buf\.parquet: not a readable parquet"):
        read_replay_buffer(path)


def test_build_model_has_the_papers_network():
    model = build_model(SHAPED, TD3Config(buffer_size=10))
    actor = model.policy.actor
    extractor = actor.features_extractor
    assert extractor.features_dim == 128
    linear = [m for m in actor.mu if hasattr(m, "out_features")]
    assert [m.out_features for m in linear] == [400, 300, 2]
    q = model.policy.critic.q_networks[0]
    assert [m.out_features for m in q if hasattr(m, "out_features")] == [400, 300, 1]
    assert q[0].in_features == 128 + 2
    assert model.gamma == 0.98
    assert json.loads(json.dumps(TD3Config().to_dict()))["buffer_size"] == 1_000_000


def trivial_env(config, seed):
    """A SocialNavEnv that resets to a trivial scene: the goal 0.58 m ahead (0.18 m beyond the
    tolerance), heading jitter 0.2 rad, no obstacle, the human 4 m away, 3 steps to get there.
    Full speed reaches it in 2 steps; the untrained policy (v about 0.25 m/s) never does."""
    import gymnasium as gym

    from enquery.envs import Scene
    from enquery.envs.social_nav import SocialNavEnv

    rng = np.random.default_rng(seed)

    class TrivialScenes(gym.Wrapper):
        def reset(self, *, seed=None, options=None):
            scene = Scene(start=(0.0, 0.0, float(rng.uniform(-0.2, 0.2))), goal=(0.58, 0.0),
                          human=(1.0, 4.0), obstacles=())
            return self.env.reset(seed=seed, options={"scene": scene})

    return TrivialScenes(SocialNavEnv(config))


def trivial_task():
    """The trivial-scene learning task: its env config (3 steps, progress shaping), 16 fixed
    evaluation scenes and a TD3 config that learns it in a few hundred steps."""
    from enquery.envs import Scene

    config = dataclasses.replace(SHAPED, max_steps=3, rewards=RewardConfig(
        progress_shaping=1.0, shaping_gamma=1.0))
    scenes = [Scene(start=(0.0, 0.0, float(h)), goal=(0.58, 0.0), human=(1.0, 4.0), obstacles=())
              for h in np.linspace(-0.2, 0.2, 16)]
    td3 = TD3Config(learning_starts=100, train_freq=8, batch_size=64, buffer_size=10_000,
                    exploration_noise=0.3, actor_learning_rate=1e-5)
    return config, scenes, td3


@pytest.mark.slow
def test_policy_trained_a_few_hundred_steps_on_a_trivial_scene_improves():
    """Five seeds, 600 steps each: the success rate on 16 fixed trivial scenes rises from 0 to
    (nearly) 1 in at least four. Without learning it stays 0, so this is no luck."""
    from enquery.agents.policy_io import actor_fn
    from enquery.agents.td3 import make_td3
    from enquery.rollouts.rollout import rollout

    config, scenes, td3 = trivial_task()

    def success(model):
        return np.mean([t.outcome == "success" for t in rollout(actor_fn(model), scenes, config)])

    before, after = [], []
    for seed in range(5):
        model = make_td3(trivial_env(config, seed), td3, seed)
        before.append(success(model))
        model.learn(600)
        assert model.actor.optimizer.param_groups[0]["lr"] == 1e-5  # kept through SB3's train()
        after.append(success(model))
    print(f"success before {before}, after 600 steps {after}")
    assert max(before) <= 0.1, before
    assert sum(a >= 0.9 for a in after) >= 4, after


def _weights(folder):
    from safetensors.torch import load_file

    return {k: v.numpy().tobytes() for k, v in sorted(load_file(str(folder)).items())}


EXACT_TD3 = TD3Config(buffer_size=2000, learning_starts=64, batch_size=32, train_freq=32)
# One torch thread: the job's default (every core) would give each xdist worker two threads on
# two cores, and these runs took 177 s in CI against 23 s alone.
EXACT_CFG = TrainRawConfig(**SB3_TRAINER, steps=384, eval_every=96, eval_episodes=2, threads=1)


@pytest.mark.slow
def test_resumed_training_equals_an_uninterrupted_run(tmp_path):
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    train_raw(whole, EXACT_CFG, SHAPED, EXACT_TD3)
    train_raw(parts, dataclasses.replace(EXACT_CFG, steps=160), SHAPED, EXACT_TD3)
    train_raw(parts, EXACT_CFG, SHAPED, EXACT_TD3, resume=True)
    assert _weights(parts / "state" / "policy.safetensors") == \
        _weights(whole / "state" / "policy.safetensors")
    a = read_replay_buffer(whole / "replay_buffer.parquet")
    b = read_replay_buffer(parts / "replay_buffer.parquet")
    assert all(np.array_equal(getattr(a, k), getattr(b, k)) for k in FIELDS) and len(a) == 384
    with pytest.raises(ValueError, match=r"beyond --raw\.steps 100"):
        train_raw(parts, dataclasses.replace(EXACT_CFG, steps=100), SHAPED, EXACT_TD3, resume=True)


@pytest.mark.slow
def test_killed_and_resumed_training_equals_an_uninterrupted_run(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    whole, killed = tmp_path / "whole", tmp_path / "killed"
    train_raw(whole, EXACT_CFG, SHAPED, EXACT_TD3)
    script = (
        "import dataclasses\n"
        "from pathlib import Path\n"
        "from enquery.agents.td3 import TD3Config\n"
        "from enquery.envs import EnvConfig, RewardConfig\n"
        "from enquery.jobs.train_raw import TrainRawConfig, train_raw\n"
        "env = dataclasses.replace(EnvConfig(), rewards=RewardConfig(progress_shaping=1.0))\n"
        f"train_raw(Path({str(killed)!r}), {EXACT_CFG!r}, env, {EXACT_TD3!r})\n")
    proc = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.time() + 120
    while not (killed / "state" / "progress.json").is_file() and time.time() < deadline:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)  # after the first saved state, somewhere in the second chunk
    proc.wait()
    progress = json.loads((killed / "state" / "progress.json").read_text())
    assert progress["num_timesteps"] < EXACT_CFG.steps  # killed before the end
    train_raw(killed, EXACT_CFG, SHAPED, EXACT_TD3, resume=True)
    assert _weights(killed / "state" / "policy.safetensors") == \
        _weights(whole / "state" / "policy.safetensors")
    with (killed / "learning_curve.csv").open() as f:
        assert [int(r["steps"]) for r in csv.DictReader(f)] == [96, 192, 288, 384]


# The bf16 learning run takes ~4 min where the CPU emulates bf16 products (AVX2 only, ~40x
# slower than fp32), a third of CI. There ``precision="auto"`` never picks bf16, and the bf16
# path's arithmetic is checked bit for bit against PyTorch's by tests/test_ensemble.py; the
# learning A/B runs wherever bf16 is native, the only CPUs the path is used on.
_BF16_NATIVE = pytest.mark.skipif(not bf16_is_fast(), reason="bf16 is emulated on this CPU")


@pytest.mark.slow
@pytest.mark.parametrize("precision,optimizer", [
    ("fp32", "adam"), pytest.param("bf16", "fused-adam", marks=_BF16_NATIVE)])
def test_batched_update_path_learns_the_trivial_scene(precision, optimizer):
    """The same trivial-scene test for :class:`EnsembleTD3` (kappa 0: five independent TD3
    learners stacked, from the five seeds' fresh networks), once in fp32 with SB3's Adam and
    once on the fast path (bf16 products, fused Adam). Both must learn as SB3 does above: the
    A/B of learning quality on the trivial scene (issue 16)."""
    import torch

    from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3
    from enquery.agents.ensemble.gmdr import GMDRConfig
    from enquery.agents.ensemble.selection import member_policy
    from enquery.agents.ensemble.train import MemberBuffers
    from enquery.agents.td3 import make_td3
    from enquery.rollouts.rollout import rollout

    config, scenes, td3 = trivial_task()
    members, steps = 5, 600
    envs = [trivial_env(config, seed) for seed in range(members)]
    torch.manual_seed(0)
    ens = EnsembleTD3(members, config.obs_dim, config.polar_dim, td3, GMDRConfig(kappa=0.0),
                      config.distance_scale, precision=precision, optimizer=optimizer)
    ens.load_members([make_td3(env, td3, seed).policy.state_dict()
                      for seed, env in enumerate(envs)])

    def success():
        return [float(np.mean([t.outcome == "success"
                               for t in rollout(member_policy(ens, i), scenes, config)]))
                for i in range(members)]

    before = success()
    empty = Transitions(observation=np.zeros((0, config.obs_dim), np.float32),
                        next_observation=np.zeros((0, config.obs_dim), np.float32),
                        action=np.zeros((0, 2), np.float32), reward=np.zeros(0, np.float32),
                        done=np.zeros(0, bool), timeout=np.zeros(0, bool))
    buffers = MemberBuffers(members, empty, steps)
    rng = np.random.default_rng(0)
    obs = np.stack([env.reset(seed=i)[0] for i, env in enumerate(envs)])
    for step in range(1, steps + 1):
        if step <= td3.learning_starts:  # uniform random actions first, as SB3 does
            actions = rng.uniform(-1, 1, (members, 2))
        else:
            actions = ens.act(torch.from_numpy(obs)[:, None, :])[:, 0].numpy()
            actions = np.clip(actions + rng.normal(0, td3.exploration_noise, actions.shape), -1, 1)
        next_obs, stored, rewards = np.empty_like(obs), np.empty_like(obs), np.zeros(members)
        terminal = np.zeros(members, np.float32)
        for i, env in enumerate(envs):
            o, rewards[i], term, trunc, _ = env.step(actions[i])
            stored[i], terminal[i] = o, float(term)
            next_obs[i] = env.reset()[0] if term or trunc else o
        buffers.add(obs, actions.astype(np.float32), rewards.astype(np.float32), stored, terminal)
        obs = next_obs
        if step > td3.learning_starts and step % td3.train_freq == 0:
            for _ in range(td3.train_freq):
                ens.update(buffers.sample(rng, td3.batch_size))
    after = success()
    print(f"{precision}/{optimizer}: success before {before}, after {steps} steps {after}")
    assert max(before) <= 0.1, before
    assert sum(a >= 0.9 for a in after) >= 4, after
