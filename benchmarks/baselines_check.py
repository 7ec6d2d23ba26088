"""Diagnostics of a fitted offline baseline (a ``run_baseline`` run directory); not a speed benchmark.

    python benchmarks/baselines_check.py RUN_DIR [--json]

For the run's task and seed it evaluates the saved policy (``RUN_DIR/policy``)

* at the placements of its own demonstrations (the expert demo's nominal one and the scripted demos' ones, with
  the same episode seeds as when they were recorded): can the baseline replay what it was given?
* at the 10 evaluation placements again, and records, for T-Dex, at each step which demonstration the chosen
  neighbour comes from: the fraction of steps whose neighbour comes from the demo whose placement is nearest to
  the episode's (does the image feature find the right demo?);

and, for reference, the open-loop replay of the expert demo's actions at the evaluation placements (TAVI's base policy).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from tavi.baselines import load_policy
from tavi.envs import TaviEnv
from tavi.evaluation import OpenLoopPolicy, evaluate, run_episode


def demo_placements(task: str, n_extra: int, seed: int):
    """The placements :func:`tavi.encoders.data.collect_task_demos` draws (same generator and order)."""
    env = TaviEnv(task, render_image=False)
    cfg = env.config
    env.close()
    rng = np.random.default_rng(seed + 7919)
    return [cfg.nominal] + [cfg.train_placements.sample(cfg.nominal, rng) for _ in range(n_extra)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("run", type=Path)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    res = json.loads((a.run / "results.json").read_text())
    task, seed, n = res["task"], res["seed"], res["demos"]
    pol = load_policy(a.run / "policy")
    from tavi.encoders.cli import load_or_collect_demos

    demos = load_or_collect_demos(task, n - 1, seed, a.run / "encoders" / task / "cache", progress=False)
    lengths = [len(d) for d in demos] if res["method"] == "tdex" else None
    size = 84
    env = TaviEnv(task, image_size=size)
    places = demo_placements(task, n - 1, seed)
    own = [bool(run_episode(env, pol, placement=pl, seed=seed + i).success) for i, pl in enumerate(places)]
    out = {"task": task, "method": res["method"], "seed": seed,
           "own_demo_placements": {"successes": sum(own), "episodes": len(own)},
           "eval_successes_in_results": res["successes"]}
    if lengths is not None:  # which demo each step's neighbour comes from
        demo_of = np.repeat(np.arange(len(lengths)), lengths)
        P = np.array([[q.x, q.y] for q in places])
        hits, steps = 0, 0
        for pl in env.config.eval_placements:
            nearest = int(np.argmin(np.linalg.norm(P - [pl.x, pl.y], axis=1)))
            obs, info = env.reset(seed=seed, options={"placement": pl})
            pol.reset(pl)
            truncated, t = False, 0
            while not truncated:
                act = pol.act(obs, t)
                hits += int(demo_of[pol.last_neighbour] == nearest)
                steps += 1
                obs, _, _, truncated, info = env.step(act)
                t += 1
        out["neighbour_from_nearest_placement_demo"] = round(hits / steps, 3)
        out["chance_level"] = round(1 / len(lengths), 3)
    env.close()
    fast = TaviEnv(task, render_image=False)  # demos[0] is the expert demo (nominal placement)
    base, _ = evaluate(fast, OpenLoopPolicy(demos[0].actions), placements="eval", seed=seed)
    fast.close()
    out["openloop_eval_successes"] = base.successes
    print(json.dumps(out) if a.json else json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
