"""Cost of the episode-level learner's per-episode work as a run grows: one GP refit and one choice of offset.

    python -m tavi.bench.held_offset_fit [--episodes 105 200 500 1000] [--repeats 3] [--exact-up-to 500] [--json]

A synthetic bandit of the ``table_change`` shape (2-D context in offset units, 2 offset dims, a bump relative to
the context) with N recorded episodes; times ``HeldOffsetAgent._fit`` (what runs after every training episode from
the 20th on) and the choice at the next episode's first step, with the defaults (hyperparameters fitted on at most
``fit_episodes`` episodes, the posterior on all) and with the exact fit on every episode (``fit_episodes`` = N), in
one process, so the ratios compare like with like. Also reports how far the defaults' choice lies from the exact
fit's (actor units) and the posterior means' correlation over the candidates. Prints a table (or JSON).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np
import torch

from tavi.learner.held_offset import HeldOffsetAgent, HeldOffsetConfig


def _agent(episodes: int, config: HeldOffsetConfig, seed: int = 0) -> HeldOffsetAgent:
    rng = np.random.default_rng(seed)
    mask = np.zeros(23)
    mask[16:18] = 1
    agent = HeldOffsetAgent(4, 23, config, mask=mask, seed=seed)
    ctx = rng.uniform(-0.8, 0.8, (episodes, 2))
    off = np.clip(ctx + rng.uniform(-0.75, 0.75, (episodes, 2)), -1, 1)
    ret = np.exp(-0.5 * (((off - ctx) - [-0.3, 0.2]) ** 2).sum(1) / 0.2 ** 2) + 0.05 * rng.normal(size=episodes)
    agent.contexts = [c for c in ctx]
    agent.offsets = [o.astype(np.float32) for o in off]
    agent.returns = [float(r) for r in ret]
    return agent


def _time(agent: HeldOffsetAgent, repeats: int) -> tuple[float, float, np.ndarray]:
    fits, choices = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        agent._fit()
        fits.append(time.perf_counter() - t0)
        agent.episode_start()
        agent.set_context(np.array([0.1, -0.2]))
        t0 = time.perf_counter()
        chosen = agent.act(None, 0)[16:18]
        choices.append(time.perf_counter() - t0)
    return float(np.median(fits)), float(np.median(choices)), chosen


def measure(episodes=(105, 200, 500, 1000), repeats: int = 3, exact_up_to: int = 500) -> list[dict]:
    """Per N: median seconds of one refit and one choice, defaults and (up to ``exact_up_to``) exact."""
    torch.set_num_threads(1)
    default = HeldOffsetConfig(context="table_change")
    rows = []
    for n in episodes:
        row = {"episodes": n}
        a = _agent(n, default)
        row["fit_s"], row["choose_s"], chosen = _time(a, repeats)
        if n <= exact_up_to or n <= default.fit_episodes:
            e = _agent(n, replace(default, fit_episodes=max(n, 1)))
            row["exact_fit_s"], row["exact_choose_s"], exact = _time(e, 1 if n > 500 else repeats)
            row["choice_gap"] = float(np.abs(chosen - exact).max())
            cand = a.candidates[:512]
            ma, _ = a.gp.predict(np.concatenate([np.repeat(a._project(np.array([0.1, -0.2]))[None], len(cand), 0),
                                                 cand], 1))
            me, _ = e.gp.predict(np.concatenate([np.repeat(e._project(np.array([0.1, -0.2]))[None], len(cand), 0),
                                                 cand], 1))
            row["mean_corr"] = float(np.corrcoef(ma, me)[0, 1])
        rows.append(row)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, nargs="+", default=[105, 200, 500, 1000])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--exact-up-to", type=int, default=500, help="time the exact fit up to this many episodes")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    rows = measure(tuple(args.episodes), args.repeats, args.exact_up_to)
    if args.json:
        print(json.dumps(rows))
        return
    print(f"{'episodes':>8}  {'refit (s)':>9}  {'choice (s)':>10}  {'exact refit (s)':>15}  {'choice gap':>10}  "
          f"{'mean corr':>9}")
    for r in rows:
        ex = f"{r['exact_fit_s']:15.3f}" if "exact_fit_s" in r else f"{'—':>15}"
        gap = f"{r['choice_gap']:10.3f}" if "choice_gap" in r else f"{'—':>10}"
        corr = f"{r['mean_corr']:9.3f}" if "mean_corr" in r else f"{'—':>9}"
        print(f"{r['episodes']:8d}  {r['fit_s']:9.3f}  {r['choose_s']:10.4f}  {ex}  {gap}  {corr}")


if __name__ == "__main__":
    main()
