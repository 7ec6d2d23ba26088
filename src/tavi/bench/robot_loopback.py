"""What the networked robot costs: per-step time over ZeroMQ on loopback vs in-process.

Two measurements, each against a server in a separate process on 127.0.0.1:

* ``transport``: the bare cost of one env step's two requests (``command``, then ``observe`` with an 84² image
  and the tactile, joint and arm arrays), against a server whose robot does no physics (it answers a fixed
  observation). Reported as the median and 10th percentile over ``--calls`` steps, in ms per step.
* ``episodes``: the scripted expert's episodes with ``TaviEnv`` (reference), ``RobotEnv(SimRobot)`` in-process and
  ``RobotEnv(RemoteRobot)`` against ``tavi robot serve --sim``. The three run interleaved, one episode each in
  turn, and each figure is the median over the episodes, so that a load change on the machine hits all three.

Prints one JSON object. Usage::

    python -m tavi.bench.robot_loopback --task peg_insertion --episodes 5 --calls 2000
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

import numpy as np


class NullRobot:
    """Answers a fixed observation of the real shapes; commands do nothing."""

    def __init__(self, image_size: int = 84):
        from tavi.envs.robot import RobotInfo

        self.info = RobotInfo(name="null", image_size=(image_size, image_size), control_hz=10.0,
                              action_low=tuple([-1.0] * 23), action_high=tuple([1.0] * 23),
                              home_action=tuple([0.0] * 19 + [1.0, 0.0, 0.0, 0.0]))
        rng = np.random.default_rng(0)
        self._image = rng.integers(0, 255, (image_size, image_size, 3), dtype=np.uint8)
        self._tactile = rng.normal(size=(15, 4, 4, 3)).astype(np.float32)

    def observe(self):
        from tavi.envs.robot import Observation

        return Observation(self._image, self._tactile, np.zeros(16, np.float32), np.zeros(7, np.float32))

    def command(self, action):
        pass

    def home(self):
        pass


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(code: str) -> subprocess.Popen:
    src = Path(__file__).resolve().parents[1] / "src"
    env = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    return subprocess.Popen([sys.executable, "-c", code], env=env, cwd=Path(__file__).resolve().parent)


def _connect(port: int, server: subprocess.Popen):
    from tavi.envs.remote import RemoteRobot
    from tavi.envs.robot import RobotTimeout

    deadline = time.monotonic() + 120
    while True:
        try:
            remote = RemoteRobot(f"tcp://127.0.0.1:{port}", timeout=1.0)
            remote.timeout = 30.0
            return remote
        except RobotTimeout:
            if time.monotonic() > deadline or server.poll() is not None:
                raise SystemExit("the robot server did not start") from None


def transport(calls: int, image_size: int) -> dict:
    port = _free_port()
    server = _start(f"import robot_loopback as b; from tavi.envs.remote import serve; "
                    f"serve(b.NullRobot({image_size}), {port})")
    try:
        remote = _connect(port, server)
        action = np.zeros(23)
        times = []
        for _ in range(calls + 50):
            t0 = time.perf_counter()
            remote.command(action)
            remote.observe()
            times.append(time.perf_counter() - t0)
        remote.close()
        t = np.array(times[50:]) * 1000
        return {"transport_ms_per_step_median": round(float(np.median(t)), 3),
                "transport_ms_per_step_p10": round(float(np.percentile(t, 10)), 3)}
    finally:
        server.kill()
        server.wait(10)


def _episode(env, policy, seed: int) -> tuple[int, float]:
    obs, info = env.reset(seed=seed, options={"placement": env.config.nominal})
    policy.reset(info["placement"])
    t0 = time.perf_counter()
    for k in range(env.config.episode_length):
        obs, *_ = env.step(policy.act(obs, k))
    return env.config.episode_length, time.perf_counter() - t0


def episodes(task: str, n: int, image_size: int) -> dict:
    from tavi.envs import TaviEnv
    from tavi.envs.robot import RobotEnv, SimRobot
    from tavi.evaluation import ExpertPolicy

    port = _free_port()
    server = _start(f"from tavi.envs.robot_cli import serve_sim; serve_sim({task!r}, {port}, "
                    f"image_size={image_size})")
    try:
        envs = {"tavi_env": TaviEnv(task, image_size=image_size),
                "in_process": RobotEnv(SimRobot(task, image_size=image_size), task),
                "loopback": RobotEnv(_connect(port, server), task)}
        policy = ExpertPolicy(envs["tavi_env"].task)
        per_step = {k: [] for k in envs}
        for ep in range(n + 1):  # the first round warms up (renderers, sockets) and is not counted
            for name, env in envs.items():
                steps, t = _episode(env, policy, ep)
                if ep > 0:
                    per_step[name].append(1000 * t / steps)
        for env in envs.values():
            env.close()
        med = {k: float(np.median(v)) for k, v in per_step.items()}
        out = {f"{k}_ms_per_step": round(v, 3) for k, v in med.items()}
        out.update({f"{k}_steps_per_s": round(1000 / v, 1) for k, v in med.items()})
        out["in_process_overhead_ms_per_step"] = round(med["in_process"] - med["tavi_env"], 3)
        out["loopback_overhead_ms_per_step"] = round(med["loopback"] - med["tavi_env"], 3)
        out["loopback_wall_time_ratio"] = round(med["loopback"] / med["tavi_env"], 3)
        return out
    finally:
        server.kill()
        server.wait(10)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="peg_insertion")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--calls", type=int, default=2000, help="transport: steps timed")
    p.add_argument("--image-size", type=int, default=84)
    args = p.parse_args()
    res = {"task": args.task, "image_size": args.image_size, "episodes": args.episodes, "calls": args.calls}
    res.update(transport(args.calls, args.image_size))
    res.update(episodes(args.task, args.episodes, args.image_size))
    print(json.dumps(res))


if __name__ == "__main__":
    main()
