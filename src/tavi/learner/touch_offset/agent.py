"""An episode-level finger learner that feels before it decides: one finger offset per episode, chosen from what the
pads read once the object's weight is on the fingers, held while the demonstration holds the object.

Beyond the paper (its residual is per step, from DrQ-v2). When what the base policy gets wrong is *how hard to
hold* an object whose mass and friction the camera cannot see, the decision is again a contextual bandit, with the
context felt rather than seen:

* **when**: from the expert demonstration's pads (:class:`LearnerSetup.demo_touch`, the demo's total normal force per
  step): the offset is chosen ``read_delay`` steps after the start of the demo's hold (its longest run of touching
  steps, :func:`hold_window`) and applied while the demo holds the object (zero before and after: the reach, a
  press before the hold and the release stay the demonstration's);
* **context**: the policy input's tactile block at that step (the per-pad x, y, z force sums), read back in newtons
  (un-normalised with the block's statistics) and summed over the pads per axis (3,): total shear along the pads'
  x and y and total normal force (N). Summing the *normalised* forces would weigh each pad by one over its spread
  in the demonstration, so the pads that carry the load would count least.
  Without a tactile input (``--method avi``) the context is empty and the bandit learns one offset for all.
  If the pads feel nothing there (total normal force <= ``touch_threshold``: the grasp missed the object, e.g.
  while the arm offset is still being learned), the fingers keep the demonstration's and the episode is left out
  of the bandit's data: no touch, nothing to learn how hard to hold;
* **what it moves**: with ``direction`` (the task's grip direction on the run's hand dims, ``Task.grip_direction``)
  one number, the squeeze along it; without, one offset per hand dim of the run's mask;
* **critic and acting**: the held-offset learner's GP bandit (:class:`~tavi.learner.held_offset.HeldOffsetAgent`,
  shift kernel) over that offset, with the episode's OT return as payoff.
"""

from __future__ import annotations

import copy

import numpy as np

from ..agent import EpisodeStart
from ..held_offset import HeldOffsetAgent, HeldOffsetConfig
from .config import TouchOffsetConfig


def longest_run(flags) -> tuple[int, int] | None:
    """[start, stop) of the longest run of true entries of the 1-d ``flags`` (the first of equally long runs), or
    None if none is true."""
    f = np.asarray(flags, dtype=bool).astype(np.int8)
    edges = np.flatnonzero(np.diff(np.r_[0, f, 0]))
    if len(edges) == 0:
        return None
    starts, stops = edges[0::2], edges[1::2]
    i = int(np.argmax(stops - starts))
    return int(starts[i]), int(stops[i])


def hold_window(demo_touch: np.ndarray, threshold: float, read_delay: int) -> tuple[int, np.ndarray]:
    """(read step, (T,) 0/1 window) from the demonstration's per-step total pad normal force ``demo_touch`` (N): the
    hold is the demonstration's longest run of consecutive steps touching (> ``threshold``; the first of equally
    long runs), and the window spans it from ``read_delay`` steps after its start. A brief touch before the hold
    (a press that pushes the object into place before the hand lifts it) does not count: the object's weight is on
    the fingers only while they hold it."""
    run = longest_run(np.asarray(demo_touch, np.float64) > threshold)
    if run is None:
        raise ValueError("the touch_offset learner needs a demonstration whose pads touch the object (every "
                         f"per-step pad force is <= {threshold} N)")
    first, last = run[0], run[1] - 1
    read = min(first + read_delay, last)
    w = np.zeros(len(demo_touch))
    w[read:last + 1] = 1.0
    return read, w


