"""Simulated teachers. Each maps a pair of segments to a preference: 1 (A), 0 (B), 0.5 (equal)
or None (skip).

- :class:`Oracle`: the paper's, prefers the higher minimum human distance.
- :class:`ScriptedTeacher`: a deterministic preference on one segment statistic (shorter path,
  smoother path, passing the human on the left or right, less time in the human's personal
  space, more clearance from anything, slower near the human).
- :class:`RandomTeacher`: a fair coin, the control whose labels carry no preference.
- :class:`BPrefTeacher`: the simulated-teacher family of B-Pref (Lee et al. 2021) on per-step
  utilities: myopic weighting gamma^(H-1-t), Boltzmann rationality beta (inf = perfectly
  rational), a mistake rate, and skip and equal thresholds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from enquery.configs.teachers import HELD_OUT_TEACHERS, PANEL, TEACHER_NAMES, check_teacher_name  # noqa: F401
from enquery.rollouts.trajectory import Trajectory
from enquery.teachers.custom import Preference, Teacher, UtilityTeacher, is_custom, load_custom_teacher


def _human_on_right(t: Trajectory) -> float:
    """Sum over steps of -(step x vector to the human): > 0 while the human is on the robot's
    right, i.e. the robot passes to the left of the human."""
    step = np.diff(t.poses[:, :2], axis=0)
    to_human = np.asarray(t.scene.human) - t.poses[:-1, :2]
    cross = step[:, 0] * to_human[:, 1] - step[:, 1] * to_human[:, 0]
    return float(-cross.sum())


PERSONAL_SPACE = 1.2  # m: the outer edge of Hall's personal zone
NEAR_HUMAN = 2.0  # m


def _time_in_personal_space(t: Trajectory) -> float:
    """Seconds-equivalent: steps whose end state lies within 1.2 m of the human (centre)."""
    return float(np.sum(t.human_distance[1:] < PERSONAL_SPACE))


def _min_clearance(t: Trajectory) -> float:
    """The nearest lidar reading over the trajectory [m] (default lidar range 6 m): how close
    the robot came to anything (cubes or the human)."""
    return float(t.observations[:, 4:].min()) * 6.0


def _speed_near_human(t: Trajectory) -> float:
    """Mean forward speed [m/s] over the steps that start within 2 m of the human; 0 when the
    trajectory never comes that close."""
    near = t.human_distance[:-1] < NEAR_HUMAN
    if not near.any():
        return 0.0
    step = np.linalg.norm(np.diff(t.poses[:, :2], axis=0), axis=1) / 0.2
    return float(step[near].mean())


# Preferences held out of the panel: written down on 2026-12-24 before any run with them and
# never used to choose a setting, so that they test whether the recipe is general.
FAILED_ARRIVAL = 10_000.0  # steps: any arrival ranks above any failure


def _arrival_time(t: Trajectory) -> float:
    """Steps to the goal; a segment that does not arrive counts FAILED_ARRIVAL more."""
    return float(len(t)) + (0.0 if t.outcome == "success" else FAILED_ARRIVAL)


def _speed_changes(t: Trajectory) -> float:
    """Total change of forward speed [m/s] between consecutive steps (jerky driving is large)."""
    speed = np.linalg.norm(np.diff(t.poses[:, :2], axis=0), axis=1) / 0.2
    return float(np.abs(np.diff(speed)).sum())


def _closing_on_human(t: Trajectory) -> float:
    """Metres the robot closed on the human, summed over the steps that approach it."""
    return float(np.clip(-np.diff(t.human_distance), 0.0, None).sum())


def _polite_and_efficient(t: Trajectory) -> float:
    """A trade-off: a berth of up to 2 m from the human is worth 4 m of extra path."""
    return min(t.min_human_distance, 2.0) - 0.25 * t.path_length


STATISTICS: dict[str, Callable[[Trajectory], float]] = {
    "min-human-distance": lambda t: t.min_human_distance,
    "shorter-path": lambda t: -t.path_length,
    "smoother-path": lambda t: -float(np.abs(np.diff(np.unwrap(t.poses[:, 2]))).sum()),
    "pass-left": _human_on_right,
    "pass-right": lambda t: -_human_on_right(t),
    # Beyond the project's first panel: preferences people plausibly hold about a robot moving
    # among people, each on a feature other than the oracle's.
    "personal-space": lambda t: -_time_in_personal_space(t),
    "obstacle-clearance": _min_clearance,
    "slow-near-human": lambda t: -_speed_near_human(t),
    # Held out (HELD_OUT_TEACHERS).
    "sooner-arrival": lambda t: -_arrival_time(t),
    "gentle-speed": lambda t: -_speed_changes(t),
    "not-towards-human": lambda t: -_closing_on_human(t),
    "polite-and-efficient": _polite_and_efficient,
}


@dataclass(frozen=True)
class RandomTeacher:
    """Labels that carry no preference: a fair coin for every pair (the control)."""

    def __call__(self, a: Trajectory, b: Trajectory, rng: np.random.Generator) -> Preference:
        return float(rng.random() < 0.5)


@dataclass(frozen=True)
class ScriptedTeacher:
    """A teacher that prefers the segment scoring higher under a scripted utility (ties within a
    margin are equal)."""
    statistic: str
    equal_margin: float = 1e-6

    def __call__(self, a: Trajectory, b: Trajectory, rng: np.random.Generator) -> Preference:
        return UtilityTeacher(STATISTICS[self.statistic], self.equal_margin)(a, b, rng)


def Oracle() -> ScriptedTeacher:  # noqa: N802  (reads as the paper's name for it)
    """The paper's oracle: the trajectory of higher minimum human distance is preferred."""
    return ScriptedTeacher("min-human-distance")


