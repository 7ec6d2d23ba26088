"""A new task's bars (issue 14 §2): open-loop replay and privileged expert on the evaluation conditions and on
random conditions, and a random-action soak (MuJoCo warnings, joint limits).

Usage (results go to docs/tasks.md):

    MUJOCO_GL=egl PYTHONPATH=src nice -n 10 python -m tavi.bench.expert_bars --task eraser_turning
    MUJOCO_GL=egl PYTHONPATH=src nice -n 10 python -m tavi.bench.expert_bars --task eraser_turning --soak 100000

The demonstration is the expert's episode at the nominal placement and physics (seed 0), as for every task;
the random conditions are drawn with ``--seed`` (default 100) from the regime's distribution.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

import numpy as np

log = logging.getLogger("expert_bars")


def _outcomes(res) -> dict:
    return {"successes": res.successes, "episodes": res.episodes,
            "outcomes": "".join("S" if r["success"] else ("B" if r["broken"] else "-") for r in res.per_episode)}


def bars(task: str, variation: str = "full", seed: int = 100, episodes: int = 20) -> dict:
    """Open-loop replay of the nominal demonstration and the privileged expert on the regime's 10 evaluation
    conditions and on ``episodes`` random conditions of ``seed``."""
    from tavi.envs import TaviEnv
    from tavi.evaluation import ExpertPolicy, OpenLoopPolicy, evaluate, run_episode
    from tavi.tasks.touch import PrivilegedExpertPolicy

    env = TaviEnv(task, render_image=False, variation=variation)
    demo = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
    out: dict = {"task": task, "variation": variation, "date": time.strftime("%Y-%m-%d"),
                 "demo_success": demo.success}
    t0 = time.time()
    for name, policy in (("openloop", OpenLoopPolicy(np.asarray(demo.actions))),
                         ("privileged_expert", PrivilegedExpertPolicy(env))):
        out[f"{name}_eval"] = _outcomes(evaluate(env, policy, placements="eval")[0])
        out[f"{name}_random"] = _outcomes(evaluate(env, policy, placements="random", seed=seed,
                                                   episodes=episodes)[0])
    out["seconds"] = round(time.time() - t0, 1)
    env.close()
    return out


def soak(task: str, steps: int, seed: int = 0) -> dict:
    """``steps`` uniformly random actions (episodes reset at truncation): the worst joint-limit violation (rad),
    the largest |joint angle| and MuJoCo's warning counts."""
    from tavi._mujoco import mujoco
    from tavi.envs import TaviEnv
    from tavi.robot.allegro import JOINT_HIGH, JOINT_LOW

    env = TaviEnv(task, render_image=False)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    worst, largest, warned = 0.0, 0.0, {}

    def collect():
        for i in range(len(env.data.warning)):
            n = int(env.data.warning[i].number)
            if n:
                k = mujoco.mjtWarning(i).name
                warned[k] = warned.get(k, 0) + n

    t0 = time.time()
    for _ in range(steps):
        obs, _, _, truncated, _ = env.step(rng.uniform(env.action_space.low, env.action_space.high))
        q = obs["hand_joints"]
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(obs["tactile"]))):
            warned["non_finite_observation"] = warned.get("non_finite_observation", 0) + 1
        worst = max(worst, float(np.max(np.maximum(q - JOINT_HIGH, JOINT_LOW - q))))
        largest = max(largest, float(np.max(np.abs(q))))
        if truncated:
            collect()
            env.reset()
    collect()
    env.close()
    return {"task": task, "steps": steps, "worst_violation_rad": round(worst, 4),
            "max_abs_joint_rad": round(largest, 4),
            "warnings": warned, "seconds": round(time.time() - t0, 1)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True)
    p.add_argument("--variation", default="full", choices=["physics", "full"])
    p.add_argument("--seed", type=int, default=100, help="seed of the random conditions")
    p.add_argument("--episodes", type=int, default=20, help="number of random conditions")
    p.add_argument("--soak", type=int, default=0, metavar="STEPS", help="run only a random-action soak of STEPS")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    res = soak(args.task, args.soak) if args.soak else bars(args.task, args.variation, args.seed, args.episodes)
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
