"""Does the OT reward rank outcomes? AUROC of the per-episode OT return of training episodes, success against
each failure mode.

    python -m tavi.bench.reward_auroc RUN_DIR [RUN_DIR ...] [--json]

RUN_DIR: a ``tavi run`` output (its ``train/``) or a ``tavi train`` run directory. From the run's training history
(``checkpoint.pt``): the AUROC that a successful episode's return exceeds a failed one's (ties count half), for all
failures, for the failures where the object broke and for the others (dropped, missed). 1.0: the reward ranks every
success above every failure of that kind; 0.5: chance. Issue target: ≥ 0.95 per failure mode.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def auroc(positive: np.ndarray, negative: np.ndarray) -> float | None:
    """P(a random positive scores above a random negative), ties counting half; None when either side is empty."""
    pos, neg = np.asarray(positive, float), np.asarray(negative, float)
    if len(pos) == 0 or len(neg) == 0:
        return None
    diff = pos[:, None] - neg[None, :]
    return float((diff > 0).mean() + 0.5 * (diff == 0).mean())


def run_history(run_dir: str | Path) -> tuple[str, list[dict]]:
    """(task, training history) of a run directory (``tavi run`` output or its ``train/``)."""
    import torch

    d = Path(run_dir)
    if (d / "train" / "checkpoint.pt").is_file():
        d = d / "train"
    ckpt = d / "checkpoint.pt"
    if not ckpt.is_file():
        raise SystemExit(f"error: {run_dir}: no checkpoint.pt (not a training run)")
    state = torch.load(ckpt, map_location="cpu", weights_only=False)
    return state["config"]["task"], state["history"]


def reward_ranking(history: list[dict]) -> dict:
    """AUROCs and counts of one training history."""
    ret = np.array([h["reward"] for h in history], float)
    ok = np.array([bool(h["success"]) for h in history])
    broken = np.array([bool(h.get("broken", False)) for h in history])
    known = all("broken" in h for h in history)
    out = {"episodes": len(history), "successes": int(ok.sum()), "failures": int((~ok).sum()),
           "auroc_all": auroc(ret[ok], ret[~ok])}
    if known:
        out.update(broken=int((~ok & broken).sum()), auroc_broken=auroc(ret[ok], ret[~ok & broken]),
                   auroc_other=auroc(ret[ok], ret[~ok & ~broken]))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    rows = []
    for r in args.runs:
        task, hist = run_history(r)
        rows.append({"run": r, "task": task, **reward_ranking(hist)})
    if args.json:
        print(json.dumps(rows))
        return

    def f(x):
        return "—" if x is None else f"{x:.3f}"

    print(f"{'run':40s} {'task':16s} {'eps':>4s} {'succ':>4s} {'AUROC all':>9s} {'broken':>6s} {'AUROC broken':>12s} "
          f"{'AUROC other':>11s}")
    for r in rows:
        print(f"{r['run'][-40:]:40s} {r['task']:16s} {r['episodes']:4d} {r['successes']:4d} {f(r['auroc_all']):>9s} "
              f"{r.get('broken', '—')!s:>6s} {f(r.get('auroc_broken')):>12s} {f(r.get('auroc_other')):>11s}")


if __name__ == "__main__":
    main()
