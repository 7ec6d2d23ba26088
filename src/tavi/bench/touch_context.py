"""How much do the pads say about the hidden physics, step by step? A check of the touch-offset learner's context on
the training episodes a run saved (``RUN/train/episodes/*.h5``, each with its hidden physics in its metadata).

For each control step it fits a linear map from the pads' per-axis force sums at that step (the touch-offset
learner's context: total shear along the pads' x and y and total normal force, N) to the log of the load the grip
must carry, ``m g / μ`` (the episode's mass and friction), and reports its 5-fold cross-validated R² over the
episodes (1: the context tells the load exactly; 0 or less: it tells nothing a constant would not). The learner
reads its context at one step (``touch_offset.read_delay`` steps after the start of the demonstration's hold), so
this shows whether that step is a good one, and how the variation regime changes what the pads can tell.

Usage:

    python -m tavi.bench.touch_context RUN [RUN ...] [--steps 40:52] [--json]

Several runs of one task pool their episodes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from tavi.io import InputError
from tavi.tasks.base import GRAVITY


def cv_r2(x: np.ndarray, y: np.ndarray, folds: int = 5, seed: int = 0) -> float:
    """Cross-validated R² of an affine least-squares fit of ``y`` (n,) from ``x`` (n, d): the held-out predictions'
    squared error over ``y``'s variance, folds drawn by ``seed``."""
    x, y = np.asarray(x, np.float64).reshape(len(y), -1), np.asarray(y, np.float64)
    if len(y) < 2 * folds:
        raise ValueError(f"need at least {2 * folds} episodes for {folds}-fold cross-validation, got {len(y)}")
    idx = np.random.default_rng(seed).permutation(len(y))
    pred = np.empty(len(y))
    a = np.c_[x, np.ones(len(y))]
    for k in range(folds):
        test = idx[k::folds]
        train = np.setdiff1d(idx, test)
        w = np.linalg.lstsq(a[train], y[train], rcond=None)[0]
        pred[test] = a[test] @ w
    var = ((y - y.mean()) ** 2).sum()
    return float(1.0 - ((pred - y) ** 2).sum() / var) if var > 0 else float("nan")


def episode_contexts(paths) -> tuple[np.ndarray, np.ndarray]:
    """((n, T, 3) per-step pad force sums at each action's time, (n,) load m g / μ in N) of the episode files (only
    their tactile rows at the actions' times are read)."""
    from tavi.data.demo import open_demo

    ctx, load, length = [], [], None
    for p in paths:
        with open_demo(p) as f:
            phys = f.metadata.get("physics")
            if not phys or "mass" not in phys or "friction" not in phys:
                raise InputError(f"{p}: metadata.physics: expected the episode's mass and friction (a training "
                                 "episode saved by tavi train/run)")
            if "tactile" not in f.streams or f.action_timestamps is None:
                raise InputError(f"{p}: streams.tactile and actions: expected both (the pads' readings per step)")
            ts = f.streams["tactile"].timestamps
            rows = np.clip(np.searchsorted(ts, f.action_timestamps, side="right") - 1, 0, len(ts) - 1)
            sums = np.asarray(f.read("tactile", rows), np.float64).reshape(len(rows), -1, 3).sum(1)
        length = len(rows) if length is None else min(length, len(rows))
        ctx.append(sums)
        load.append(phys["mass"] * GRAVITY / phys["friction"])
    return np.stack([c[:length] for c in ctx]), np.asarray(load)


def touch_context(runs, steps: tuple[int, int] | None = None) -> dict:
    """``{"episodes": n, "rows": [{"step", "r2", "touched"}, ...]}`` over the training episodes of ``runs``."""
    paths = []
    for r in runs:
        d = Path(r) / "train" / "episodes"
        found = sorted(d.glob("*.h5"))
        if not found:
            raise InputError(f"{d}: no training episodes (*.h5); expected a tavi run or train directory's RUN")
        paths += found
    ctx, load = episode_contexts(paths)
    lo, hi = steps if steps is not None else (0, ctx.shape[1])
    if not 0 <= lo < hi <= ctx.shape[1]:
        raise InputError(f"--steps: expected a range within 0:{ctx.shape[1]}, got {lo}:{hi}")
    from tavi.learner.touch_offset import TouchOffsetConfig

    y, touch = np.log(load), TouchOffsetConfig().touch_threshold
    rows = [{"step": t, "r2": round(cv_r2(ctx[:, t], y), 3), "touched": int((ctx[:, t, 2] > touch).sum())}
            for t in range(lo, hi)]
    return {"episodes": len(load), "rows": rows}


def _steps(text: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected FIRST:STOP (e.g. 40:52), got {text!r}") from None
    return a, b


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="tavi run output directories (their train/episodes/*.h5)")
    ap.add_argument("--steps", type=_steps, default=None, help="FIRST:STOP control steps (default: all)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args(argv)
    try:
        out = touch_context(a.runs, a.steps)
    except (InputError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(out))
    else:
        print(f"{out['episodes']} episodes; cross-validated R² of log(m g / mu) from the pads' per-axis sums")
        for r in out["rows"]:
            print(f"step {r['step']:3d}  R² {r['r2']:6.2f}  touched {r['touched']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
