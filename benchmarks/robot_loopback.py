"""What the networked robot costs: env steps per second in-process vs over ZeroMQ on loopback.

Runs the scripted expert's episodes three ways, each through :class:`~tavi.envs.robot.RobotEnv` (so the safety
layer is in all three): ``TaviEnv`` directly (the reference), ``RobotEnv(SimRobot)`` in-process, and
``RobotEnv(RemoteRobot)`` against a ``tavi robot serve --sim`` server in a separate process on 127.0.0.1. It
prints one JSON object: steps/s and the per-step overhead (ms) of each relative to ``TaviEnv``. Usage::

    python benchmarks/robot_loopback.py --task peg_insertion --episodes 5
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path


def _episodes(env, policy, episodes: int) -> tuple[int, float]:
    n, elapsed = 0, 0.0
    for ep in range(episodes + 1):  # the first episode warms up (renderer, sockets) and is not timed
        obs, info = env.reset(seed=ep, options={"placement": env.config.nominal})
        policy.reset(info["placement"])
        t0 = time.perf_counter()
        for k in range(env.config.episode_length):
            obs, *_ = env.step(policy.act(obs, k))
        if ep > 0:
            elapsed += time.perf_counter() - t0
            n += env.config.episode_length
    return n, elapsed


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="peg_insertion")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--image-size", type=int, default=84)
    args = p.parse_args()

    from tavi.envs import TaviEnv
    from tavi.envs.remote import RemoteRobot
    from tavi.envs.robot import RobotEnv, RobotTimeout, SimRobot
    from tavi.evaluation import ExpertPolicy

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    src = Path(__file__).resolve().parents[1] / "src"
    env_vars = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    code = (f"from tavi.envs.robot_cli import serve_sim; "
            f"serve_sim({args.task!r}, {port}, image_size={args.image_size})")
    server = subprocess.Popen([sys.executable, "-c", code], env=env_vars)
    try:
        res = {"task": args.task, "image_size": args.image_size, "episodes": args.episodes}
        env = TaviEnv(args.task, image_size=args.image_size)
        policy = ExpertPolicy(env.task)
        n, t = _episodes(env, policy, args.episodes)
        env.close()
        res["tavi_env_steps_per_s"] = round(n / t, 1)
        base_ms = 1000 * t / n

        env = RobotEnv(SimRobot(args.task, image_size=args.image_size), args.task)
        n, t = _episodes(env, policy, args.episodes)
        env.close()
        res["in_process_steps_per_s"] = round(n / t, 1)
        res["in_process_overhead_ms_per_step"] = round(1000 * t / n - base_ms, 3)

        deadline = time.monotonic() + 120
        while True:
            try:
                remote = RemoteRobot(f"tcp://127.0.0.1:{port}", timeout=1.0)
                break
            except RobotTimeout:
                if time.monotonic() > deadline or server.poll() is not None:
                    raise SystemExit("the robot server did not start")
        remote.timeout = 30.0
        env = RobotEnv(remote, args.task)
        n, t = _episodes(env, policy, args.episodes)
        env.close()
        res["loopback_steps_per_s"] = round(n / t, 1)
        res["loopback_overhead_ms_per_step"] = round(1000 * t / n - base_ms, 3)
        res["loopback_wall_time_ratio"] = round(res["tavi_env_steps_per_s"] / res["loopback_steps_per_s"], 3)
        print(json.dumps(res))
    finally:
        server.kill()
        server.wait(10)


if __name__ == "__main__":
    main()