class TouchOffsetAgent:
    """The learner; actions in actor units, zero off its mask and outside the hold window.

    Args:
        obs_dim: policy input length.
        mask: (action_dim,) 0/1 dims it moves (the run's hand dims).
        demo_touch: (T,) the demonstration's total pad normal force per step (N).
        tactile_slice: (start, stop) of the policy input's tactile block (15 pads × x, y, z), or None (no tactile
            input: an empty context).
        direction: (action_dim,) the squeeze direction in actor units, zero off ``mask`` (entries in [-1, 1]), or
            None: one offset per dim of ``mask``.
        tactile_stats: (mean, std) of the tactile block's normalisation (:attr:`LearnerSetup.tactile_stats`): the
            context reads ``vec * std + mean`` (N). None: the block holds forces in newtons as it is.
    """

    def __init__(self, obs_dim: int, action_dim: int, config: TouchOffsetConfig = TouchOffsetConfig(),
                 mask: np.ndarray | None = None, seed: int = 0, demo_touch=None,
                 tactile_slice: tuple[int, int] | None = None, direction=None, tactile_stats=None,
                 device: str | None = None):
        if demo_touch is None:
            raise ValueError("the touch_offset learner needs the demonstration's per-step pad forces")
        self.config = config
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.demo_touch = np.asarray(demo_touch, np.float64)
        self.read_step, self.window = hold_window(self.demo_touch, config.touch_threshold, config.read_delay)
        self.tactile_slice = None if tactile_slice is None else (int(tactile_slice[0]), int(tactile_slice[1]))
        if self.tactile_slice is not None and (self.tactile_slice[1] - self.tactile_slice[0]) % 3:
            raise ValueError(f"the tactile block {self.tactile_slice} is not per-pad (x, y, z) forces")
        self.tactile_stats = None
        if tactile_stats is not None:
            mean, std = (np.asarray(v, np.float64).reshape(-1) for v in tactile_stats)
            n = 0 if self.tactile_slice is None else self.tactile_slice[1] - self.tactile_slice[0]
            if mean.shape != (n,) or std.shape != (n,):
                raise ValueError(f"tactile_stats must be two ({n},) arrays (the tactile block's mean and std)")
            self.tactile_stats = (mean, std)
        mask = np.ones(action_dim) if mask is None else np.asarray(mask, np.float64)
        self.direction = None
        if direction is not None:
            d = np.asarray(direction, np.float64).reshape(-1)
            if d.shape != (action_dim,) or not np.any(d) or np.any(d[mask == 0]) or np.abs(d).max() > 1:
                raise ValueError("the touch_offset learner's squeeze direction must be a nonzero (action_dim,) vector "
                                 "in [-1, 1] on the offset mask's dims")
            self.direction = d
            self.mask = (d != 0).astype(np.float64)
            self.bandit = HeldOffsetAgent(obs_dim, 1, config.bandit(), mask=np.ones(1), seed=seed + 11, context=None)
        else:
            self.mask = mask
            self.bandit = HeldOffsetAgent(obs_dim, action_dim, config.bandit(), mask=mask, seed=seed + 11,
                                          context=None)
        self._t = 0
        self._untouched = False

    def context(self, vec: np.ndarray) -> np.ndarray:
        """(3,) per-axis sums over the pads of the tactile block of ``vec`` (N), or (1,) zeros without one."""
        if self.tactile_slice is None:
            return np.zeros(1)
        a, b = self.tactile_slice
        x = np.asarray(vec, np.float64)[a:b]
        if self.tactile_stats is not None:
            x = x * self.tactile_stats[1] + self.tactile_stats[0]
        return x.reshape(-1, 3).sum(0)

    # ------------------------------------------------------------------------------------------------ acting
    def episode_start(self, start: EpisodeStart | None = None, train: bool = True) -> None:
        self._t = 0
        self._untouched = False
        self.bandit.episode_start(None, train)

    def act(self, vec: np.ndarray, step: int, eval_mode: bool = False, scale: np.ndarray | None = None) -> np.ndarray:
        """Zero until the read step; there the offset is chosen from the pads (``vec``'s tactile block); then held,
        times the hold window (and ``scale``)."""
        t = self._t
        self._t += 1
        if t < self.read_step or self._untouched:
            return np.zeros(self.action_dim)
        if self.bandit.held is None:
            ctx = self.context(vec)
            if self.tactile_slice is not None and ctx[2] <= self.config.touch_threshold:
                self._untouched = True  # the pads feel nothing: keep the demonstration's grip
                return np.zeros(self.action_dim)
            self.bandit.set_context(ctx)
        w = self.window[min(t, len(self.window) - 1)]
        if self.direction is None:
            return self.bandit.act(vec, step, eval_mode, scale) * w
        out = self.bandit.act(vec, step, eval_mode)[0] * self.direction * w
        return out * (1.0 if scale is None else np.asarray(scale, dtype=np.float64))

    def observe(self, vec, executed, next_vec, scale, next_scale) -> None:
        """Nothing per step: the payoff is the episode's return."""

    def update(self, step: int) -> dict[str, float]:
        return {}

    def end_episode(self, rewards) -> dict[str, float]:
        if self._untouched:  # no touch at the read step: nothing was chosen, nothing to learn
            return {"finger_offset_norm": 0.0, "finger_touched": 0.0}
        out = self.bandit.end_episode(rewards)
        return {"finger_offset_norm": out["offset_norm"], "finger_touched": 1.0}

    # ------------------------------------------------------------------------------------------------- state
    def state_dict(self) -> dict:
        return {"bandit": self.bandit.state_dict(), "t": self._t, "untouched": self._untouched}

    def load_state_dict(self, s: dict) -> None:
        self.bandit.load_state_dict(s["bandit"])
        self._t = int(s["t"])
        self._untouched = bool(s.get("untouched", False))

    def policy_state(self) -> dict:
        return copy.deepcopy({"obs_dim": self.obs_dim, "action_dim": self.action_dim,
                              "config": self.config.to_dict(), "demo_touch": self.demo_touch.tolist(),
                              "tactile_slice": None if self.tactile_slice is None else list(self.tactile_slice),
                              "direction": None if self.direction is None else self.direction.tolist(),
                              "tactile_stats": None if self.tactile_stats is None
                              else [v.tolist() for v in self.tactile_stats],
                              "mask": self.mask.tolist(), "bandit": self.bandit.policy_state()})

    @classmethod
    def from_policy_state(cls, s: dict, device: str | None = None) -> "TouchOffsetAgent":
        b = s["bandit"]
        # a policy saved before ``extrapolate`` existed acted without it (its bandit's saved config says so too)
        config = TouchOffsetConfig(**{"extrapolate": False, **s["config"]})
        agent = cls(int(s["obs_dim"]), int(s["action_dim"]), config,
                    mask=np.asarray(s["mask"]), seed=int(b["seed"]) - 11, demo_touch=np.asarray(s["demo_touch"]),
                    tactile_slice=None if s["tactile_slice"] is None else tuple(s["tactile_slice"]),
                    direction=None if s["direction"] is None else np.asarray(s["direction"]),
                    tactile_stats=s.get("tactile_stats"))
        agent.bandit = HeldOffsetAgent.from_policy_state(b, device)
        return agent


__all__ = ["HeldOffsetConfig", "TouchOffsetAgent", "hold_window", "longest_run"]
