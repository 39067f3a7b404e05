"""Trajectories and batched policy rollouts on the simulator."""

from enquery.rollouts.rollout import PolicyFn, rollout, rollout_scenes
from enquery.rollouts.trajectory import OUTCOMES, Trajectory

__all__ = ["OUTCOMES", "PolicyFn", "Trajectory", "rollout", "rollout_scenes"]
