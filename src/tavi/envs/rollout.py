"""Rollouts: a policy acting in a :class:`~tavi.envs.TaviEnv` episode, the scripted expert and open-loop replay.

Used by data recording, encoder data, the trainer and evaluation alike (they all import it from here).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..tasks import Condition, Physics, Placement, Task
from ..tasks.base import ACTION_DIM
from .scene import CONTROL_HZ

if TYPE_CHECKING:
    from .dexterous_env import TaviEnv


class Policy(Protocol):
    """Anything that acts in a :class:`~tavi.envs.TaviEnv` episode."""

    name: str

    def reset(self, placement: Placement) -> None: ...

    def act(self, obs: dict, step: int) -> np.ndarray: ...


class ExpertPolicy:
    """The task's scripted expert. It knows the object placement (privileged information)."""

    name = "expert"

    def __init__(self, task: Task):
        self.task = task
        self._plan = None

    def reset(self, placement: Placement) -> None:
        self._plan = task_plan = self.task.expert(placement)
        self.duration = float(task_plan.times[-1])

    def act(self, obs: dict, step: int) -> np.ndarray:
        # The action of step k is the target for the end of its control period.
        return self._plan.action((step + 1) / CONTROL_HZ)


class OpenLoopPolicy:
    """The paper's base policy: replay the expert demonstration's actions in sequence, whatever happens.

    Past the end of the demonstration it holds the last action.
    """

    name = "openloop"

    def __init__(self, actions: np.ndarray):
        a = np.asarray(actions, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != ACTION_DIM or len(a) == 0:
            raise ValueError(f"open-loop actions must have shape (T, {ACTION_DIM}) with T > 0, got {a.shape}")
        self.actions = a

    def reset(self, placement: Placement) -> None:
        pass

    def act(self, obs: dict, step: int) -> np.ndarray:
        return self.actions[min(step, len(self.actions) - 1)].copy()


@dataclass
class Episode:
    """One rollout. ``frames`` are only kept when asked for (videos)."""

    placement: Placement
    success: bool
    steps: int
    broken: bool = False
    physics: Physics | None = None
    observations: list[dict] = field(default_factory=list, repr=False)
    actions: list[np.ndarray] = field(default_factory=list, repr=False)
    frames: list[np.ndarray] = field(default_factory=list, repr=False)


def run_episode(
    env: TaviEnv,
    policy: Policy,
    placement: Placement | None = None,
    seed: int | None = None,
    record: bool = False,
    video: bool = False,
    condition: Condition | None = None,
    final_frame: bool = False,
) -> Episode:
    """Roll ``policy`` out for one full episode; success is the task's test at the last step.

    ``condition`` (placement and hidden physics) takes precedence over ``placement`` (which runs at the task's
    nominal physics); with neither, the environment samples a condition from ``seed``. ``video`` keeps a rendered
    frame of every step in ``frames``; ``final_frame`` (without ``video``) only the last one."""
    options = {"condition": condition} if condition is not None else {"placement": placement}
    obs, info = env.reset(seed=seed, options=options)
    policy.reset(info["placement"])
    ep = Episode(placement=info["requested_placement"], success=False, steps=0, physics=env.condition.physics)
    if record:
        ep.observations.append(obs)
    if video:
        ep.frames.append(env.render())
    truncated, step = False, 0
    while not truncated:
        action = policy.act(obs, step)
        obs, _, _, truncated, info = env.step(action)
        step += 1
        if record:
            ep.observations.append(obs)
            ep.actions.append(env.target)
        if video:
            ep.frames.append(env.render())
    if final_frame and not video:
        ep.frames.append(env.render())
    ep.success, ep.steps, ep.broken = bool(info["success"]), step, bool(info.get("broken", False))
    return ep
