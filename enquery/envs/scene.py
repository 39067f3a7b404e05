"""Scenes: the start pose, goal, human and obstacles of one navigation task.

A :class:`Scene` is a frozen, validated, JSON-serialisable value. ``reset(options={"scene": s})``
replays it exactly, and :func:`evaluation_scenes` derives a fixed list from a seed so that every
policy is tested on identical tasks.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from enquery.envs.config import EnvConfig
from enquery.envs.geometry import disc_box_distance
from enquery.errors import InvalidInputError


def _finite(name: str, values: Sequence[float]) -> None:
    if not all(math.isfinite(v) for v in values):
        raise InvalidInputError(f"{name} must be finite, got {tuple(values)!r}")


@dataclass(frozen=True)
class Obstacle:
    """A cube resting on the floor: centre (x, y), edge length ``size``, rotation ``yaw``."""

    x: float
    y: float
    size: float
    yaw: float = 0.0

    def __post_init__(self) -> None:
        _finite("Obstacle", (self.x, self.y, self.size, self.yaw))
        if self.size <= 0:
            raise InvalidInputError(f"Obstacle size must be > 0, got {self.size}")

    @property
    def half_size(self) -> float:
        """Half the cube's edge length [m]."""
        return self.size / 2.0


@dataclass(frozen=True)
class Scene:
    """One navigation task. Positions in metres, angles in radians, world frame."""

    start: tuple[float, float, float]  # x, y, heading
    goal: tuple[float, float]
    human: tuple[float, float]
    obstacles: tuple[Obstacle, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", tuple(float(v) for v in self.start))
        object.__setattr__(self, "goal", tuple(float(v) for v in self.goal))
        object.__setattr__(self, "human", tuple(float(v) for v in self.human))
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        if len(self.start) != 3 or len(self.goal) != 2 or len(self.human) != 2:
            raise InvalidInputError("Scene needs start=(x, y, heading), goal=(x, y), human=(x, y)")
        _finite("Scene.start", self.start)
        _finite("Scene.goal", self.goal)
        _finite("Scene.human", self.human)
        if not all(isinstance(o, Obstacle) for o in self.obstacles):
            raise TypeError("Scene.obstacles must hold Obstacle values")

    def with_start(self, x: float, y: float, heading: float) -> Scene:
        """The same scene with another start pose (x, y, heading)."""
        return Scene((x, y, heading), self.goal, self.human, self.obstacles)

    def to_dict(self) -> dict[str, Any]:
        """The scene as JSON-able dict (``Scene.from_dict`` reads it back)."""
        return {
            "start": list(self.start),
            "goal": list(self.goal),
            "human": list(self.human),
            "obstacles": [[o.x, o.y, o.size, o.yaw] for o in self.obstacles],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scene:
        """A scene from ``to_dict``'s form (validated)."""
        try:
            obstacles = tuple(Obstacle(*map(float, o)) for o in data.get("obstacles", []))
            return cls(tuple(data["start"]), tuple(data["goal"]), tuple(data["human"]), obstacles)
        except (KeyError, TypeError) as exc:
            raise InvalidInputError(f"not a scene: {data!r} ({exc})") from exc

    def to_json(self) -> str:
        """The scene as a JSON string."""
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> Scene:
        """A scene from ``to_json``'s string (validated)."""
        return cls.from_dict(json.loads(text))


def scene_problems(scene: Scene, config: EnvConfig) -> list[str]:
    """Everything that makes ``scene`` unplayable under ``config``; empty when it is fine."""
    problems = []
    sx, sy, _ = scene.start
    gx, gy = scene.goal
    hx, hy = scene.human
    r = config.robot_radius
    if math.hypot(sx - hx, sy - hy) <= r + config.human_radius:
        problems.append("the human overlaps the robot start")
    if math.hypot(gx - hx, gy - hy) <= config.goal_tolerance + config.human_radius:
        problems.append("the human overlaps the goal")
    if math.hypot(sx - gx, sy - gy) <= config.goal_tolerance:
        problems.append("the start already lies within the goal tolerance")
    for i, o in enumerate(scene.obstacles):
        box = (np.array([o.x]), np.array([o.y]), np.array([o.half_size]), np.array([o.yaw]))
        if disc_box_distance(np.array([sx]), np.array([sy]), *box)[0] <= r:
            problems.append(f"obstacle {i} overlaps the robot start")
        if disc_box_distance(np.array([gx]), np.array([gy]), *box)[0] <= config.goal_tolerance + r:
            problems.append(f"obstacle {i} overlaps the goal")
        if disc_box_distance(np.array([hx]), np.array([hy]), *box)[0] <= config.human_radius:
            problems.append(f"obstacle {i} overlaps the human")
    return problems


def validate_scene(scene: Scene, config: EnvConfig) -> Scene:
    """``scene`` if the env can play it under ``config`` (nothing overlaps the start, the goal
    or the human; the start outside the goal tolerance), else an error naming every problem."""
    problems = scene_problems(scene, config)
    if problems:
        raise InvalidInputError("invalid scene: " + "; ".join(problems) + f" ({scene.to_json()})")
    return scene


def sample_scene(rng: np.random.Generator, config: EnvConfig) -> Scene:
    """Draw a random scene (paper: start-goal 2-10 m, human between, cubes near human and robot)."""
    s = config.scenes
    for _ in range(1000):
        start_xy = rng.uniform(-1.0, 1.0, size=2)
        heading = float(rng.uniform(-math.pi, math.pi))
        distance = rng.uniform(s.min_goal_distance, s.max_goal_distance)
        direction = rng.uniform(-math.pi, math.pi)
        unit = np.array([math.cos(direction), math.sin(direction)])
        goal_xy = start_xy + distance * unit
        fraction = rng.uniform(s.human_min_fraction, s.human_max_fraction)
        lateral = rng.uniform(-s.human_lateral_offset, s.human_lateral_offset)
        human_xy = start_xy + fraction * distance * unit + lateral * np.array([-unit[1], unit[0]])
        keep_out = [  # (centre, radius) that an obstacle must stay clear of
            (start_xy, config.robot_radius + s.clearance),
            (goal_xy, config.goal_tolerance + config.robot_radius + s.clearance),
            (human_xy, config.human_radius + config.robot_radius + s.clearance),
        ]
        if np.linalg.norm(human_xy - start_xy) <= keep_out[2][1] + config.robot_radius:
            continue
        if np.linalg.norm(human_xy - goal_xy) <= keep_out[1][1] + config.human_radius:
            continue
        obstacles = _sample_obstacles(rng, config, human_xy, start_xy, keep_out)
        if obstacles is None:
            continue
        scene = Scene(
            (float(start_xy[0]), float(start_xy[1]), heading),
            (float(goal_xy[0]), float(goal_xy[1])),
            (float(human_xy[0]), float(human_xy[1])),
            tuple(obstacles),
        )
        if not scene_problems(scene, config):
            return scene
    raise RuntimeError("could not sample a valid scene in 1000 tries; check SceneSamplingConfig")


def _sample_obstacles(
    rng: np.random.Generator,
    config: EnvConfig,
    human_xy: np.ndarray,
    start_xy: np.ndarray,
    keep_out: list[tuple[np.ndarray, float]],
) -> list[Obstacle] | None:
    s = config.scenes
    obstacles: list[Obstacle] = []
    for _ in range(s.num_obstacles):
        for _ in range(100):
            anchor = human_xy if rng.random() < 0.5 else start_xy
            radius = s.obstacle_spread * math.sqrt(rng.random())
            angle = rng.uniform(-math.pi, math.pi)
            x = float(anchor[0] + radius * math.cos(angle))
            y = float(anchor[1] + radius * math.sin(angle))
            size = float(rng.uniform(s.obstacle_min_size, s.obstacle_max_size))
            yaw = float(rng.uniform(0.0, math.pi / 2))
            box = (np.array([x]), np.array([y]), np.array([size / 2]), np.array([yaw]))
            if any(disc_box_distance(c[:1], c[1:], *box)[0] <= rad for c, rad in keep_out):
                continue
            # Cubes never overlap: centres stay beyond the sum of the half-diagonals.
            if any(math.hypot(x - o.x, y - o.y) <= (size + o.size) / math.sqrt(2) for o in obstacles):
                continue
            obstacles.append(Obstacle(x, y, size, yaw))
            break
        else:
            return None
    return obstacles


MAX_SCENES = 100_000  # per call: a million-episode evaluation is a typo, not a plan


def _check_count(seed: int, count: int) -> None:
    if not 0 <= count <= MAX_SCENES:
        raise InvalidInputError(f"{count} scenes asked; between 0 and {MAX_SCENES} at a time")
    if seed < 0:
        raise InvalidInputError(f"seed {seed}: seeds are integers >= 0")


def sample_scenes(seed: int, count: int, config: EnvConfig) -> list[Scene]:
    """``count`` scenes from one seed; the same seed always gives the same list."""
    _check_count(seed, count)
    rng = np.random.default_rng(seed)
    return [sample_scene(rng, config) for _ in range(count)]


def evaluation_scenes(seed: int, count: int = 100, config: EnvConfig | None = None) -> list[Scene]:
    """The fixed evaluation set for ``seed``: identical for every policy tested with it."""
    # Offset the seed stream so evaluation scenes never coincide with training draws of the
    # same integer seed.
    _check_count(seed, count)
    rng = np.random.default_rng([seed, 0xE7A1])
    cfg = config or EnvConfig()
    return [sample_scene(rng, cfg) for _ in range(count)]
