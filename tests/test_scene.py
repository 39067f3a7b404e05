import numpy as np
import pytest

from enquery.envs import EnvConfig, Obstacle, Scene, SocialNavEnv, evaluation_scenes, sample_scenes
from enquery.envs.scene import scene_problems, validate_scene


def test_sampled_scenes_respect_paper_layout(config):
    for scene in sample_scenes(3, 50, config):
        sx, sy, _ = scene.start
        d = np.hypot(scene.goal[0] - sx, scene.goal[1] - sy)
        assert 2.0 <= d <= 10.0
        assert len(scene.obstacles) == 4
        assert scene_problems(scene, config) == []
        # The human lies between start and goal: its projection falls inside the segment.
        u = (np.array(scene.goal) - (sx, sy)) / d
        t = np.dot(np.array(scene.human) - (sx, sy), u) / d
        assert 0.0 < t < 1.0


def test_same_seed_same_scenes_and_json_round_trip(config):
    a = evaluation_scenes(7, 10, config)
    b = evaluation_scenes(7, 10, config)
    assert a == b
    assert evaluation_scenes(8, 10, config) != a
    for scene in a:
        assert Scene.from_json(scene.to_json()) == scene


def test_seeded_scene_replays_identically(config):
    env = SocialNavEnv(config)
    scene = sample_scenes(1, 1, config)[0]
    actions = np.random.default_rng(0).uniform(-1, 1, size=(60, 2))

    def run():
        obs, _ = env.reset(options={"scene": scene})
        out = [obs]
        for a in actions:
            obs, _, term, trunc, _ = env.step(a)
            out.append(obs)
            if term or trunc:
                break
        return np.array(out)

    assert np.array_equal(run(), run())
    env.reset(seed=5)
    first = env.scene
    env.reset(seed=5)
    assert env.scene == first


def test_obstacle_on_start_is_rejected(config):
    scene = Scene((0.0, 0.0, 0.0), (5.0, 0.0), (2.5, 2.0), (Obstacle(0.1, 0.0, 0.6),))
    with pytest.raises(ValueError, match="obstacle 0 overlaps the robot start"):
        validate_scene(scene, config)
    env = SocialNavEnv(config)
    with pytest.raises(ValueError, match="overlaps the robot start"):
        env.reset(options={"scene": scene})


def test_scene_rejects_nonfinite_values():
    with pytest.raises(ValueError, match="finite"):
        Scene((0.0, float("nan"), 0.0), (1.0, 1.0), (2.0, 2.0))
    with pytest.raises(ValueError, match="size"):
        Obstacle(0.0, 0.0, -1.0)


def test_config_round_trip():
    cfg = EnvConfig()
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="multiple of"):
        EnvConfig(lidar_raw_rays=91)
