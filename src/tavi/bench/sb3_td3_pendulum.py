"""Reference point for `tavi bench learner`: Stable-Baselines3's TD3 with default settings on Pendulum-v1.

Not a dependency of the project: `pip install stable-baselines3` into the venv first. Prints one JSON object.
Usage: python -m tavi.bench.sb3_td3_pendulum [--steps 20000] [--seed 0]
"""

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.monitor import Monitor

p = argparse.ArgumentParser()
p.add_argument("--steps", type=int, default=20_000)
p.add_argument("--seed", type=int, default=0)
args = p.parse_args()
torch.set_num_threads(1)
env = Monitor(gym.make("Pendulum-v1"))
model = TD3("MlpPolicy", env, seed=args.seed, device="cpu")
t0 = time.perf_counter()
model.learn(total_timesteps=args.steps)
wall = time.perf_counter() - t0
returns = env.get_episode_rewards()
print(json.dumps({"algo": "sb3-td3-default", "env": "Pendulum-v1", "steps": args.steps,
                  "mean_return": float(np.mean(returns[-10:])), "wall_s": round(wall, 1),
                  "steps_per_s": round(args.steps / wall, 1)}))
