"""The paper's per-step learner: DrQ-v2 on frozen-encoder features, with its replay buffer."""

from .agent import Actor, Critic, DrQv2Agent
from .config import DrQv2Config
from .replay import ReplayBuffer

__all__ = ["Actor", "Critic", "DrQv2Agent", "DrQv2Config", "ReplayBuffer"]
