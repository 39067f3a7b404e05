"""The :class:`Trajectory`: one episode of the simulator, frozen and validated."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from enquery.envs.scene import Scene
from enquery.errors import InvalidInputError

OUTCOMES = ("success", "collision", "timeout", "unfinished")


def _frozen(array: np.ndarray, dtype: type) -> np.ndarray:
    out: np.ndarray = np.array(array, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Trajectory:
    """An episode of T steps.

    ``observations`` and ``poses`` hold T + 1 rows (the start state included); ``actions``,
    ``rewards`` and ``loops`` hold T rows. ``human_distance`` and ``goal_distance`` are centre
    distances in metres at each of the T + 1 states.
    """

    scene: Scene
    observations: np.ndarray  # (T+1, obs_dim) float32
    actions: np.ndarray  # (T, 2) float32, normalised
    rewards: np.ndarray  # (T,) float64
    poses: np.ndarray  # (T+1, 3) x, y, heading
    human_distance: np.ndarray  # (T+1,)
    goal_distance: np.ndarray  # (T+1,)
    loops: np.ndarray  # (T,) bool
    outcome: str
    policy_id: str = ""

    def __post_init__(self) -> None:
        for name, dtype in (("observations", np.float32), ("actions", np.float32),
                            ("rewards", np.float64), ("poses", np.float64),
                            ("human_distance", np.float64), ("goal_distance", np.float64),
                            ("loops", np.bool_)):
            object.__setattr__(self, name, _frozen(getattr(self, name), dtype))
        t = self.actions.shape[0]
        expected = {
            "observations": (t + 1,), "actions": (t, 2), "rewards": (t,), "poses": (t + 1, 3),
            "human_distance": (t + 1,), "goal_distance": (t + 1,), "loops": (t,),
        }
        for name, shape in expected.items():
            actual = getattr(self, name).shape
            if actual[: len(shape)] != shape:
                raise InvalidInputError(f"Trajectory.{name} has shape {actual}, expected {shape}")
        if self.outcome not in OUTCOMES:
            raise InvalidInputError(f"Trajectory.outcome must be one of {OUTCOMES}, got {self.outcome!r}")
        if not (np.isfinite(self.observations).all() and np.isfinite(self.actions).all()):
            raise InvalidInputError("Trajectory holds non-finite observations or actions")

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def min_human_distance(self) -> float:
        """The closest the robot came to the human (centre distance, m)."""
        return float(self.human_distance.min())

    @property
    def path_length(self) -> float:
        """Length of the driven path [m]."""
        return float(np.linalg.norm(np.diff(self.poses[:, :2], axis=0), axis=1).sum())

    @property
    def ret(self) -> float:
        """Undiscounted return."""
        return float(self.rewards.sum())

    @property
    def self_intersects(self) -> bool:
        """Whether any step closed a loop."""
        return bool(self.loops.any())
