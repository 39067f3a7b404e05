"""A scripted reactive controller: steer to the goal, swerve from the nearest obstacle ahead.

Not a learned policy; it is the demo's driver before any checkpoint exists and a reference in
tests. It reads only the observation, so it runs on any batch.
"""

from __future__ import annotations

import numpy as np

from enquery.envs.config import EnvConfig


class GoToGoalController:
    """A scripted driver towards the goal (tests, demos, pools made without a policy)."""

    def __init__(self, config: EnvConfig | None = None, gain: float = 2.0,
                 avoid_distance: float = 1.0) -> None:
        self.config = config or EnvConfig()
        self.gain = gain
        self.avoid_distance = avoid_distance

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        cfg = self.config
        bearing = obs[:, 1] * np.pi
        lidar = obs[:, cfg.polar_dim:] * cfg.lidar_range
        n = cfg.lidar_rays
        # Bin i spans angles [-pi + i*2pi/n, -pi + (i+1)*2pi/n): bins n/2-2 .. n/2+1 look ahead.
        centres = -np.pi + (np.arange(n) + 0.5) * 2 * np.pi / n
        ahead = np.abs(centres) < np.pi / 3
        front = np.where(ahead[None, :], lidar, np.inf)
        nearest = front.argmin(axis=1)
        near_range = front[np.arange(len(obs)), nearest]
        turn = np.clip(self.gain * bearing / np.pi * 2, -1, 1)
        blocked = near_range < self.avoid_distance
        away = -np.sign(centres[nearest] + 1e-6)
        turn = np.where(blocked, away, turn)
        speed = np.where(blocked, 0.2, np.clip(1 - np.abs(bearing) / (np.pi / 4), 0, 1))
        return np.stack([2 * speed - 1, turn], axis=1).astype(np.float32)
