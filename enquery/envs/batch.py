"""The simulator core: B robots stepped together, each in its own (possibly shared) scene.

:class:`NavBatch` is the one implementation of the task's dynamics, sensing and rewards. The
gymnasium env is a batch of one, and evaluation, query generation and the stream plot use larger
batches, so single and batched rollouts agree by construction (and a test checks it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from enquery.configs.env import LIDAR_BACKENDS, EnvConfig
from enquery.envs.geometry import disc_box_distance, path_touches_itself, polar, unicycle_step
from enquery.envs.lidar import planar_lidar_boxes
from enquery.envs.scene import Scene, validate_scene
from enquery.envs.world import RoomKey, WorldPool, min_pool, room_key
from enquery.errors import InvalidInputError


@dataclass(frozen=True)
class StepInfo:
    """Per-robot facts of one step, each an array of shape (B,)."""

    goal_distance: np.ndarray
    human_distance: np.ndarray
    collision: np.ndarray
    success: np.ndarray
    loop: np.ndarray
    timeout: np.ndarray
    steps: np.ndarray

    def row(self, i: int) -> dict[str, float | bool | int]:
        """The info dict of robot ``i`` (what ``SocialNavEnv.step`` returns)."""
        return {
            "goal_distance": float(self.goal_distance[i]),
            "human_distance": float(self.human_distance[i]),
            "collision": bool(self.collision[i]),
            "success": bool(self.success[i]),
            "loop": bool(self.loop[i]),
            "timeout": bool(self.timeout[i]),
            "steps": int(self.steps[i]),
        }


class NavBatch:
    """Robots navigating scenes. Robots that finished stay put and get zero reward."""

    def __init__(self, config: EnvConfig | None = None, lidar: str = "pybullet") -> None:
        """``lidar``: "pybullet" (the reference) or "planar" (:mod:`enquery.envs.lidar`, exact
        2D casting in numpy, for many robots in one scene)."""
        if lidar not in LIDAR_BACKENDS:
            raise InvalidInputError(f"lidar backend must be one of {LIDAR_BACKENDS}, got {lidar!r}")
        self.config = config or EnvConfig()
        self.lidar_backend = lidar
        self.worlds = WorldPool(self.config)
        self.size = 0

    # -- set-up -----------------------------------------------------------------------------
    def reset(self, scenes: Sequence[Scene]) -> np.ndarray:
        """Place one robot at the start of each scene; return the observations (B, obs_dim)."""
        cfg = self.config
        if len(scenes) == 0:
            raise InvalidInputError("NavBatch.reset needs at least one scene")
        for scene in dict.fromkeys(scenes):
            validate_scene(scene, cfg)
        self.scenes = list(scenes)
        b = self.size = len(scenes)
        self.x, self.y, self.heading = np.zeros(b), np.zeros(b), np.zeros(b)
        self.goal, self.human = np.zeros((b, 2)), np.zeros((b, 2))
        # Obstacles padded to (B, K); padding boxes sit far away with zero size and never touch.
        self._boxes = np.zeros((b, max(len(s.obstacles) for s in scenes), 4))
        self.steps = np.zeros(b, dtype=np.int64)
        self.active = np.ones(b, dtype=bool)
        self.path = np.zeros((b, cfg.max_steps + 1, 2))
        self.obs = np.zeros((b, cfg.obs_dim), dtype=np.float32)
        rows = np.arange(b)
        self._place(rows, self.scenes)
        self._regroup()
        self._observe(rows)
        return self.obs.copy()

    def reset_rows(self, rows: np.ndarray, scenes: Sequence[Scene]) -> np.ndarray:
        """Start new episodes for the robots ``rows`` on ``scenes`` while the others go on (a
        training collector replacing its finished robots); returns every observation."""
        rows = np.asarray(rows, dtype=np.int64)
        if rows.shape != (len(scenes),) or (rows.size and not 0 <= rows.min() <= rows.max() < self.size):
            raise InvalidInputError(f"reset_rows needs one scene per row of the {self.size} "
                                    f"robots, got rows {rows.tolist()} for {len(scenes)} scenes")
        if rows.size == 0:
            return self.obs.copy()
        for scene in dict.fromkeys(scenes):
            validate_scene(scene, self.config)
        for row, scene in zip(rows.tolist(), scenes, strict=True):
            self.scenes[row] = scene
        k = max(len(s.obstacles) for s in scenes)
        if k > self._boxes.shape[1]:
            pad = np.zeros((self.size, k - self._boxes.shape[1], 4))
            pad[:, :, 0] = 1e9
            self._boxes = np.concatenate([self._boxes, pad], axis=1)
        self._place(rows, scenes)
        self._regroup()
        self._observe(rows)
        return self.obs.copy()

    def _place(self, rows: np.ndarray, scenes: Sequence[Scene]) -> None:
        """Robots ``rows`` at the start poses of ``scenes``, with their goals, humans, cubes."""
        start = np.array([s.start for s in scenes], dtype=float)
        self.x[rows], self.y[rows], self.heading[rows] = start[:, 0], start[:, 1], start[:, 2]
        self.goal[rows] = np.array([s.goal for s in scenes], dtype=float)
        self.human[rows] = np.array([s.human for s in scenes], dtype=float)
        self._boxes[rows] = 0.0
        self._boxes[rows, :, 0] = 1e9
        for row, s in zip(rows.tolist(), scenes, strict=True):
            for j, o in enumerate(s.obstacles):
                self._boxes[row, j] = (o.x, o.y, o.half_size, o.yaw)
        self.steps[rows] = 0
        self.active[rows] = True
        self.path[rows] = 0.0
        self.path[rows, 0, 0] = self.x[rows]
        self.path[rows, 0, 1] = self.y[rows]

    def _regroup(self) -> None:
        """Robots grouped by room (one pybullet ray batch each); rooms no robot uses dropped."""
        keys = [room_key(s) for s in self.scenes]
        self.worlds.retain(set(keys))
        groups: dict[RoomKey, list[int]] = {}
        for i, (scene, key) in enumerate(zip(self.scenes, keys, strict=True)):
            if self.lidar_backend == "pybullet":
                self.worlds.room(scene)
            groups.setdefault(key, []).append(i)
        self._groups = {key: np.array(members) for key, members in groups.items()}

    # -- mid-episode state (exact resume of training) ---------------------------------------
    STATE = ("x", "y", "heading", "steps", "active", "path", "obs")

    def snapshot(self) -> dict[str, np.ndarray]:
        """Everything ``step`` changes; with the scenes it restores the batch exactly."""
        return {k: np.array(getattr(self, k), copy=True) for k in self.STATE}

    def restore(self, scenes: Sequence[Scene], state: dict[str, np.ndarray]) -> None:
        """Place the robots of ``scenes`` where ``snapshot`` found them."""
        self.reset(scenes)
        for k in self.STATE:
            current = getattr(self, k)
            value = np.asarray(state[k], dtype=current.dtype)
            if value.shape != current.shape:
                raise InvalidInputError(f"state {k!r} has shape {value.shape}, the batch needs "
                                        f"{current.shape}")
            setattr(self, k, value.copy())

    # -- sensing ----------------------------------------------------------------------------
    def goal_distance(self) -> np.ndarray:
        """Each robot's distance to its goal [m]."""
        return np.hypot(self.goal[:, 0] - self.x, self.goal[:, 1] - self.y)

    def human_distance(self) -> np.ndarray:
        """Each robot's centre distance to its scene's human [m]."""
        return np.hypot(self.human[:, 0] - self.x, self.human[:, 1] - self.y)

    def lidar(self, rows: np.ndarray) -> np.ndarray:
        """Raw ray ranges (len(rows), raw_rays), casting each scene's rays in one pybullet call."""
        if self.lidar_backend == "planar":  # every room at once
            return planar_lidar_boxes(self._boxes[rows], self.human[rows], self.config,
                                      self.x[rows], self.y[rows], self.heading[rows])
        out = np.empty((rows.size, self.config.lidar_raw_rays))
        mask = np.zeros(self.size, dtype=bool)
        mask[rows] = True
        position = np.full(self.size, -1)
        position[rows] = np.arange(rows.size)
        for key, members in self._groups.items():
            members = members[mask[members]]
            if not members.size:
                continue
            pose = self.x[members], self.y[members], self.heading[members]
            out[position[members]] = self.worlds.rooms[key].raw_lidar(*pose)
        return out

    def _observe(self, rows: np.ndarray) -> None:
        cfg = self.config
        if rows.size == 0:
            return
        dg, bg = polar(self.goal[rows, 0] - self.x[rows], self.goal[rows, 1] - self.y[rows],
                       self.heading[rows])
        dh, bh = polar(self.human[rows, 0] - self.x[rows], self.human[rows, 1] - self.y[rows],
                       self.heading[rows])
        obs = np.empty((rows.size, cfg.obs_dim))
        obs[:, 0] = np.minimum(dg / cfg.distance_scale, cfg.distance_clip)
        obs[:, 1] = bg / np.pi
        obs[:, 2] = np.minimum(dh / cfg.distance_scale, cfg.distance_clip)
        obs[:, 3] = bh / np.pi
        obs[:, cfg.polar_dim:] = min_pool(self.lidar(rows), cfg.lidar_rays) / cfg.lidar_range
        self.obs[rows] = obs.astype(np.float32)

    def collided(self) -> np.ndarray:
        """Which robots touch a cube or the human now."""
        cfg = self.config
        touch_human = self.human_distance() <= cfg.robot_radius + cfg.human_radius
        box = self._boxes
        d = disc_box_distance(self.x[:, None], self.y[:, None], box[..., 0], box[..., 1],
                              box[..., 2], box[..., 3])
        touch_box = (d <= cfg.robot_radius).any(axis=1) if box.shape[1] else np.zeros_like(touch_human)
        return touch_human | touch_box

    # -- dynamics ---------------------------------------------------------------------------
    def action_to_velocity(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised [-1, 1]^2 actions to (v, omega) in m/s and rad/s."""
        a = np.clip(actions, -1.0, 1.0)
        v = (a[:, 0] + 1.0) * 0.5 * self.config.max_linear_velocity
        omega = a[:, 1] * self.config.max_angular_velocity
        return v, omega

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, StepInfo]:
        """Advance every active robot by one control period.

        Returns (obs, reward, terminated, truncated, info); finished robots report zeros/False.
        """
        cfg = self.config
        actions = np.asarray(actions, dtype=float)
        if actions.shape != (self.size, 2):
            raise InvalidInputError(f"expected actions of shape ({self.size}, 2), got {actions.shape}")
        if not np.isfinite(actions).all():
            bad = np.flatnonzero(~np.isfinite(actions).all(axis=1)).tolist()
            raise InvalidInputError(f"non-finite actions (NaN or inf) for robots {bad}")
        act = self.active.copy()
        rows = np.flatnonzero(act)
        old_goal_distance = self.goal_distance()
        v, omega = self.action_to_velocity(actions)
        nx, ny, nh = unicycle_step(self.x, self.y, self.heading, v, omega, cfg.dt)
        self.x = np.where(act, nx, self.x)
        self.y = np.where(act, ny, self.y)
        self.heading = np.where(act, nh, self.heading)
        self.steps[rows] += 1
        self.path[rows, self.steps[rows], 0] = self.x[rows]
        self.path[rows, self.steps[rows], 1] = self.y[rows]

        dg = self.goal_distance()
        dh = self.human_distance()
        collision = act & self.collided()
        success = act & ~collision & (dg <= cfg.goal_tolerance)
        loop = np.zeros(self.size, dtype=bool)
        loop[rows] = path_touches_itself(
            self.path[rows], self.steps[rows] + 1, cfg.loop_min_age, cfg.loop_tolerance,
            cfg.max_linear_velocity * cfg.dt,
        )
        terminated = collision | success
        timeout = act & ~terminated & (self.steps >= cfg.max_steps)

        r = cfg.rewards
        reward = (r.goal * success + r.collision * collision + r.timeout * timeout
                  + r.loop * loop).astype(float)
        if r.progress_shaping:
            # Phi(s) = -d_goal, and Phi = 0 at terminal states (keeps optimal policies, Ng 1999).
            next_potential = np.where(terminated, 0.0, -dg)
            reward += r.progress_shaping * (r.shaping_gamma * next_potential + old_goal_distance)
        reward = np.where(act, reward, 0.0)

        self.active = act & ~terminated & ~timeout
        self._observe(rows)
        info = StepInfo(dg, dh, collision, success, loop, timeout, self.steps.copy())
        return self.obs.copy(), reward, terminated, timeout, info

    def close(self) -> None:
        """Disconnect the pybullet clients."""
        self.worlds.close()
