"""How well does the first image place the wrist in the full regime? The held-offset learner's estimates of the
object's shift, checked by running them with no learning (docs/experiments/2026-12-21-wrist-prior.md).

It records what ``tavi run`` records (the expert's demonstration at the nominal placement and ``--extra`` more at
training placements, seeds as :func:`tavi.data.record.record_task_demos`), fits the wrist prior on the extra ones
(:func:`tavi.learner.held_offset.fit_wrist_prior`), and replays the expert demonstration with one wrist offset held
through its reach window, from:

* ``identity``: the ``table_change`` context less the demonstration's (the learner's estimate without a prior);
* ``prior``: the demonstrations' affine map of the context against the expert demonstration's first image
  (``--held-offset.reference demo``);
* ``prior_background``: the same against the per-pixel median of the demonstrations' first images (the learner's
  estimate with a prior, ``--held-offset.reference background``);
* ``true``: the scripted expert's own wrist x, y at the episode's placement (privileged: an upper bound);

each with the fingers of the demonstration (``demo``) or of the privileged expert, which knows the hidden physics
(``privileged``), on the full regime's 10 evaluation conditions and on 20 random ones (seed 100). It also reports
how far each estimate lies from the expert's wrist at first touch (cm), and the leave-one-out error of each prior on the
demonstrations (cm; what `--held-offset.reference auto` compares).

Usage:

    MUJOCO_GL=egl PYTHONPATH=src python -m tavi.bench.wrist_prior --task peg_insertion --json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile

import numpy as np


class _HeldWrist:
    """Open-loop replay of ``base`` with a wrist x, y offset (m) from the first observation, weighted per step by
    ``weight``, and the hand targets of the demonstration or of the privileged expert."""

    name = "held_wrist"

    def __init__(self, env, base, weight, wrist, fingers, estimate):
        self.env, self.base, self.weight, self.wrist, self.fingers, self.estimate = env, base, weight, wrist, \
            fingers, estimate
        self.offset = None

    def reset(self, placement) -> None:
        physics = self.env.condition.physics if self.fingers == "privileged" else None
        self.plan = self.env.task.expert(placement, physics)
        self.offset = None

    def act(self, obs: dict, step: int) -> np.ndarray:
        from tavi.envs.scene import CONTROL_HZ

        t = min(step, len(self.base) - 1)
        a = self.base[t].copy()
        planned = self.plan.action((step + 1) / CONTROL_HZ)
        if self.wrist == "true":
            a[16:18] = planned[16:18]
        else:
            if self.offset is None:
                self.offset = self.estimate(obs)
            if np.all(np.isfinite(self.offset)):
                a[16:18] += self.offset * self.weight[t]
        if self.fingers == "privileged":
            a[:16] = planned[:16]
        return a


def measure(task: str, extra: int = 19, seed: int = 0, random_episodes: int = 20) -> dict:
    from tavi.data.record import record_task_demos
    from tavi.data.training import DemoRequirements, base_actions, load_training_demos, observations
    from tavi.envs import TaviEnv
    from tavi.envs.scene import CONTROL_HZ
    from tavi.evaluation import evaluate
    from tavi.learner.held_offset import (TableChangeContext, background_image, fit_wrist_prior,
                                         wrist_prior_loo_error)
    from tavi.learner.residual import demo_reach_window
    from tavi.learner.trainer import demo_wrist_pairs, first_touch

    env = TaviEnv(task, image_size=84, variation="full")
    cfg = env.task.config
    with tempfile.TemporaryDirectory() as tmp:
        record_task_demos(task, tmp, extra=extra, seed=seed, video=False)
        demos = load_training_demos(tmp, DemoRequirements.of_task(env.task, 84))
    base, obs = base_actions(demos[0]), observations(demos[0])
    weight = demo_reach_window(base, obs)
    scale = cfg.arm_offset_scale
    context = TableChangeContext(obs[0]["image"], env.camera, cfg.object_height, scale)
    pairs = demo_wrist_pairs(base, obs, demos[1:], scale)
    prior = fit_wrist_prior(context, *pairs) if pairs is not None else None
    bg_context, bg_prior = None, None
    if pairs is not None:
        bg_context = TableChangeContext(background_image(np.concatenate([obs[0]["image"][None], pairs[0]])),
                                        env.camera, cfg.object_height, scale)
        bg_prior = fit_wrist_prior(bg_context, *pairs)
    k0 = first_touch(base, obs)
    if k0 is None:
        raise ValueError(f"{task}: the expert demonstration never touches the object")
    demo_ctx = 2.0 * np.array([cfg.nominal.x, cfg.nominal.y]) / scale  # the context's constant, in offset units
    estimates = {"identity": lambda o: (context(o) - demo_ctx) * scale}
    if prior is not None:
        estimates["prior"] = lambda o: (np.r_[context(o), 1.0] @ prior) * scale
    if bg_prior is not None:
        estimates["prior_background"] = lambda o: (np.r_[bg_context(o), 1.0] @ bg_prior) * scale

    # estimate errors against the expert's wrist at first touch, on the evaluation conditions
    errors: dict[str, list] = {k: [] for k in estimates}
    for c in env.task.eval_conditions():
        o, info = env.reset(seed=0, options={"condition": c})
        planned = env.task.expert(info["placement"], None).action((k0 + 1) / CONTROL_HZ)[16:18] - base[k0, 16:18]
        for k, f in estimates.items():
            errors[k].append((f(o) - planned) * 100)
    loo = {}
    if pairs is not None:  # leave-one-out error of each reference's prior on the demonstrations (cm)
        loo = {"prior": wrist_prior_loo_error(context, *pairs) * scale * 100,
               "prior_background": wrist_prior_loo_error(bg_context, *pairs) * scale * 100}
    out = {"task": task, "extra_demos": extra, "prior_fitted": prior is not None,
           "loo_error_cm": {k: round(v, 3) for k, v in loo.items()},
           "estimate_error_cm": {k: {"mean": np.mean(v, 0).round(2).tolist(),
                                     "abs_max": np.abs(v).max(0).round(2).tolist()} for k, v in errors.items()},
           "rollouts": {}}
    for wrist in (*estimates, "true"):
        for fingers in ("demo", "privileged"):
            pol = _HeldWrist(env, base, weight, wrist, fingers, estimates.get(wrist))
            row = {}
            for placements, n, s in (("eval", 10, 0), ("random", random_episodes, 100)):
                res, _ = evaluate(env, pol, placements=placements, seed=s, episodes=n)
                row[placements] = {"successes": res.successes, "episodes": res.episodes,
                                   "outcomes": "".join("S" if r["success"] else ("B" if r["broken"] else "-")
                                                       for r in res.per_episode)}
            out["rollouts"][f"{wrist}/{fingers}"] = row
    env.close()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="peg_insertion")
    ap.add_argument("--extra", type=int, default=19, help="demonstrations besides the expert's (tavi run: 19)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    out = measure(a.task, a.extra, a.seed)
    if a.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out["loo_error_cm"].items():
            print(f"{k:9s} leave-one-out error on the demonstrations: {v:.2f} cm")
        for k, v in out["estimate_error_cm"].items():
            print(f"{k:9s} estimate - expert's wrist (cm): mean {v['mean']}, |max| {v['abs_max']}")
        for k, r in out["rollouts"].items():
            print(f"{k:22s} eval {r['eval']['outcomes']} ({r['eval']['successes']}/10)  random "
                  f"{r['random']['outcomes']} ({r['random']['successes']}/{r['random']['episodes']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
