import json

import numpy as np
import pytest

from enquery.datasets.pool import read_pool, write_pool
from enquery.datasets.replay_buffer import DatasetError
from enquery.datasets.versions import verify_version
from enquery.envs import evaluation_scenes
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController


@pytest.fixture(scope="module")
def trajectories():
    return rollout(GoToGoalController(), evaluation_scenes(5, 4), max_steps=80, policy_id="scripted")


def test_pool_round_trip(tmp_path, trajectories):
    version = write_pool(tmp_path / "pool", trajectories, command="test")
    assert verify_version(version) == []
    back, v = read_pool(tmp_path / "pool")
    assert v.name == "v0001" and len(back) == len(trajectories)
    for a, b in zip(trajectories, back, strict=True):
        assert b.scene == a.scene and b.outcome == a.outcome and b.policy_id == "scripted"
        assert np.array_equal(b.observations, a.observations)
        assert np.array_equal(b.actions, a.actions)
        assert np.array_equal(b.loops, a.loops)
        for name in ("rewards", "poses", "human_distance", "goal_distance"):
            assert np.allclose(getattr(b, name), getattr(a, name), rtol=1e-6, atol=1e-6), name


def test_pool_layout_is_lerobot_v3(tmp_path, trajectories):
    import pyarrow.parquet as pq

    v = write_pool(tmp_path / "pool", trajectories)
    info = json.loads(v.file("meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["total_frames"] == sum(len(t) for t in trajectories)
    data = pq.read_table(v.file("data/chunk-000/file-000.parquet"))
    assert sorted(data.column_names) == sorted(info["features"])
    stats = json.loads(v.file("meta/stats.json").read_text())
    assert stats["observation.state"]["count"] == [info["total_frames"]]
    episodes = pq.read_table(v.file("meta/episodes/chunk-000/file-000.parquet")).to_pydict()
    assert episodes["dataset_to_index"][-1] == info["total_frames"]
    from datasets import Dataset

    ds = Dataset.from_parquet(str(v.file("data/chunk-000/file-000.parquet")))
    assert np.allclose(ds[3]["observation.state"], trajectories[0].observations[3])


def test_same_seed_same_content_hash(tmp_path):
    def make(root):
        trajs = rollout(GoToGoalController(), evaluation_scenes(9, 3), max_steps=40)
        return write_pool(root, trajs).content_hash

    assert make(tmp_path / "a") == make(tmp_path / "b")


def test_bad_pools(tmp_path, trajectories):
    with pytest.raises(DatasetError, match="at least one trajectory"):
        write_pool(tmp_path / "empty", [])
    v = write_pool(tmp_path / "pool", trajectories)
    v.file("meta/info.json").unlink()
    with pytest.raises(DatasetError, match=r"meta/info\.json: listed in the manifest but missing"):
        read_pool(tmp_path / "pool")
