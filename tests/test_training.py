import csv
import dataclasses
import json

import numpy as np
import pytest

from enquery.agents.policy_io import build_model, load_policy
from enquery.agents.td3 import TD3Config
from enquery.agents.train_raw import TrainRawConfig, train_raw
from enquery.datasets.replay_buffer import DatasetError, read_replay_buffer, write_replay_buffer
from enquery.envs import EnvConfig, RewardConfig

SHAPED = dataclasses.replace(EnvConfig(), rewards=RewardConfig(progress_shaping=1.0))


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
    arrays, env_config = read_replay_buffer(out / "replay_buffer.parquet")
    assert env_config == SHAPED.to_dict()
    assert arrays["observation"].shape[1] == SHAPED.obs_dim
    assert len(arrays["reward"]) >= 280  # at most the checkpointing step's transition is lost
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
    path = write_replay_buffer(tmp_path / "buf.parquet", arrays, {"a": 1})
    back, meta = read_replay_buffer(path)
    assert meta == {"a": 1}
    for k, v in arrays.items():
        assert np.array_equal(back[k], v), k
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
