import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from enquery.envs import ENV_ID, EnvConfig, NavBatch, Obstacle, Scene, SocialNavEnv, evaluation_scenes
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController

FORWARD = np.array([1.0, 0.0])  # full speed, no turn


def test_gymnasium_and_sb3_check_env():
    env = gym.make(ENV_ID)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(SocialNavEnv(), warn=True)


def test_lidar_sees_a_cube_ahead(config, wall_scene):
    env = SocialNavEnv(config)
    obs, _ = env.reset(options={"scene": wall_scene})
    lidar = obs[config.polar_dim:] * config.lidar_range
    ahead = config.lidar_rays // 2  # bin 15 starts at angle 0 (bin 0 points backwards)
    assert lidar[ahead] == pytest.approx(1.0, abs=1e-4)  # cube face at 1.5 - 0.5 m
    assert lidar[0] == pytest.approx(config.lidar_range)  # nothing behind
    assert obs[0] == pytest.approx(0.5)  # goal 5 m / 10
    assert obs[1] == pytest.approx(0.0)


def test_collision_ends_episode_with_penalty(config, wall_scene):
    env = SocialNavEnv(config)
    env.reset(options={"scene": wall_scene})
    for _ in range(50):
        _, reward, term, trunc, info = env.step(FORWARD)
        if term or trunc:
            break
    assert term and not trunc and info["collision"] and not info["success"]
    assert reward == pytest.approx(config.rewards.collision)
    assert 0.79 <= info["pose"][0] <= 0.91  # disc (r 0.2) meets the face at x = 1.0 within a step


def test_human_collision(config):
    scene = Scene((0.0, 0.0, 0.0), (6.0, 0.0), (2.0, 0.0))
    env = SocialNavEnv(config)
    env.reset(options={"scene": scene})
    for _ in range(50):
        _, _reward, term, _, info = env.step(FORWARD)
        if term:
            break
    assert info["collision"] and info["human_distance"] <= config.robot_radius + config.human_radius


def test_goal_reached(config, open_scene):
    env = SocialNavEnv(config)
    env.reset(options={"scene": open_scene})
    rewards = []
    for _ in range(60):
        _, reward, term, trunc, info = env.step(FORWARD)
        rewards.append(reward)
        if term or trunc:
            break
    assert term and info["success"] and not info["collision"]
    assert rewards[-1] == pytest.approx(config.rewards.goal)
    assert sum(rewards[:-1]) == 0.0  # sparse: nothing on the way
    assert info["goal_distance"] <= config.goal_tolerance
    assert info["steps"] == 36  # 3.6 m at 0.1 m per step


def test_timeout_truncates_with_penalty(open_scene):
    cfg = dataclasses.replace(EnvConfig(), max_steps=20)
    env = SocialNavEnv(cfg)
    env.reset(options={"scene": open_scene})
    # Drive in a wide circle: no goal, no collision, and no loop within 20 steps.
    for _ in range(20):
        _, reward, term, trunc, info = env.step(np.array([1.0, 0.1]))
        if term or trunc:
            break
    assert trunc and not term and info["timeout"] and info["steps"] == 20
    assert reward == pytest.approx(cfg.rewards.timeout)


def test_loop_penalty_for_circling_and_turning_on_the_spot(config, open_scene):
    env = SocialNavEnv(config)
    env.reset(options={"scene": open_scene})
    loops = []
    for _ in range(40):  # circle of radius 0.5/pi*... closes after 10 steps at omega = pi
        _, reward, _term, _, info = env.step(np.array([-0.5, 1.0]))
        loops.append(info["loop"])
        if info["loop"]:
            assert reward == pytest.approx(config.rewards.loop)
    assert any(loops) and not any(loops[:5])
    env.reset(options={"scene": open_scene})
    spins = [env.step(np.array([-1.0, 1.0]))[4]["loop"] for _ in range(10)]
    assert spins[:5] == [False] * 5 and all(spins[5:])


