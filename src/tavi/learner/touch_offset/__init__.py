"""The episode-level finger learner: one finger offset per episode from what the pads feel, a GP contextual bandit."""

from .agent import TouchOffsetAgent, hold_window, longest_run
from .config import TouchOffsetConfig

__all__ = ["TouchOffsetAgent", "TouchOffsetConfig", "hold_window", "longest_run"]
