"""Where does a held arm offset succeed? A grid of offsets around the object's own offset, at each evaluation placement.

For each of a task's 10 evaluation placements it replays the demonstration with the wrist shifted in the table
plane by (the object's offset + d) through the reach and grasp (the window of ``--arm-offset-window reach``,
:func:`tavi.learner.residual.demo_reach_window`), for every d on an n × n grid of ±``half`` (in the task's actor
units: multiples of its ``arm_offset_scale``; the offset is clipped to [-1, 1] of them, as the learners' is), and
records success and, with ``--encoder``, the OT cost of the last 10 frames against the demonstration's last frame
(the paper's reward is minus a scale times it). It prints, per placement, the grid of successes (rows: d_x from
-half to +half, columns: d_y) and, with an encoder, whether the lowest-cost offset succeeds.

``--placements random --episodes K`` instead tries every d at the same K random training placements (each with
its own placement jitter) and prints the grid of success rates: what one correction relative to the object's
offset, the same everywhere, achieves. Usage::

    python -m tavi.bench.success_map --task sponge_flipping --encoder runs/encoders/sponge_flipping/image_tavi.pt
    python -m tavi.bench.success_map --task sponge_flipping --placements random --episodes 24 --half 0.75 --n 13
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="sponge_flipping")
    p.add_argument("--encoder", help="image encoder file (tavi encoder train), for the OT cost")
    p.add_argument("--half", type=float, default=0.5, help="grid half width, actor units (default 0.5)")
    p.add_argument("--n", type=int, default=9, help="grid points per axis (default 9)")
    p.add_argument("--placements", choices=("eval", "random"), default="eval")
    p.add_argument("--episodes", type=int, default=24, help="random placements (--placements random)")
    p.add_argument("--json", action="store_true", help="also print every rollout")
    args = p.parse_args()
    if args.n < 1 or args.half < 0 or args.episodes < 1:
        p.error("--n and --episodes must be >= 1 and --half >= 0")

    import torch

    from tavi.envs import TaviEnv
    from tavi.envs.dexterous_env import _action_bounds
    from tavi.envs.rollout import ExpertPolicy, run_episode
    from tavi.learner.residual import demo_reach_window
    from tavi.reward.ot import cosine_cost

    torch.set_num_threads(1)
    env = TaviEnv(args.task, render_image=args.encoder is not None)  # images only for the OT cost
    cfg = env.task.config
    low, high = _action_bounds()
    demo = run_episode(env, ExpertPolicy(env.task), placement=cfg.nominal, seed=0, record=True)
    acts = np.asarray(demo.actions)
    window = demo_reach_window(acts, demo.observations)
    enc = goal = None
    if args.encoder:
        from tavi.encoders.encoder import load_encoder

        enc = load_encoder(args.encoder)
        goal = enc.encode(demo.observations[-1]["image"][None])
    grid = np.linspace(-args.half, args.half, args.n) if args.n > 1 else np.zeros(1)

    def rollout(pl, seed, d):
        """Success and (with an encoder) OT cost of the demo replayed with the held shift need + d."""
        need = np.array([pl.x - cfg.nominal.x, pl.y - cfg.nominal.y]) / cfg.arm_offset_scale
        shift = np.clip(need + d, -1.0, 1.0) * cfg.arm_offset_scale
        obs, _ = env.reset(seed=seed, options={"placement": pl})
        images = []
        for t in range(cfg.episode_length):
            act = acts[min(t, len(acts) - 1)].copy()
            act[16:18] += window[min(t, len(window) - 1)] * shift
            act[:19] = np.clip(act[:19], low[:19], high[:19])
            obs, _, _, _, info = env.step(act)
            images.append(obs["image"])
        cost = float(cosine_cost(enc.encode(np.stack(images[-10:])), goal).mean()) if enc is not None else np.nan
        return bool(info["success"]), cost

    rows, summary = [], []
    if args.placements == "random":
        rng = np.random.default_rng(100)
        places = [env.task.sample_placement(rng) for _ in range(args.episodes)]
        rate = np.zeros((len(grid), len(grid)))
        for a, dx in enumerate(grid):
            for b, dy in enumerate(grid):
                succ = [rollout(pl, 1000 + k, [dx, dy])[0] for k, pl in enumerate(places)]
                rate[a, b] = np.mean(succ)
                rows.append({"d": [float(dx), float(dy)], "success_rate": round(float(rate[a, b]), 3)})
            print(f"{dx:+.3f} " + " ".join(f"{v:4.2f}" for v in rate[a]), flush=True)
        best = np.unravel_index(np.argmax(rate), rate.shape)
        print(json.dumps({"task": args.task, "placements": "random", "episodes": args.episodes,
                          "grid": grid.round(4).tolist(), "best_d": [float(grid[best[0]]), float(grid[best[1]])],
                          "best_success_rate": round(float(rate[best]), 3), "rows": rows}))
        return
    for i, pl in enumerate(cfg.eval_placements):
        need = np.array([pl.x - cfg.nominal.x, pl.y - cfg.nominal.y]) / cfg.arm_offset_scale
        succ = np.zeros((len(grid), len(grid)), bool)
        cost = np.full((len(grid), len(grid)), np.nan)
        for a, dx in enumerate(grid):
            for b, dy in enumerate(grid):
                succ[a, b], cost[a, b] = rollout(pl, 0, [dx, dy])
                rows.append({"placement": i, "d": [float(dx), float(dy)], "success": bool(succ[a, b]),
                             **({"cost": round(float(cost[a, b]), 4)} if enc is not None else {})})
        s = {"placement": i, "yaw": round(pl.yaw, 3), "object_offset": np.round(need, 3).tolist(),
             "successes": int(succ.sum()), "of": int(succ.size)}
        if enc is not None:
            s["lowest_cost_succeeds"] = bool(succ.ravel()[np.nanargmin(cost)])
            if 0 < succ.sum() < succ.size:
                s["corr_success_minus_cost"] = round(float(np.corrcoef(succ.ravel(), -cost.ravel())[0, 1]), 3)
        summary.append(s)
        print(json.dumps(s), flush=True)
        for line in succ:
            print("   " + "".join("#" if v else "." for v in line), flush=True)
    print(json.dumps({"task": args.task, "grid": grid.round(4).tolist(), "summary": summary,
                      **({"rows": rows} if args.json else {})}))


if __name__ == "__main__":
    main()
