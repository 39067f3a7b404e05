from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from enquery.envs import EnvConfig, Obstacle, Scene


def pytest_configure(config: pytest.Config) -> None:
    # Under pytest-xdist each worker is its own process: one torch thread per worker (and per
    # job it starts) keeps the workers from oversubscribing the cores; two workers of two
    # threads each on two cores ran the matmul-heavy tests several times slower.
    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ["OMP_NUM_THREADS"] = "1"
        torch.set_num_threads(1)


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
