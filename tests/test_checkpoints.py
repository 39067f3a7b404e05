import json
import shutil

import numpy as np
import pytest
from stable_baselines3 import TD3

from enquery.agents.policy_io import (
    build_model,
    export_sb3_zip,
    import_sb3_zip,
    load_policy,
    save_policy,
)
from enquery.agents.td3 import TD3Config
from enquery.checkpoints import CheckpointError, ModelCard, render_card
from enquery.envs import EnvConfig, evaluation_scenes
from enquery.rollouts import rollout

TINY = TD3Config(buffer_size=100, learning_starts=10)


@pytest.fixture
def policy_dir(tmp_path):
    cfg = EnvConfig()
    model = build_model(cfg, TINY, seed=3)
    card = render_card(ModelCard(title="test policy", summary="random weights",
                                 metrics={"success_rate": 0.5}))
    return save_policy(model, tmp_path / "policy", cfg, TINY, card, meta={"note": "test"})


def _obs(n=64):
    return np.random.default_rng(0).uniform(0, 1, size=(n, EnvConfig().obs_dim)).astype(np.float32)


def test_round_trip_gives_identical_actions(policy_dir):
    first = load_policy(policy_dir)
    second = load_policy(policy_dir)
    assert np.array_equal(first.act(_obs()), second.act(_obs()))
    assert first.meta == {"note": "test"}
    # ... and identical rollouts.
    scenes = evaluation_scenes(0, 3)
    a = rollout(first.act, scenes)
    b = rollout(second.act, scenes)
    assert all(np.array_equal(x.observations, y.observations) for x, y in zip(a, b, strict=True))


def test_card_has_front_matter(policy_dir):
    from huggingface_hub import ModelCard

    text = (policy_dir / "README.md").read_text()
    assert text.startswith("---\n") and "model-index:" in text and "success_rate" in text
    data = ModelCard.load(policy_dir / "README.md").data
    assert data.library_name == "enquery" and data.eval_results[0].metric_value == 0.5


def test_truncated_weights_name_the_file(policy_dir):
    weights = policy_dir / "model.safetensors"
    data = weights.read_bytes()
    weights.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"model\.safetensors: corrupt or truncated"):
        load_policy(policy_dir)
    weights.write_bytes(b"\x00" * 3)
    with pytest.raises(CheckpointError, match=r"model\.safetensors"):
        load_policy(policy_dir)


def test_config_for_another_observation_size(policy_dir):
    path = policy_dir / "config.json"
    config = json.loads(path.read_text())
    config["env"]["lidar_rays"] = 18
    config["observation_dim"] = 22
    path.write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match=r"model\.safetensors: tensor .* has shape"):
        load_policy(policy_dir)
    config["observation_dim"] = 34
    path.write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match=r"config\.json: observation_dim 34 disagrees"):
        load_policy(policy_dir)


@pytest.mark.parametrize("name", ["config.json", "model.safetensors"])
def test_missing_file_is_named(policy_dir, name):
    (policy_dir / name).unlink()
    with pytest.raises(CheckpointError, match=f"{name}: missing"):
        load_policy(policy_dir)


def test_failed_write_keeps_the_old_checkpoint(policy_dir):
    before = (policy_dir / "model.safetensors").read_bytes()
    model = build_model(EnvConfig(), TINY, seed=4)

    class BoomError(Exception):
        pass

    def exploding_card():
        raise BoomError

    with pytest.raises(BoomError):
        save_policy(model, policy_dir, EnvConfig(), TINY, card=exploding_card())  # type: ignore[arg-type]
    assert (policy_dir / "model.safetensors").read_bytes() == before
    leftovers = [p for p in policy_dir.parent.iterdir() if p.name.startswith(".")]
    assert leftovers == []


def test_sb3_zip_export_and_import(policy_dir, tmp_path):
    zip_path = export_sb3_zip(policy_dir, tmp_path / "pi.zip")
    imported = import_sb3_zip(zip_path)
    original = load_policy(policy_dir)
    assert np.array_equal(imported.act(_obs()), original.act(_obs()))
    # SB3 users open it with SB3's own loader.
    sb3 = TD3.load(zip_path, device="cpu")
    sb3_actions, _ = sb3.predict(_obs(8), deterministic=True)
    assert np.allclose(sb3_actions, original.act(_obs(8)), atol=1e-6)


def test_not_a_zip(tmp_path):
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match=r"bad\.zip: not a zip file"):
        import_sb3_zip(bad)


def test_missing_folder(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_policy(tmp_path / "nothing")
    shutil.rmtree(tmp_path)


def test_card_front_matter_is_valid_yaml(policy_dir):
    import yaml

    front = (policy_dir / "README.md").read_text().split("---\n")[1]
    meta = yaml.safe_load(front)
    assert meta["library_name"] == "enquery"
    metrics = meta["model-index"][0]["results"][0]["metrics"]
    assert metrics == [{"type": "success_rate", "name": "success_rate", "value": 0.5}]