def test_bad_actions_raise(open_scene):
    env = SocialNavEnv()
    env.reset(options={"scene": open_scene})
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    nav = NavBatch()
    nav.reset([open_scene])
    with pytest.raises(ValueError, match=r"shape \(1, 2\)"):
        nav.step(np.zeros((2, 2)))


def test_batched_rollout_matches_single_env(config):
    scenes = evaluation_scenes(3, 12, config)
    # Several robots share scene 0's room with other starts: shared worlds must not interfere.
    scenes += [scenes[0].with_start(scenes[0].start[0] + 0.3, scenes[0].start[1], 1.0)]
    policy = GoToGoalController(config)
    batched = rollout(policy, scenes, config)
    env = SocialNavEnv(config)
    for scene, traj in zip(scenes, batched, strict=True):
        obs, _ = env.reset(options={"scene": scene})
        observations, rewards = [obs], []
        while True:
            obs, reward, term, trunc, _ = env.step(policy(obs[None])[0])
            observations.append(obs)
            rewards.append(reward)
            if term or trunc:
                break
        assert np.array_equal(np.array(observations), traj.observations)
        assert np.array_equal(np.array(rewards), traj.rewards)


def test_shaping_is_potential_based(open_scene):
    cfg = dataclasses.replace(EnvConfig(), rewards=dataclasses.replace(
        EnvConfig().rewards, progress_shaping=1.0, shaping_gamma=1.0))
    env = SocialNavEnv(cfg)
    _, info0 = env.reset(options={"scene": open_scene})
    total = 0.0
    for _ in range(10):
        _, reward, _, _, info = env.step(FORWARD)
        total += reward
    # With gamma = 1 the shaping telescopes to the progress made.
    assert total == pytest.approx(info0["goal_distance"] - info["goal_distance"])


def test_obstacle_counts_can_differ_in_one_batch(config):
    a = Scene((0.0, 0.0, 0.0), (5.0, 0.0), (2.5, 3.0), (Obstacle(1.5, 0.0, 1.0),))
    b = Scene((0.0, 0.0, 0.0), (5.0, 0.0), (2.5, 3.0))
    out = rollout(lambda o: np.tile(FORWARD, (len(o), 1)), [a, b], config)
    assert [t.outcome for t in out] == ["collision", "success"]


def test_planar_batch_over_many_rooms_agrees_with_pybullet():
    """All rooms at once (padded cube arrays, split in chunks, one room without cubes) against
    pybullet's rays in each room, as tests/test_explain.py checks one room."""
    from enquery.envs.lidar import planar_lidar_boxes

    cfg = EnvConfig()
    scenes = evaluation_scenes(3, 40, cfg)
    scenes[0] = dataclasses.replace(scenes[0], obstacles=())
    reference = NavBatch(cfg, lidar="pybullet")
    reference.reset(scenes)
    rng = np.random.default_rng(0)
    reference.heading = rng.uniform(-np.pi, np.pi, 40)  # from each free start, any direction
    rows = np.arange(40)
    expected = reference.lidar(rows)
    got = planar_lidar_boxes(reference._boxes, reference.human, cfg, reference.x, reference.y,
                             reference.heading, chunk=16)
    reference.close()
    d = np.abs(got - expected)
    assert np.median(d) < 1e-5 and (d > 0.01).mean() < 0.005


def test_rgb_array_render_draws_the_scene_and_the_path():
    from enquery.envs.render import HUMAN, PATH, ROBOT

    env = gym.make("enquery/SocialNav-v0", render_mode="rgb_array")
    gym_check_env(env.unwrapped, skip_render_check=False)
    env.reset(seed=3)
    for _ in range(10):
        env.step(np.array([1.0, 0.2], dtype=np.float32))
    image = env.render()
    assert image.shape == (400, 400, 3) and image.dtype == np.uint8
    colours = {tuple(c) for c in image.reshape(-1, 3)}
    assert {HUMAN, PATH, ROBOT} <= colours
    with pytest.raises(ValueError, match="render_mode"):
        SocialNavEnv(render_mode="human")
