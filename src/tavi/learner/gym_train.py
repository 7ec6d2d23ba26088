"""Train the DrQ-v2 learner on any Gymnasium env with Box observations and actions (an outside check)."""

from __future__ import annotations

import logging
import time
from dataclasses import replace

import gymnasium as gym
import numpy as np
import torch

from .drqv2 import DrQv2Agent, DrQv2Config, ReplayBuffer

log = logging.getLogger(__name__)

#: Settings for small classic-control tasks: the paper's update rule but faster learning rates and every-step
#: critic updates, since these tasks have dense rewards and no frozen-encoder features.
CLASSIC_CONTROL = DrQv2Config(lr=1e-3, hidden_dim=256, feature_dim=64, critic_every=1, actor_every=2,
                              target_every=2, tau=0.005, nstep=3, seed_steps=1000, ou_steps=1000,
                              ou_sigma=3.0, std_start=0.3, std_end=0.1, std_steps=10000, std_clip=0.3,
                              buffer_size=100_000)


def train_gym(env_id: str = "Pendulum-v1", steps: int = 20_000, config: DrQv2Config = CLASSIC_CONTROL,
              seed: int = 0, device: str | None = None) -> dict:
    """Train for ``steps`` env steps; returns episode returns, ``mean_return`` of the last 10 episodes, timing."""
    env = gym.make(env_id)
    if not isinstance(env.observation_space, gym.spaces.Box) or not isinstance(env.action_space, gym.spaces.Box):
        raise ValueError(f"{env_id}: train_gym needs Box observation and action spaces")
    obs_dim, act_dim = int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape))
    low, high = env.action_space.low, env.action_space.high
    config = replace(config, buffer_size=min(config.buffer_size, steps))
    agent = DrQv2Agent(obs_dim, act_dim, config, device=device, seed=seed, with_buffer=False)
    buf = ReplayBuffer(obs_dim, act_dim, config.buffer_size, config.nstep, config.discount)
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    returns: list[float] = []
    t0 = time.perf_counter()
    step, episode = 0, 0
    while step < steps:
        obs, _ = env.reset(seed=seed + episode)
        agent.episode_start()
        ep_obs, ep_act, ep_rew = [obs.reshape(-1)], [], []
        done = terminated = False
        while not done and step < steps:
            a = agent.act(obs.reshape(-1), step)
            obs, r, terminated, truncated, _ = env.step(low + (a + 1.0) * 0.5 * (high - low))
            done = terminated or truncated
            ep_obs.append(obs.reshape(-1))
            ep_act.append(a)
            ep_rew.append(r)
            step += 1
            if step >= config.seed_steps and len(buf) >= config.batch_size:
                agent.learn(buf.sample(config.batch_size, rng), step)
        # episodes enter the buffer when they end (as in TAVI, whose rewards are computed at the end)
        buf.add_episode(np.array(ep_obs), np.array(ep_act), np.array(ep_rew), bool(terminated))
        returns.append(float(np.sum(ep_rew)))
        episode += 1
        log.info("episode %d step %d return %.1f", episode, step, returns[-1])
    env.close()
    wall = time.perf_counter() - t0
    return {"env": env_id, "steps": steps, "episodes": len(returns), "mean_return": float(np.mean(returns[-10:])),
            "returns": returns, "wall_s": round(wall, 1), "steps_per_s": round(steps / wall, 1),
            "device": str(agent.device)}
