"""Does the OT reward rank outcomes? AUROC of per-episode returns, success against each failure mode.

A run's training episodes carry their OT return and their outcome (success, the object broken, other); if the
returns of successes do not exceed those of failures, the learner is rewarded for the wrong thing whatever it
learns. ``tavi run`` records :func:`reward_ranking` of its training history in ``results.json`` and its report.
"""

from __future__ import annotations

import numpy as np

#: An AUROC below this is flagged in the run's report (the issue's target for the reward is ≥ 0.95).
RANKING_TARGET = 0.95


def auroc(positive, negative) -> float | None:
    """P(a random positive scores above a random negative), ties counting half; None when either side is empty."""
    pos, neg = np.asarray(positive, float), np.asarray(negative, float)
    if len(pos) == 0 or len(neg) == 0:
        return None
    diff = pos[:, None] - neg[None, :]
    return float((diff > 0).mean() + 0.5 * (diff == 0).mean())


def reward_ranking(history: list[dict]) -> dict:
    """AUROCs and counts of a training history (episodes with ``reward``, ``success`` and, where the task can
    break its object, ``broken``): ``auroc_all`` (success against every failure), and, where every episode says
    whether it broke the object, ``auroc_broken`` and ``auroc_other`` (the failures that did not). None where a
    side is empty."""
    ret = np.array([h["reward"] for h in history], float)
    ok = np.array([bool(h["success"]) for h in history], bool)
    out = {"episodes": len(history), "successes": int(ok.sum()), "failures": int((~ok).sum()),
           "auroc_all": auroc(ret[ok], ret[~ok])}
    if history and all("broken" in h for h in history):
        broken = np.array([bool(h["broken"]) for h in history], bool)
        out.update(broken=int((~ok & broken).sum()), auroc_broken=auroc(ret[ok], ret[~ok & broken]),
                   auroc_other=auroc(ret[ok], ret[~ok & ~broken]))
    return out
