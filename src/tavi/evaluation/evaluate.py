"""Run policies at the evaluation or random placements and count successes."""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np

from ..envs import TaviEnv
from ..envs.rollout import Episode, Policy, run_episode
from ..tasks import Placement

log = logging.getLogger(__name__)


@dataclass
class EvalResult:
    task: str
    policy: str
    placements: str
    episodes: int
    successes: int
    success_rate: float
    per_episode: list[dict]

    def to_dict(self) -> dict:
        return asdict(self)


def evaluate(
    env: TaviEnv,
    policy: Policy,
    placements: str = "eval",
    seed: int = 0,
    episodes: int = 10,
    video_episodes: int = 0,
    progress: bool = False,
) -> tuple[EvalResult, list[Episode]]:
    """Evaluate a policy.

    Args:
        placements: ``"eval"`` for the task's 10 fixed evaluation placements, ``"random"`` for ``episodes``
            placements drawn from the training distribution with ``seed``.
        video_episodes: how many of the first episodes keep rendered frames.
        progress: show a bar of the episodes on stderr.
    """
    from .._progress import progress_bar

    cfg = env.config
    if placements == "eval":
        plist: list[Placement | None] = list(cfg.eval_placements)
        seeds = [seed] * len(plist)
    elif placements == "random":
        if episodes < 1:
            raise ValueError(f"episodes must be at least 1, got {episodes}")
        rng = np.random.default_rng(seed)
        plist = [cfg.train_placements.sample(cfg.nominal, rng) for _ in range(episodes)]
        seeds = [seed + i for i in range(episodes)]
    else:
        raise ValueError(f"placements must be 'eval' or 'random', got {placements!r}")
    rows, kept = [], []
    for i, (p, s) in enumerate(progress_bar(list(zip(plist, seeds)), progress, desc=f"eval {cfg.name}",
                                            unit="episode")):
        ep = run_episode(env, policy, placement=p, seed=s, video=i < video_episodes)
        log.info("%s %s episode %d at %s: %s", cfg.name, policy.name, i, p, "success" if ep.success else "failure")
        rows.append({"placement": [p.x, p.y, p.yaw], "success": ep.success})
        kept.append(ep)
    n_ok = sum(r["success"] for r in rows)
    res = EvalResult(cfg.name, policy.name, placements, len(rows), n_ok, n_ok / len(rows), rows)
    return res, kept
