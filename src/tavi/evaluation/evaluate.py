"""Run policies at the evaluation or random conditions (placement + hidden physics) and count successes."""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field

import numpy as np

from ..envs import TaviEnv
from ..tasks import Condition, Physics, Placement
from .policies import Policy

log = logging.getLogger(__name__)


@dataclass
class Episode:
    """One rollout. ``frames`` are only kept when asked for (videos)."""

    placement: Placement
    success: bool
    steps: int
    broken: bool = False
    physics: Physics | None = None
    observations: list[dict] = field(default_factory=list, repr=False)
    actions: list[np.ndarray] = field(default_factory=list, repr=False)
    frames: list[np.ndarray] = field(default_factory=list, repr=False)


def run_episode(
    env: TaviEnv,
    policy: Policy,
    placement: Placement | None = None,
    seed: int | None = None,
    record: bool = False,
    video: bool = False,
    condition: Condition | None = None,
) -> Episode:
    """Roll ``policy`` out for one full episode; success is the task's test at the last step.

    ``condition`` (placement and hidden physics) takes precedence over ``placement`` (which runs at the task's
    nominal physics); with neither, the environment samples a condition from ``seed``."""
    options = {"condition": condition} if condition is not None else {"placement": placement}
    obs, info = env.reset(seed=seed, options=options)
    policy.reset(info["placement"])
    ep = Episode(placement=info["requested_placement"], success=False, steps=0, physics=env.condition.physics)
    if record:
        ep.observations.append(obs)
    if video:
        ep.frames.append(env.render())
    truncated, step = False, 0
    while not truncated:
        action = policy.act(obs, step)
        obs, _, _, truncated, info = env.step(action)
        step += 1
        if record:
            ep.observations.append(obs)
            ep.actions.append(env.target)
        if video:
            ep.frames.append(env.render())
    ep.success, ep.steps, ep.broken = bool(info["success"]), step, bool(info.get("broken", False))
    return ep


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
) -> tuple[EvalResult, list[Episode]]:
    """Evaluate a policy on conditions (placement + hidden physics) of the env's task and variation regime.

    Args:
        placements: ``"eval"`` for the regime's 10 fixed evaluation conditions (:meth:`Task.eval_conditions`),
            ``"random"`` for ``episodes`` conditions drawn from the regime's distribution with ``seed``.
        video_episodes: how many of the first episodes keep rendered frames.

    Each row of ``per_episode`` holds the placement, the hidden physics (mass kg, friction, break force N or None
    when unbreakable), success and whether the object broke.
    """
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
    for i, (c, s) in enumerate(zip(conds, seeds)):
        ep = run_episode(env, policy, seed=s, video=i < video_episodes, condition=c)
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
    res = EvalResult(cfg.name, policy.name, placements, len(rows), n_ok, n_ok / len(rows), rows)
    return res, kept
