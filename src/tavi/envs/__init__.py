"""Gymnasium environments of the registered tasks; ids ``tavi/<CamelCaseTask>-v0`` (e.g. ``tavi/SpongeFlipping-v0``,
``tavi/PegInsertion-v0``), derived from the task registry (:func:`tavi.tasks.env_id`)."""

from __future__ import annotations

import gymnasium as gym

from ..tasks import TASK_NAMES, env_id
from .dexterous_env import TaviEnv
from .robot import RobotEnv, make_env

#: Task name → Gymnasium id, for every registered task.
ENV_IDS: dict[str, str] = {name: env_id(name) for name in TASK_NAMES}


def register_envs() -> None:
    for task, eid in ENV_IDS.items():
        if eid not in gym.registry:
            gym.register(id=eid, entry_point="tavi.envs.dexterous_env:TaviEnv", kwargs={"task": task})


register_envs()

__all__ = ["ENV_IDS", "RobotEnv", "TaviEnv", "make_env", "register_envs"]
