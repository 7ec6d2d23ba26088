"""The scripted experts' largest per-step wrist motion, against the env's wrist speed caps (issue 14 §2).

    MUJOCO_GL=egl PYTHONPATH=src nice -n 10 python -m tavi.bench.wrist_motion --out /tmp/wrist_motion.json

For every task and variation regime, the privileged expert runs on the regime's 10 evaluation conditions (seed 0)
and on 20 random conditions (seed 100, as ``tavi.bench.task_bars``), and the plain expert records the nominal
demonstration (seed 0, with images). Each control step's wrist motion is
measured from where the wrist target (the mocap body) was at the start of the step to the commanded palm pose:
distance (m) and rotation angle (rad). The report gives the largest of each against the caps of
:class:`~tavi.robot.model.ArmConfig` (per control step: speed × 0.1 s), and a SHA-256 digest of every episode's
observations, so that two runs (before and after a change of the env) can be compared bit for bit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import time

import numpy as np

from .._mujoco import mujoco


def _angle(q0: np.ndarray, q1: np.ndarray) -> float:
    """Rotation angle (rad) from unit quaternion ``q0`` to ``q1`` (the short way)."""
    v = np.zeros(3)
    mujoco.mju_subQuat(v, np.asarray(q1, dtype=np.float64), np.asarray(q0, dtype=np.float64))
    return float(np.linalg.norm(v))


class _Meter:
    """Wraps an env's ``step``: records each step's wrist motion and digests the observations."""

    def __init__(self, env):
        self.env = env
        self.max_step, self.max_turn = 0.0, 0.0
        self.digest = hashlib.sha256()
        self.capped = 0  # steps in which the env's wrist cap bound (0 for an env without caps)
        self._step = env.step

    def step(self, action):
        from ..envs.dexterous_env import validate_action

        e = self.env
        target = validate_action(action, e._low, e._high)
        p0, q0 = e.data.mocap_pos[0].copy(), e.data.mocap_quat[0].copy()
        self.max_step = max(self.max_step, float(np.linalg.norm(target[16:19] - p0)))
        self.max_turn = max(self.max_turn, _angle(q0, target[19:]))
        before = getattr(e, "wrist_capped_steps", 0)
        out = self._step(action)
        self.capped += max(0, getattr(e, "wrist_capped_steps", 0) - before)
        for k in sorted(out[0]):
            self.digest.update(np.ascontiguousarray(out[0][k]).tobytes())
        return out


def measure(task: str, variation: str, random_seed: int = 100, random_episodes: int = 20) -> dict:
    """The expert's largest per-step wrist motion over the nominal demo, the regime's evaluation conditions and
    ``random_episodes`` random conditions of ``random_seed`` (as :func:`tavi.bench.task_bars.expert_and_replay`)."""
    from ..envs import TaviEnv
    from ..evaluation import ExpertPolicy, run_episode
    from ..tasks import make_task
    from ..tasks.touch import PrivilegedExpertPolicy

    out: dict = {"task": task, "variation": variation}
    env = TaviEnv(make_task(task, variation=variation), render_image=True)
    try:
        meter = _Meter(env)
        env.step = meter.step  # instance attribute: the policies' rollouts go through the meter
        demo = run_episode(env, ExpertPolicy(env.task), placement=env.config.nominal, seed=0)
        out["demo"] = {"success": bool(demo.success), "sha256": meter.digest.hexdigest()}
        env.render_image = False
        eps = []
        for c in env.task.eval_conditions():
            meter.digest = hashlib.sha256()
            r, _ = _evaluate_one(env, PrivilegedExpertPolicy(env), c)
            eps.append({"success": r, "sha256": meter.digest.hexdigest()})
        out["eval"] = eps
        out["eval_successes"] = sum(e["success"] for e in eps)
        rng = np.random.default_rng(random_seed)  # the random conditions of tavi.bench.task_bars
        ok = 0
        for i in range(random_episodes):
            c = env.task.sample_condition(rng)
            ok += _evaluate_one(env, PrivilegedExpertPolicy(env), c, seed=random_seed + i)[0]
        out["random"] = {"seed": random_seed, "episodes": random_episodes, "successes": ok}
        out["max_wrist_step_m"] = round(meter.max_step, 5)
        out["max_wrist_turn_rad"] = round(meter.max_turn, 5)
        out["wrist_capped_steps"] = meter.capped
    finally:
        env.close()
    return out


def _evaluate_one(env, policy, condition, seed: int = 0) -> tuple[bool, object]:
    from ..evaluation import run_episode

    ep = run_episode(env, policy, seed=seed, condition=condition)
    return bool(ep.success), ep


def main(argv=None) -> int:
    from ..tasks import TASK_NAMES

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", nargs="+", default=list(TASK_NAMES), choices=list(TASK_NAMES))
    p.add_argument("--variations", nargs="+", default=["physics", "full"], choices=["physics", "full"])
    p.add_argument("--random-seed", type=int, default=100)
    p.add_argument("--random-episodes", type=int, default=20)
    p.add_argument("--out", default=None, help="JSON file for the results (digests included)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    res = []
    for t in args.tasks:
        for v in args.variations:
            t0 = time.perf_counter()
            r = measure(t, v, args.random_seed, args.random_episodes)
            r["wall_s"] = round(time.perf_counter() - t0, 1)
            res.append(r)
            print(f"{t} {v}: expert {r['eval_successes']}/10 eval, {r['random']['successes']}/"
                  f"{r['random']['episodes']} random, demo {'S' if r['demo']['success'] else '-'}, "
                  f"largest step {r['max_wrist_step_m']:.4f} m, turn {r['max_wrist_turn_rad']:.4f} rad, "
                  f"capped steps {r['wrist_capped_steps']}", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
