"""Simulation throughput: full env steps (84x84 image + tactile) and raw physics steps, on one core."""

from __future__ import annotations

import platform
import resource
import time

import numpy as np

from .._mujoco import mujoco
from ..envs import TaviEnv
from ..evaluation.policies import ExpertPolicy
from ..tasks import ORIGINAL_OBJECT, make_task


def _time_episodes(env: TaviEnv, episodes: int) -> tuple[int, float]:
    expert = ExpertPolicy(env.task)
    n_steps, elapsed = 0, 0.0
    for ep in range(episodes + 1):  # the first episode warms up the renderer and is not timed
        obs, info = env.reset(seed=ep, options={"placement": env.config.nominal})
        expert.reset(info["placement"])
        t0 = time.perf_counter()
        for k in range(env.config.episode_length):
            obs, *_ = env.step(expert.act(obs, k))
        if ep > 0:
            elapsed += time.perf_counter() - t0
            n_steps += env.config.episode_length
    return n_steps, elapsed


def bench_sim(task: str = "sponge_flipping", episodes: int = 3, image_size: int = 84,
              object: str = ORIGINAL_OBJECT) -> dict:
    """Time the expert's episodes in the full env (image + tactile), the env without rendering, and the same
    model's bare ``mj_step``, with ``object`` (one of the task's objects) in the scene. MuJoCo runs
    single-threaded, so all figures are for one core."""
    blind = TaviEnv(make_task(task, object=object), render_image=False)
    n_blind, t_blind = _time_episodes(blind, episodes)
    blind.close()
    env = TaviEnv(make_task(task, object=object), image_size=image_size)
    n_steps, elapsed = _time_episodes(env, episodes)
    env_sps = n_steps / elapsed

    # Bare physics at the state the expert left (contacts present), sensors on.
    m, d = env.model, env.data
    n_phys = 20000
    t0 = time.perf_counter()
    mujoco.mj_step(m, d, nstep=n_phys)
    phys_sps = n_phys / (time.perf_counter() - t0)
    env.close()
    return {
        "task": task,
        "object": object,
        "image_size": image_size,
        "env_steps": n_steps,
        "env_steps_per_s": round(env_sps, 1),
        "env_steps_per_s_no_image": round(n_blind / t_blind, 1),
        "physics_steps_per_s": round(phys_sps, 1),
        "realtime_factor": round(env_sps / 10.0, 1),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "machine": f"{platform.machine()} {platform.processor() or ''} python {platform.python_version()}".strip(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
    }
