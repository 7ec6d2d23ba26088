"""Run policies at the evaluation or random conditions (placement + hidden physics) and count successes."""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np

from ..envs import TaviEnv
from ..envs.rollout import Episode, Policy, run_episode
from ..tasks import Condition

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
    object: str = "original"  # the task's object the episodes ran on (tavi.tasks.object_names)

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
    final_frames: bool = False,
) -> tuple[EvalResult, list[Episode]]:
    """Evaluate a policy on conditions (placement + hidden physics) of the env's task and variation regime.

    Args:
        placements: ``"eval"`` for the regime's 10 fixed evaluation conditions (:meth:`Task.eval_conditions`),
            ``"random"`` for ``episodes`` conditions drawn from the regime's distribution with ``seed``.
        video_episodes: how many of the first episodes keep rendered frames.
        progress: show a bar of the episodes on stderr.
        final_frames: every episode keeps at least its rendered final frame (``frames[-1]``).

    Each row of ``per_episode`` holds the placement, the hidden physics (mass kg, friction, break force N or None
    when unbreakable), success and whether the object broke.
    """
    from .._progress import progress_bar

    cfg = env.config
    task = env.task
    if placements == "eval":
        conds: list[Condition] = list(task.eval_conditions())
        seeds = [seed] * len(conds)
    elif placements == "random":
        if episodes < 1:
            raise ValueError(f"episodes must be at least 1, got {episodes}")
        rng = np.random.default_rng(seed)
        conds = [task.sample_condition(rng) for _ in range(episodes)]
        seeds = [seed + i for i in range(episodes)]
    else:
        raise ValueError(f"placements must be 'eval' or 'random', got {placements!r}")
    rows, kept = [], []
    for i, (c, s) in enumerate(progress_bar(list(zip(conds, seeds)), progress, desc=f"eval {cfg.name}",
                                            unit="episode")):
        ep = run_episode(env, policy, seed=s, video=i < video_episodes, condition=c, final_frame=final_frames)
        p, f = c.placement, c.physics
        log.info("%s %s episode %d at %s: %s", cfg.name, policy.name, i, c, "success" if ep.success else "failure")
        rows.append({
            "placement": [p.x, p.y, p.yaw],
            "physics": None if f is None else {
                "mass": f.mass, "friction": f.friction,
                "break_force": f.break_force if np.isfinite(f.break_force) else None,
            },
            "success": ep.success,
            "broken": ep.broken,
        })
        kept.append(ep)
    n_ok = sum(r["success"] for r in rows)
    res = EvalResult(cfg.name, policy.name, placements, len(rows), n_ok, n_ok / len(rows), rows,
                     getattr(task, "object_name", "original"))
    return res, kept