@dataclass(frozen=True)
class BPrefTeacher:
    """B-Pref simulated teacher on the per-step utility u_t = human distance at step t."""

    beta: float = math.inf
    gamma: float = 1.0
    mistake: float = 0.0
    skip_threshold: float | None = None
    equal_threshold: float = 0.0

    def utility(self, t: Trajectory) -> float:
        """The segment's discounted sum of human distances after each step (gamma weights the
        last steps most): what B-Pref's teachers compare."""
        u = t.human_distance[1:]  # distance after each step
        weights = self.gamma ** np.arange(len(u) - 1, -1, -1)
        return float((weights * u).sum())

    def __call__(self, a: Trajectory, b: Trajectory, rng: np.random.Generator) -> Preference:
        ra, rb = self.utility(a), self.utility(b)
        if self.skip_threshold is not None and max(ra, rb) < self.skip_threshold:
            return None
        if abs(ra - rb) < self.equal_threshold:
            return 0.5
        if math.isinf(self.beta):
            label = 1.0 if ra > rb else 0.0
        else:
            p = 1.0 / (1.0 + math.exp(-self.beta * (ra - rb)))
            label = float(rng.random() < p)
        if self.mistake and rng.random() < self.mistake:
            label = 1.0 - label
        return label


TEACHERS: dict[str, Callable[[], Teacher]] = {
    "oracle": Oracle,
    "shorter-path": lambda: ScriptedTeacher("shorter-path"),
    "smoother-path": lambda: ScriptedTeacher("smoother-path"),
    "pass-left": lambda: ScriptedTeacher("pass-left"),
    "pass-right": lambda: ScriptedTeacher("pass-right"),
    "personal-space": lambda: ScriptedTeacher("personal-space"),
    "obstacle-clearance": lambda: ScriptedTeacher("obstacle-clearance"),
    "slow-near-human": lambda: ScriptedTeacher("slow-near-human"),
    **{name: (lambda name=name: ScriptedTeacher(name)) for name in HELD_OUT_TEACHERS},
    "random": RandomTeacher,
    "bpref-oracle": BPrefTeacher,
    "bpref-stoc": lambda: BPrefTeacher(beta=1.0),
    "bpref-mistake": lambda: BPrefTeacher(mistake=0.1),
    "bpref-myopic": lambda: BPrefTeacher(gamma=0.9),
    "bpref-skip": lambda: BPrefTeacher(skip_threshold=20.0),
    "bpref-equal": lambda: BPrefTeacher(equal_threshold=1.0),
}

if set(TEACHERS) != set(TEACHER_NAMES):  # the configs' list names every maker
    raise ImportError(f"TEACHER_NAMES and TEACHERS differ: {set(TEACHERS) ^ set(TEACHER_NAMES)}")


def make_teacher(name: str) -> Teacher:
    """A simulated teacher by name (see ``TEACHERS``), or a user's as ``FILE.py:NAME`` or
    ``module:NAME`` (:mod:`enquery.teachers.custom`); an unknown name is refused with the known
    ones."""
    check_teacher_name(name)
    if is_custom(name):
        return load_custom_teacher(name)
    return TEACHERS[name]()
