"""Cost of the episode-level learner's per-episode work: one GP refit and one choice of offset, by kernel.

    python benchmarks/held_offset_fit.py [--episodes 105] [--repeats 5] [--json]

A synthetic bandit of the ``table_change`` shape (2-D context in offset units, 2 offset dims, a bump relative to
the context) with ``--episodes`` recorded episodes; times ``HeldOffsetAgent._fit`` (what runs after every training
episode from the 20th on) and the choice at the next episode's first step, for each kernel, in one process, so
the ratios compare like with like. Prints a table (or JSON).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from tavi.learner.held_offset import HeldOffsetAgent, HeldOffsetConfig

SETTINGS = {
    "relative, box 0.75 (default)": {},
    "relative, whole box": {"relative_box": 0.0},
    "shift, whole box (previous default)": {"kernel": "shift", "relative_box": 0.0},
}


def _agent(episodes: int, overrides: dict, seed: int = 0) -> HeldOffsetAgent:
    rng = np.random.default_rng(seed)
    mask = np.zeros(23)
    mask[16:18] = 1
    agent = HeldOffsetAgent(4, 23, HeldOffsetConfig(context="table_change", **overrides), mask=mask, seed=seed)
    ctx = rng.uniform(-0.8, 0.8, (episodes, 2))
    off = rng.uniform(-1, 1, (episodes, 2))
    ret = np.exp(-0.5 * (((off - ctx) - [-0.3, 0.2]) ** 2).sum(1) / 0.2 ** 2) + 0.05 * rng.normal(size=episodes)
    agent.contexts = [c for c in ctx]
    agent.offsets = [o.astype(np.float32) for o in off]
    agent.returns = [float(r) for r in ret]
    return agent


def measure(episodes: int = 105, repeats: int = 5) -> dict[str, dict[str, float]]:
    """Median seconds of one refit and one choice per setting."""
    torch.set_num_threads(1)
    out = {}
    for name, over in SETTINGS.items():
        agent = _agent(episodes, over)
        fits, choices = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            agent._fit()
            fits.append(time.perf_counter() - t0)
            agent.episode_start()
            agent.set_context(np.array([0.1, -0.2]))
            t0 = time.perf_counter()
            agent.act(None, 0)
            choices.append(time.perf_counter() - t0)
        out[name] = {"fit_s": float(np.median(fits)), "choose_s": float(np.median(choices))}
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=105)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    if a.episodes < 2 or a.repeats < 1:
        p.error("--episodes must be >= 2 and --repeats >= 1")
    res = measure(a.episodes, a.repeats)
    if a.json:
        print(json.dumps({"episodes": a.episodes, "results": res}, indent=2))
        return
    base = res["shift, whole box (previous default)"]["fit_s"]
    print(f"{'setting':40s} {'refit':>9s} {'vs shift':>9s} {'choice':>9s}")
    for name, r in res.items():
        print(f"{name:40s} {r['fit_s'] * 1e3:7.0f}ms {r['fit_s'] / base:8.2f}x {r['choose_s'] * 1e3:7.1f}ms")


if __name__ == "__main__":
    main()
