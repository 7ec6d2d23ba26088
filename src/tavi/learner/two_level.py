"""The two-level learner: an episode-level agent on some action dims with a per-step agent on the others.

The touch issue's method (issue 13 §2): the held-offset learner picks one arm offset per episode from the first
frame (where the object lies), DrQ-v2 adds per-step finger offsets from image, tactile and proprioceptive inputs
(how to hold it). Both learn online from the same OT reward of the same episodes. The parts' masks are disjoint; the
composed action is the sum of their actions (each zero off its own mask), and each part observes the executed
offset restricted to its own dims. To the per-step part, the held arm offset of the episode is part of the
environment (it is not in its input).
"""

from __future__ import annotations

import numpy as np

from .agent import Agent, EpisodeStart


class TwoLevelAgent:
    """Combines named agents with disjoint masks (e.g. ``{"held_offset": ..., "drqv2": ...}``)."""

    def __init__(self, parts: dict[str, Agent]):
        if len(parts) < 2:
            raise ValueError("a two-level agent needs at least two parts")
        masks = [np.asarray(p.mask) > 0 for p in parts.values()]
        if np.any(np.sum(masks, axis=0) > 1):
            raise ValueError("the parts of a two-level agent must move disjoint action dims")
        self.parts = dict(parts)
        self.mask = np.any(masks, axis=0).astype(np.float64)

    def episode_start(self, start: EpisodeStart, train: bool = True) -> None:
        for p in self.parts.values():
            p.episode_start(start, train)

    def part_actions(self, vec: np.ndarray, step: int, eval_mode: bool = False,
                     scale: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Each part's action (actor units, zero off its mask)."""
        return {k: np.asarray(p.act(vec, step, eval_mode, scale)) * (np.asarray(p.mask) > 0)
                for k, p in self.parts.items()}

    def act(self, vec: np.ndarray, step: int, eval_mode: bool = False, scale: np.ndarray | None = None) -> np.ndarray:
        return np.sum(list(self.part_actions(vec, step, eval_mode, scale).values()), axis=0)

    def observe(self, vec, executed, next_vec, scale, next_scale) -> None:
        for p in self.parts.values():
            p.observe(vec, np.asarray(executed) * (np.asarray(p.mask) > 0), next_vec, scale, next_scale)

    def update(self, step: int) -> dict[str, float]:
        out = {}
        for k, p in self.parts.items():
            out.update({f"{k}/{m}": v for m, v in p.update(step).items()})
        return out

    def end_episode(self, rewards: np.ndarray) -> dict[str, float]:
        out = {}
        for k, p in self.parts.items():
            out.update({f"{k}/{m}": v for m, v in p.end_episode(rewards).items()})
        return out

    def state_dict(self) -> dict:
        return {k: p.state_dict() for k, p in self.parts.items()}

    def load_state_dict(self, s: dict) -> None:
        if set(s) != set(self.parts):
            raise ValueError(f"two-level agent state has parts {sorted(s)}, expected {sorted(self.parts)}")
        for k, p in self.parts.items():
            p.load_state_dict(s[k])

    def policy_state(self) -> dict:
        from .learners import policy_state_of

        return {"parts": {k: policy_state_of(p) for k, p in self.parts.items()}}

    @classmethod
    def from_policy_state(cls, s: dict, device: str | None = None) -> "TwoLevelAgent":
        from .learners import agent_from_policy_state

        return cls({k: agent_from_policy_state(v, device) for k, v in s["parts"].items()})
