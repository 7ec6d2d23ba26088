"""Training through a served robot: the same run in process and over ZeroMQ loopback, and what saving every
episode as a tavi-demo file costs.

For ``--repeats`` rounds, three runs of ``tavi train``'s trainer with the same settings and seed, in turn (so that
a load change on the machine hits all three):

* ``in_process``: the simulated robot in this process (the default, episodes saved);
* ``loopback``: ``--robot tcp://127.0.0.1:PORT`` against ``tavi robot serve --sim`` in another process (started
  once, before the timings);
* ``no_episode_files``: in process with ``save_episodes`` off.

Each run trains ``--episodes`` episodes of ``--task`` with the default learner and an untrained small image encoder
(84 px, 16-d: the encoder's weights do not change the cost). Reported: wall time per run (trainer construction with
the demo recording, and training), the loopback / in-process ratio, whether the loopback run's history (rewards,
successes, placements, learner metrics) and policy weights are bit-identical to the in-process run's, the successes,
and the episode files' cost (seconds per episode, from the timed writes, and bytes per file).

Prints one JSON object. Usage::

    python -m tavi.bench.robot_train --task peg_insertion --episodes 5 --repeats 2
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_server(task: str, port: int, cwd: str) -> subprocess.Popen:
    from tavi.envs.remote import RemoteRobot
    from tavi.envs.robot import RobotTimeout

    src = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    code = "import sys; from tavi.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", code, "robot", "serve", "--sim", "--task", task, "--port",
                             str(port)], env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while True:
        try:
            RemoteRobot(f"tcp://127.0.0.1:{port}", timeout=1.0).close()
            return proc
        except RobotTimeout:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("the robot server did not start") from None


def _weights(run_dir: Path) -> dict:
    import torch

    return torch.load(run_dir / "policy.pt", weights_only=True)["agent"]


def _equal(a, b) -> bool:
    import torch

    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    return a == b


def bench_robot_train(task: str = "peg_insertion", episodes: int = 5, repeats: int = 2, seed: int = 0) -> dict:
    import torch

    from tavi.encoders.encoder import Encoder, save_encoder
    from tavi.learner import trainer as trainer_mod
    from tavi.learner.config import TrainConfig
    from tavi.learner.trainer import train_tavi
    from tavi.tasks import make_task

    steps = episodes * make_task(task).config.episode_length
    tmp = tempfile.mkdtemp(prefix="tavi_bench_robot_train_")
    torch.manual_seed(0)
    enc = str(Path(tmp) / "image.pt")
    save_encoder(Encoder({"modality": "image", "backbone": "small_cnn", "image_size": 84, "out_dim": 16}), enc)
    port = _free_port()
    server = _start_server(task, port, tmp)

    write_s: list[float] = []
    save = trainer_mod.TaviTrainer.save_episode

    def timed_save(self, ep, record):
        t = time.perf_counter()
        out = save(self, ep, record)
        write_s.append(time.perf_counter() - t)
        return out

    trainer_mod.TaviTrainer.save_episode = timed_save
    runs: dict[str, list[dict]] = {"in_process": [], "loopback": [], "no_episode_files": []}
    identical, sizes = [], []
    try:
        for r in range(repeats):
            dirs = {}
            for name, kw in (("in_process", {}), ("loopback", {"robot": f"tcp://127.0.0.1:{port}"}),
                             ("no_episode_files", {"save_episodes": False})):
                cfg = TrainConfig(task=task, steps=steps, seed=seed, image_encoder=enc, video_every=0, **kw)
                d = Path(tmp) / f"{name}_{r}"
                n0 = len(write_s)
                t0 = time.perf_counter()
                tr = train_tavi(cfg, d, progress=False)
                wall = time.perf_counter() - t0
                tr.env.close()
                runs[name].append({"wall_s": round(wall, 2), "successes": int(sum(h["success"] for h in tr.history)),
                                   "episodes": tr.episode, "history": tr.history,
                                   "episode_write_s": write_s[n0:]})
                dirs[name] = d
                if name != "no_episode_files":
                    sizes += [f.stat().st_size for f in (d / "episodes").iterdir()]
            a, b = runs["in_process"][-1], runs["loopback"][-1]
            identical.append(a["history"] == b["history"] and _equal(_weights(dirs["in_process"]),
                                                                     _weights(dirs["loopback"])))
    finally:
        trainer_mod.TaviTrainer.save_episode = save
        server.kill()
        server.wait(10)

    def med(name):
        return float(np.median([x["wall_s"] for x in runs[name]]))

    writes = [w for name in ("in_process", "loopback") for x in runs[name] for w in x["episode_write_s"]]
    return {
        "task": task, "episodes": episodes, "env_steps": steps, "repeats": repeats, "seed": seed,
        "learner": TrainConfig().learner, "cpu_count": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
        "wall_s": {k: [x["wall_s"] for x in v] for k, v in runs.items()},
        "loopback_over_in_process": round(med("loopback") / med("in_process"), 3),
        "loopback_over_in_process_per_round": [round(b["wall_s"] / a["wall_s"], 3)
                                                for a, b in zip(runs["in_process"], runs["loopback"])],
        "successes": {k: [x["successes"] for x in v] for k, v in runs.items()},
        "loopback_bit_identical": identical,
        "episode_file_write_s_median": round(float(np.median(writes)), 4),
        "episode_file_bytes_median": int(np.median(sizes)),
        "episode_files_over_none": round(med("in_process") / med("no_episode_files"), 3),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tavi.bench.robot_train", description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="peg_insertion")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    print(json.dumps(bench_robot_train(a.task, a.episodes, a.repeats, a.seed)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
