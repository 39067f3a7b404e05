"""The Bradley-Terry reward model R_hat(s, a): training, saving, scoring."""

from enquery.reward.model import RewardModel, RewardNet

__all__ = ["RewardModel", "RewardNet"]
