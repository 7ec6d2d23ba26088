"""A task's bars (issue 14 §2): the privileged expert and the open-loop replay of the nominal demonstration on the
regime's 10 evaluation conditions and on random ones, and a random-action soak (MuJoCo warnings, joint limits).

    MUJOCO_GL=egl PYTHONPATH=src nice -n 10 python -m tavi.bench.task_bars --task bowl_unstacking
    MUJOCO_GL=egl PYTHONPATH=src nice -n 10 python -m tavi.bench.task_bars --task bowl_unstacking --soak 100000

Outcome strings: ``S`` success, ``B`` broken, ``-`` any other failure. Speed: ``tavi bench sim --task T``.
"""

from __future__ import annotations

import argparse
import json
import logging
import time

import numpy as np

from .._mujoco import mujoco

log = logging.getLogger(__name__)


def _outcomes(res) -> str:
    return "".join("S" if r["success"] else ("B" if r.get("broken") else "-") for r in res.per_episode)


def expert_and_replay(task: str, variation: str, random_seed: int = 100, random_episodes: int = 20) -> dict:
    """Privileged expert and open-loop replay on the 10 evaluation conditions (seed 0) and on ``random_episodes``
    random conditions of ``random_seed``, in the ``variation`` regime."""
    from ..envs import TaviEnv
    from ..evaluation import ExpertPolicy, OpenLoopPolicy, evaluate, run_episode
    from ..tasks import make_task
    from ..tasks.touch import PrivilegedExpertPolicy

    env = TaviEnv(make_task(task, variation=variation), render_image=False)
    try:
        demo = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0, record=True)
        replay = OpenLoopPolicy(np.asarray(demo.actions))
        out = {"task": task, "variation": variation, "demo_success": bool(demo.success)}
        for placements, seed, n in (("eval", 0, 10), ("random", random_seed, random_episodes)):
            e, _ = evaluate(env, PrivilegedExpertPolicy(env), placements=placements, seed=seed, episodes=n)
            r, _ = evaluate(env, replay, placements=placements, seed=seed, episodes=n)
            out[placements] = {"seed": seed, "episodes": n,
                               "expert": e.successes, "expert_outcomes": _outcomes(e),
                               "replay": r.successes, "replay_outcomes": _outcomes(r)}
        return out
    finally:
        env.close()


def _warnings(data) -> dict[str, int]:
    return {mujoco.mjtWarning(i).name: int(data.warning[i].number) for i in range(len(data.warning))
            if data.warning[i].number}


def soak(task: str, steps: int = 100_000, seed: int = 0, arm=None, log_every: int = 10_000) -> dict:
    """``steps`` uniformly random actions (episodes reset at truncation): MuJoCo warnings, the largest joint-limit
    violation (rad, and the joint), the largest |joint angle| (rad; the observation bound is π), the steps with a
    violation over 0.1 rad, and the share of steps in which the wrist's speed cap bound. ``arm``: the env's
    :class:`~tavi.robot.model.ArmConfig` (default its defaults). The running totals are logged (INFO) every
    ``log_every`` steps, so that a run cut short still reports."""
    from ..envs import TaviEnv
    from ..robot.allegro import JOINT_HIGH, JOINT_LOW, JOINT_NAMES

    env = TaviEnv(task, render_image=False, arm=arm)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    try:
        env.reset(seed=seed)
        worst, worst_joint, largest, over, capped, warned = 0.0, None, 0.0, 0, 0, {}
        for i in range(steps):
            obs, _, _, truncated, _ = env.step(rng.uniform(env.action_space.low, env.action_space.high))
            q = obs["hand_joints"]
            excess = np.maximum(q - JOINT_HIGH, JOINT_LOW - q)
            j = int(np.argmax(excess))
            if excess[j] > worst:
                worst, worst_joint = float(excess[j]), JOINT_NAMES[j]
            over += int(excess[j] > 0.1)
            largest = max(largest, float(np.max(np.abs(q))))
            if truncated:
                for k, v in _warnings(env.data).items():  # a reset clears the counters
                    warned[k] = warned.get(k, 0) + v
                capped += env.wrist_capped_steps
                env.reset()
            if log_every and (i + 1) % log_every == 0:
                log.info("%s soak step %d: worst %.4f rad (%s), largest |q| %.4f rad, %d steps over 0.1 rad, "
                         "warnings %s, %.0f s", task, i + 1, worst, worst_joint, largest, over, warned,
                         time.perf_counter() - t0)
        for k, v in _warnings(env.data).items():
            warned[k] = warned.get(k, 0) + v
        capped += env.wrist_capped_steps
    finally:
        env.close()
    return {"task": task, "steps": steps, "seed": seed, "warnings": warned,
            "worst_limit_violation_rad": round(worst, 4), "worst_joint": worst_joint,
            "largest_abs_joint_rad": round(largest, 4), "steps_over_0.1_rad": over,
            "wrist_capped_share": round(capped / steps, 4),
            "max_wrist_speed": env.arm.max_wrist_speed, "max_wrist_turn_rate": round(env.arm.max_wrist_turn_rate, 4),
            "wall_s": round(time.perf_counter() - t0, 1)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True)
    p.add_argument("--variations", nargs="+", default=["physics", "full"], choices=["physics", "full"])
    p.add_argument("--random-seed", type=int, default=100)
    p.add_argument("--random-episodes", type=int, default=20)
    p.add_argument("--soak", type=int, default=0, metavar="STEPS",
                   help="run only a random-action soak of this many steps")
    p.add_argument("--seed", type=int, default=0, help="the soak's seed")
    p.add_argument("--max-wrist-speed", type=float, default=None, metavar="M_PER_S",
                   help="the soak env's wrist speed cap (default ArmConfig's)")
    p.add_argument("--max-wrist-turn-rate", type=float, default=None, metavar="RAD_PER_S",
                   help="the soak env's wrist turn-rate cap (default ArmConfig's)")
    p.add_argument("--out", default=None, help="JSON file for the results")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.soak else logging.WARNING, format="%(message)s")
    if args.soak:
        from ..robot.model import ArmConfig

        caps = {k: v for k, v in (("max_wrist_speed", args.max_wrist_speed),
                                  ("max_wrist_turn_rate", args.max_wrist_turn_rate)) if v is not None}
        try:
            arm = ArmConfig(**caps)
        except ValueError as e:
            p.error(str(e))
        res = soak(args.task, args.soak, seed=args.seed, arm=arm)
        print(json.dumps(res))
    else:
        res = []
        for v in args.variations:
            r = expert_and_replay(args.task, v, args.random_seed, args.random_episodes)
            res.append(r)
            for k in ("eval", "random"):
                x = r[k]
                print(f"{args.task} {v} {k} (seed {x['seed']}, {x['episodes']}): expert {x['expert']}/{x['episodes']} "
                      f"{x['expert_outcomes']}  replay {x['replay']}/{x['episodes']} {x['replay_outcomes']}", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
