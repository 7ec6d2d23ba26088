"""Diagnostics of a fitted offline baseline (a ``run_baseline`` run directory); not a speed benchmark.

    python -m tavi.bench.baselines_check RUN_DIR [--json]
    python -m tavi.bench.baselines_check BET_RUN_DIR --bet-trace

For the run's task and seed it evaluates the saved policy (``RUN_DIR/policy``)

* at the placements of its own demonstrations (the expert demo's nominal one and the scripted demos' ones, with
  the same episode seeds as when they were recorded): can the baseline replay what it was given?
* at the 10 evaluation placements again, and records, for T-Dex, at each step which demonstration the chosen
  neighbour comes from: the fraction of steps whose neighbour comes from the demo whose placement is nearest to
  the episode's (does the image feature find the right demo?);

and, for reference, the open-loop replay of the expert demo's actions at the evaluation placements (TAVI's base policy).

``--bet-trace`` (a BeT run) instead: BeT teacher-forced on the expert demo's observations (error of its sampled
actions against the demo's), its successes at the nominal placement at sampling temperatures 1 and 0.1 (episode
seeds 0, 1, 2), and, at temperature 0.1, how far its closed-loop actions drift from the demo's, every 5 steps.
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


def bet_trace(run: Path, task: str, seed: int, n: int) -> dict:
    from tavi.encoders.cli import load_or_collect_demos

    pol = load_policy(run / "policy")
    d = load_or_collect_demos(task, n - 1, seed, run / "encoders" / task / "cache", progress=False)[0]
    x = pol.obs_vector(pol.features.demo_blocks([d]))
    pol.reset(None)
    err = np.abs(np.stack([pol.act_vector(v) for v in x]) - d.action)
    out = {"teacher_forced_joint_err_mean_rad": round(float(err[:, :16].mean()), 4),
           "teacher_forced_steps_joint_err_over_0.1_rad": round(float(np.mean(err[:, :16].max(1) > 0.1)), 3),
           "teacher_forced_palm_err_mean_m": round(float(err[:, 16:19].mean()), 4)}
    env = TaviEnv(task)
    for temp in (1.0, 0.1):
        pol.config.temperature = temp
        ok = [run_episode(env, pol, placement=env.config.nominal, seed=i).success for i in range(3)]
        out[f"nominal_successes_of_3_temperature_{temp}"] = int(sum(ok))
    ep = run_episode(env, pol, placement=env.config.nominal, seed=0, record=True)
    A = np.asarray(ep.actions)
    out["closed_loop_joint_err_rad_every_5"] = np.round(np.abs(A[:, :16] - d.action[:len(A), :16]).max(1)[::5],
                                                         2).tolist()
    out["closed_loop_palm_err_mm_every_5"] = np.round(
        1000 * np.linalg.norm(A[:, 16:19] - d.action[:len(A), 16:19], axis=1)[::5], 1).tolist()
    env.close()
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("run", type=Path)
    p.add_argument("--json", action="store_true")
    p.add_argument("--bet-trace", action="store_true", help="the BeT diagnostics instead (a BeT run)")
    a = p.parse_args(argv)
    res = json.loads((a.run / "results.json").read_text())
    task, seed, n = res["task"], res["seed"], res["demos"]
    if a.bet_trace:
        if res["method"] != "bet":
            raise SystemExit(f"error: {a.run} is a {res['method']} run, --bet-trace needs a BeT run")
        out = bet_trace(a.run, task, seed, n)
        print(json.dumps(out) if a.json else json.dumps(out, indent=2))
        return 0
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
    base, _ = evaluate(fast, OpenLoopPolicy(demos[0].action), placements="eval", seed=seed)
    fast.close()
    out["openloop_eval_successes"] = base.successes
    print(json.dumps(out) if a.json else json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
