"""The interface between the trainer and a learner (an *agent*), and what the trainer tells an agent about the run.

One training episode, as the trainer (:mod:`tavi.learner.trainer`) drives it::

    agent.episode_start(EpisodeStart(first_obs, first_vec), train=True)
    for t in range(T):
        out = agent.act(vec_t, step, eval_mode=False, scale=scale_t)      # (23,) actor units, zero off the mask
        ... the env executes base_t + out (clipped); executed_t = the offset that was executed ...
        agent.observe(vec_t, executed_t, vec_t+1, scale_t, scale_t+1)
        metrics = agent.update(step)                                        # per-step learning (may do nothing)
    metrics |= agent.end_episode(ot_rewards)                                # (T,) raw OT rewards of the episode

An agent owns its context (what it computes from the first observation), its buffer and its settings; the trainer
knows none of them. The trainer hands ``end_episode`` the raw OT rewards; the run's reward scale
(:class:`RewardScale`, learner-audit B2) is shared through :class:`LearnerSetup`. ``policy_state()`` is the part
needed to act (weights, fitted models), saved in the run's ``policy.pt`` and loaded by
:func:`tavi.learner.policy.load_policy` through the learner's ``from_policy_state``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass
class EpisodeStart:
    """The first observation of an episode: the env's observation dict (``image`` (H, W, 3) uint8, ``tactile``
    (15, 4, 4, 3) N, ``hand_joints`` (16,) rad, ``arm_pose`` (7,)) and the policy input vector made from it."""

    obs: dict
    vec: np.ndarray


@dataclass
class LearnerSetup:
    """What a learner may know about the run when it is built (all saved with the run's policy).

    Attributes:
        obs_dim: length of the policy input vector.
        mask: (23,) 0/1 offset mask of the run (the task's, or ``residual_dims``); each learner moves a part of it.
        seed: the run's seed.
        steps: the run's env-step budget (buffer sizes).
        demo_first_image: (H, W, 3) uint8 first image of the expert demonstration.
        camera: the env camera's calibration (``tavi.envs.scene.CameraConfig`` as a dict), or None.
        object_height: height (m) of the moved object's centre above the table (task config).
        arm_offset_scale: metres per actor unit of the arm position offsets (task config).
        reward_scale: the run's OT reward scale (owned by the trainer; learners that need scaled rewards read it).
        demo_touch: (T,) the demonstration's total pad normal force (N) in the observation of each step, or None.
        tactile_slice: (start, stop) of the raw per-pad (x, y, z) force sums in the policy input, or None (no
            tactile input, or an encoded one).
        grip_direction: (16,) the task's squeeze direction in joint space (``Task.grip_direction``), or None.
        tactile_stats: (mean, std), each (stop - start,), of the normalisation of that tactile block (the policy
            input holds ``(raw - mean) / std``, clipped), or None: how a learner reads forces in newtons back.
        demo_wrist: (first images (N, H, W, 3) uint8, wrist offsets (N, 2) in actor units) of the run's
            demonstrations besides the expert's: each one's wrist x, y target at its first touch less the expert
            demonstration's at its own; None without such demonstrations.
    """

    obs_dim: int
    mask: np.ndarray
    seed: int = 0
    steps: int = 10_000
    demo_first_image: np.ndarray | None = None
    camera: dict | None = None
    object_height: float = 0.0
    arm_offset_scale: float = 1.0
    reward_scale: "RewardScale | None" = None
    demo_touch: np.ndarray | None = None
    tactile_slice: tuple[int, int] | None = None
    grip_direction: np.ndarray | None = None
    tactile_stats: tuple[np.ndarray, np.ndarray] | None = None
    demo_wrist: tuple[np.ndarray, np.ndarray] | None = None


@runtime_checkable
class Agent(Protocol):
    """A learner. Actions are in actor units: (23,) in [-1, 1], zero outside the agent's ``mask``."""

    mask: np.ndarray  # (23,) the dims this agent moves

    def episode_start(self, start: EpisodeStart, train: bool) -> None: ...

    def act(self, vec: np.ndarray, step: int, eval_mode: bool = False,
            scale: np.ndarray | None = None) -> np.ndarray: ...

    def observe(self, vec: np.ndarray, executed: np.ndarray, next_vec: np.ndarray, scale: np.ndarray,
                next_scale: np.ndarray) -> None: ...

    def update(self, step: int) -> dict[str, float]: ...

    def end_episode(self, rewards: np.ndarray) -> dict[str, float]: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...

    def policy_state(self) -> dict[str, Any]: ...


class ActingAgent(Protocol):
    """What a loaded policy needs of an agent: ``episode_start`` and ``act`` in evaluation mode."""

    def episode_start(self, start: EpisodeStart, train: bool) -> None: ...

    def act(self, vec: np.ndarray, step: int, eval_mode: bool = True,
            scale: np.ndarray | None = None) -> np.ndarray: ...


class RewardScale:
    """The OT reward's scale: ``target_sum / mean |raw return|`` of the first ``episodes`` episodes, then frozen
    (rewards of a typical early episode sum to ``-target_sum``). Before any episode the scale is 1."""

    def __init__(self, episodes: int = 5, target_sum: float = 10.0):
        self.episodes, self.target_sum = episodes, target_sum
        self.returns: list[float] = []

    @property
    def value(self) -> float:
        if not self.returns:
            return 1.0
        m = float(np.mean(np.abs(self.returns)))
        return self.target_sum / m if m > 1e-12 else 1.0

    @property
    def frozen(self) -> bool:
        return len(self.returns) >= self.episodes

    def observe(self, raw_return: float) -> None:
        if not self.frozen:
            self.returns.append(float(raw_return))

    def state_dict(self) -> dict:
        return {"returns": list(self.returns)}

    def load_state_dict(self, s: dict) -> None:
        self.returns = [float(r) for r in s["returns"]]
