"""The gymnasium environment ``enquery/SocialNav-v0``."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from enquery.envs.batch import NavBatch
from enquery.envs.config import EnvConfig
from enquery.envs.scene import Scene, sample_scene
from enquery.errors import InvalidInputError


class SocialNavEnv(gym.Env[np.ndarray, np.ndarray]):
    """Point navigation of a differential-drive robot past one human among cubic obstacles.

    The task of de Heuvel et al., "EnQuery" (RO-MAN 2024), simulated in pybullet. A scene is a
    start pose, a goal 2-10 m away, a static human between them and four cubes near the human
    and the robot (:class:`~enquery.envs.scene.Scene`).

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: normalised (v, omega). ``a[0]`` maps linearly to the forward
    velocity v in [0, 0.5] m/s, ``a[1]`` to the turn rate omega in [-pi, pi] rad/s. Each action
    is held for 0.2 s and integrated exactly as a kinematic unicycle. Actions outside [-1, 1] are
    clipped; NaN/inf or a wrong shape raise ``ValueError``.

    ## Observation Space
    ``Box(float32, (4 + N_L,))`` with N_L = 30 (``EnvConfig.lidar_rays``):

    | index | meaning | normalisation |
    | --- | --- | --- |
    | 0 | goal distance d_g | metres / 10, clipped to [0, 3] |
    | 1 | goal bearing (robot frame, anticlockwise) | radians / pi, in [-1, 1) |
    | 2 | human (centre) distance d_h | metres / 10, clipped to [0, 3] |
    | 3 | human bearing | radians / pi |
    | 4 .. 3+N_L | lidar bin i (see below) | metres / 6 (range), in [0, 1] |

    The lidar casts ``lidar_raw_rays`` (default 90) pybullet rays over 360 deg from the robot
    centre at 0.25 m height, ray 0 pointing backwards and the rest anticlockwise, and min-pools
    consecutive rays into N_L bins; a ray that hits nothing reads the 6 m range.

    Indices 0-3 are the "polar" stream and the rest the "lidar" stream of the paper's two-stream
    feature extractor.

    ## Rewards
    Sparse, as in the paper: +20 on reaching the goal (d_g <= 0.4 m), -1.2 on collision with a
    cube or the human, -20 at the timeout, and -2 on every step whose newest path segment
    touches a segment more than four steps old (loop). Optional potential-based progress shaping
    (``RewardConfig.progress_shaping``, off by default) adds w * (0.98 * Phi(s') - Phi(s)) with
    Phi = -d_g.

    ## Starting State
    The robot stands at the scene's start pose. Without ``options["scene"]`` a new scene is drawn
    from the env's seeded generator; ``reset(options={"scene": scene})`` replays ``scene``.

    ## Episode End
    Terminated on success or collision; truncated after 500 steps (100 s) with the timeout
    penalty.

    ## Rendering
    ``render_mode="rgb_array"``: ``render()`` returns a top-down RGB image (400 x 400) of the
    cubes, the human with a 1 m ring, the goal, the path so far and the robot with its heading.

    ## Info
    ``goal_distance``, ``human_distance`` (m), ``collision``, ``success``, ``loop``, ``timeout``,
    ``steps``, ``pose`` (x, y, heading) and, after reset, ``scene``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}  # noqa: RUF012  (per instance)

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise InvalidInputError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._path: list[tuple[float, float]] = []
        self.config = config or EnvConfig()
        cfg = self.config
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        low = np.zeros(cfg.obs_dim, dtype=np.float32)
        high = np.ones(cfg.obs_dim, dtype=np.float32)
        low[[1, 3]] = -1.0
        high[[0, 2]] = cfg.distance_clip
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self._batch = NavBatch(cfg)
        self.scene: Scene | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode on ``options["scene"]`` or on a new scene from the seeded generator;
        returns the observation and the info (with the scene)."""
        super().reset(seed=seed)
        scene = (options or {}).get("scene")
        if scene is None:
            scene = sample_scene(self.np_random, self.config)
        elif isinstance(scene, dict):
            scene = Scene.from_dict(scene)
        elif not isinstance(scene, Scene):
            raise TypeError(f"options['scene'] must be a Scene or its dict, got {type(scene)}")
        self.scene = scene
        obs = self._batch.reset([scene])
        b = self._batch
        self._path = [(float(b.x[0]), float(b.y[0]))]
        info = {
            "goal_distance": float(b.goal_distance()[0]),
            "human_distance": float(b.human_distance()[0]),
            "pose": (float(b.x[0]), float(b.y[0]), float(b.heading[0])),
            "scene": scene,
        }
        return obs[0], info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply a normalised (v, omega) action for 0.2 s; returns observation, reward, terminated,
        truncated, info."""
        if self.scene is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=float)
        if action.shape != (2,):
            raise InvalidInputError(f"expected an action of shape (2,), got {action.shape}")
        if not self._batch.active[0]:
            raise RuntimeError("the episode has ended; call reset()")
        obs, reward, terminated, truncated, info = self._batch.step(action[None, :])
        b = self._batch
        row: dict[str, Any] = dict(info.row(0))
        row["pose"] = (float(b.x[0]), float(b.y[0]), float(b.heading[0]))
        self._path.append(row["pose"][:2])
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), row

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``: a top-down RGB image (400, 400, 3) of the scene,
        the path so far and the robot (:func:`enquery.envs.render.render_scene`)."""
        if self.render_mode is None:
            return None
        if self.scene is None:
            raise RuntimeError("call reset() before render()")
        from enquery.envs.render import render_scene

        b = self._batch
        return render_scene(self.scene, self.config,
                            (float(b.x[0]), float(b.y[0]), float(b.heading[0])),
                            np.asarray(self._path))

    def snapshot(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The episode in progress: (scene and RNG state as JSON, the robot's arrays); with
        ``restore`` a training run continues exactly where it was saved."""
        if self.scene is None:
            raise RuntimeError("call reset() before snapshot()")
        record = {"scene": self.scene.to_dict(), "rng": self.np_random.bit_generator.state}
        return record, self._batch.snapshot()

    def restore(self, record: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        """Continue the episode a ``snapshot`` saved (scene, RNG state and the robot's arrays)."""
        scene = Scene.from_dict(record["scene"])
        self._batch.restore([scene], arrays)
        self.scene = scene
        self.np_random.bit_generator.state = record["rng"]

    def close(self) -> None:
        """Disconnect the pybullet clients."""
        self._batch.close()
