"""Does TAVI's OT reward prefer success? A check at a task's 10 evaluation placements.

For each placement it rolls out, without learning:

* ``openloop``  — the demonstration replayed (the residual's base policy; mostly failures);
* ``expert``    — the scripted expert, which succeeds *where the object lies* (its final frame differs from the
                  demonstration's by the placement's offset);
* ``return``    — the demonstration replayed with the wrist shifted by the object's offset through the reach and
                  grasp only, then faded back (the window of ``tavi train --arm-offset-window reach``,
                  :func:`tavi.learner.residual.demo_reach_window`): the object ends where the demonstration left
                  it, which is what matching the demonstration's last frame asks for;

and prints each rollout's success and its OT cost (paper default: mean cosine distance of the last 10 frames to
the demonstration's last frame; the reward is minus a scale times this). Usage::

    python -m tavi.bench.reward_alignment --task peg_insertion --encoder runs/encoders/peg_insertion/image_tavi.pt
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def rollout_cost(env, actions_fn, placement, goal, encoder, frames: int = 10) -> tuple[float, bool]:
    """Mean cosine distance of the rollout's last ``frames`` frames to ``goal`` (1, d), and its success."""
    from tavi.reward.ot import cosine_cost

    obs, _ = env.reset(seed=0, options={"placement": placement})
    images = []
    for t in range(env.task.config.episode_length):
        obs, _, _, _, info = env.step(actions_fn(t))
        images.append(obs["image"])
    return float(cosine_cost(encoder.encode(np.stack(images[-frames:])), goal).mean()), bool(info["success"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="peg_insertion")
    p.add_argument("--encoder", required=True, help="image encoder file (tavi encoder train)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()

    import torch

    from tavi.encoders.encoder import load_encoder
    from tavi.envs import TaviEnv
    from tavi.envs.dexterous_env import _action_bounds
    from tavi.envs.rollout import ExpertPolicy, run_episode
    from tavi.learner.residual import demo_reach_window

    torch.set_num_threads(1)
    env = TaviEnv(args.task)
    enc = load_encoder(args.encoder)
    cfg = env.task.config
    low, high = _action_bounds()
    demo = run_episode(env, ExpertPolicy(env.task), placement=cfg.nominal, seed=0, record=True)
    acts = np.asarray(demo.actions)
    goal = enc.encode(demo.observations[-1]["image"][None])
    window = demo_reach_window(acts, demo.observations)

    rows = []
    for p_ in cfg.eval_placements:
        shift = np.array([p_.x - cfg.nominal.x, p_.y - cfg.nominal.y])

        def base(t):
            return acts[min(t, len(acts) - 1)]

        def shifted(t):
            a = base(t).copy()
            a[16:18] += window[min(t, len(window) - 1)] * shift
            a[:19] = np.clip(a[:19], low[:19], high[:19])
            return a

        expert = ExpertPolicy(env.task)
        expert.reset(p_)
        row = {"placement": [round(v, 4) for v in p_.as_array().tolist()]}
        for name, fn in (("openloop", base), ("expert", lambda t: expert.act(None, t)), ("return", shifted)):
            cost, ok = rollout_cost(env, fn, p_, goal, enc)
            row[name] = {"cost": round(cost, 3), "success": ok}
        rows.append(row)
        if not args.json:
            print(row, flush=True)

    summary = {}
    for name in ("openloop", "expert", "return"):
        ok = [r[name]["success"] for r in rows]
        c = np.array([r[name]["cost"] for r in rows])
        summary[name] = {"successes": int(sum(ok)), "mean_cost_success": float(c[ok].mean()) if any(ok) else None,
                         "mean_cost_failure": float(c[~np.array(ok)].mean()) if not all(ok) else None}
    # a success by the expert at the object's own place should cost less than the open-loop failure there
    fails = [r for r in rows if not r["openloop"]["success"] and r["expert"]["success"]]
    summary["expert_success_below_openloop_failure"] = f"{sum(r['expert']['cost'] < r['openloop']['cost'] for r in fails)}/{len(fails)}"
    print(json.dumps({"task": args.task, "summary": summary, **({"rows": rows} if args.json else {})}))


if __name__ == "__main__":
    main()
