"""The main job (``tavi run`` / ``make run``).

For now it records the expert demonstration of a task in simulation, replays its actions open loop at the same
placement, and writes the demonstration, videos and a summary into a run directory. Later stages of the paper's
pipeline (encoders, OT reward, residual RL) plug in after the demonstration.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from .data import record_demo, save_demo, write_video
from .envs import TaviEnv
from .evaluation import OpenLoopPolicy, evaluate, run_episode
from .tasks import DEFAULT_TASK

log = logging.getLogger(__name__)


def write_json(obj, path: str | os.PathLike) -> Path:
    """Write JSON atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)
    return path


def run_main(task: str = DEFAULT_TASK, out: str | os.PathLike = "runs/default", seed: int = 0,
             evaluate_openloop: bool = True) -> dict:
    """Record the expert demo, replay it open loop, evaluate the replay at the evaluation placements."""
    t0 = time.perf_counter()
    out = Path(out)
    env = TaviEnv(task, render_mode="rgb_array")
    demo, frames = record_demo(env, seed=seed, video=True)
    demo_path = save_demo(demo, out / "demo.h5")
    write_video(frames, out / "demo.mp4")
    log.info("recorded %s demonstration: %d steps, success=%s", task, len(demo), demo.metadata["success"])

    replay_policy = OpenLoopPolicy(demo.actions)
    replay = run_episode(env, replay_policy, placement=env.config.nominal, seed=seed, video=True)
    write_video(replay.frames, out / "replay.mp4")
    log.info("open-loop replay at the demonstration's placement: success=%s", replay.success)
    summary = {
        "task": task,
        "seed": seed,
        "demo": {"path": str(demo_path), "steps": len(demo), "success": demo.metadata["success"],
                 "placement": demo.metadata["placement"]},
        "replay_success": replay.success,
        "videos": [str(out / "demo.mp4"), str(out / "replay.mp4")],
    }
    if evaluate_openloop:
        env_fast = TaviEnv(task, render_image=False)
        res, _ = evaluate(env_fast, replay_policy, placements="eval", seed=seed)
        summary["openloop_eval"] = {"episodes": res.episodes, "successes": res.successes}
        env_fast.close()
    env.close()
    summary["wall_s"] = round(time.perf_counter() - t0, 2)
    write_json(summary, out / "summary.json")
    return summary


def demo_actions(task: str, seed: int = 0) -> np.ndarray:
    """Actions of the nominal expert demonstration, recorded on the fly (no images needed)."""
    env = TaviEnv(task, render_image=False)
    demo, _ = record_demo(env, seed=seed)
    env.close()
    return demo.actions
