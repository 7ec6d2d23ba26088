"""The OT reward: episode frames matched against expert frames by optimal transport on encoder features."""

from .ot import OTRewarder, RewardConfig, cosine_cost, ot_plan, ot_rewards

__all__ = ["OTRewarder", "RewardConfig", "cosine_cost", "ot_plan", "ot_rewards"]
