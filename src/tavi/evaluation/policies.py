"""Policies that can be evaluated in the simulated tasks: the scripted expert and open-loop replay."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..envs.scene import CONTROL_HZ
from ..tasks import Placement, Task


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
        if a.ndim != 2 or a.shape[1] != 23 or len(a) == 0:
            raise ValueError(f"open-loop actions must have shape (T, 23) with T > 0, got {a.shape}")
        self.actions = a

    def reset(self, placement: Placement) -> None:
        pass

    def act(self, obs: dict, step: int) -> np.ndarray:
        return self.actions[min(step, len(self.actions) - 1)].copy()
