from __future__ import annotations

import numpy as np
import pytest

from enquery.envs import EnvConfig, Obstacle, Scene


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def config() -> EnvConfig:
    return EnvConfig()


@pytest.fixture
def open_scene() -> Scene:
    """Goal 4 m straight ahead, the human well to the side, no obstacles."""
    return Scene(start=(0.0, 0.0, 0.0), goal=(4.0, 0.0), human=(2.0, 3.0), obstacles=())


@pytest.fixture
def wall_scene() -> Scene:
    """A 1 m cube 1.5 m ahead of the robot, between it and the goal."""
    return Scene(start=(0.0, 0.0, 0.0), goal=(5.0, 0.0), human=(2.5, 3.0),
                 obstacles=(Obstacle(1.5, 0.0, 1.0, 0.0),))
