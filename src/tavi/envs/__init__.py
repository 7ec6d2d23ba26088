"""Gymnasium environments of the paper's tasks; ids ``tavi/SpongeFlipping-v0`` and ``tavi/PegInsertion-v0``."""

from __future__ import annotations

import gymnasium as gym

from .dexterous_env import TaviEnv

ENV_IDS = {"sponge_flipping": "tavi/SpongeFlipping-v0", "peg_insertion": "tavi/PegInsertion-v0"}


def register_envs() -> None:
    for task, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="tavi.envs.dexterous_env:TaviEnv", kwargs={"task": task})


register_envs()

__all__ = ["ENV_IDS", "TaviEnv", "register_envs"]
