"""Optimal-transport reward (paper §III-B, §IV-C).

Given features of an episode's frames ``x`` (T, d) and of the expert demonstration's frames ``y`` (M, d):

1. choose the frames to match: the last ``N`` episode frames and the last ``K`` expert frames (the paper's default
   is N = 10 episode frames against the K = 1 last expert frame; ``None`` means all frames, FISH-style);
2. cost ``C_ij = 1 - cos(x_i, y_j)`` (cosine distance, in [0, 2]);
3. transport plan ``P`` with uniform marginals ``a = 1/N``, ``b = 1/K`` by entropic OT (Sinkhorn, POT's
   log-domain solver), regularisation ``reg * max(C)`` so that the setting is relative to the cost scale;
4. reward of matched episode step ``i``: ``r_i = -scale * sum_j P_ij C_ij``. Steps that are not matched get 0.

With K = 1 the only plan with those marginals is ``P_i1 = 1/N`` whatever the regularisation, so the reward is
exactly ``-scale * (1 - cos(x_i, y_last)) / N``: a goal-image cosine reward. The solver is skipped there.

:class:`OTRewarder` (stand-alone use) sets the reward scale after the first episode so that its rewards sum to
``-target_sum`` (FISH and the reference implementation use 10), then freezes it; the trainer instead sets it from
the first few episodes (:class:`tavi.learner.agent.RewardScale`).
"""

from __future__ import annotations

from dataclasses import dataclass

import logging

import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RewardConfig:
    """Settings of the OT reward.

    Attributes:
        episode_frames: match the last N episode frames (None: all).
        expert_frames: against the last K expert frames (None: all).
        reg: entropic regularisation, relative to the largest cost of the matrix.
        num_iter: Sinkhorn iterations at most.
        target_sum: after the first episode the scale is set so that its rewards sum to ``-target_sum``.
    """

    episode_frames: int | None = 10
    expert_frames: int | None = 1
    reg: float = 0.05
    num_iter: int = 1000
    target_sum: float = 10.0

    def __post_init__(self):
        for name in ("episode_frames", "expert_frames"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, int) or v < 1):
                raise ValueError(f"RewardConfig.{name} must be a positive integer or None, got {v!r}")
        if not self.reg > 0:
            raise ValueError(f"RewardConfig.reg must be positive, got {self.reg!r}")


def _as_features(name: str, f) -> np.ndarray:
    a = np.asarray(f, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"{name} features must have shape (frames, dim) with both > 0, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} features contain NaN or infinite values")
    return a


def cosine_cost(x: np.ndarray, y: np.ndarray, eps: float = 1e-8) -> np.ndarray:
    """(T, M) cosine distances ``1 - cos(x_i, y_j)`` between rows of x (T, d) and y (M, d)."""
    xn = x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), eps)
    yn = y / np.maximum(np.linalg.norm(y, axis=1, keepdims=True), eps)
    return 1.0 - xn @ yn.T


def ot_plan(cost: np.ndarray, reg: float, num_iter: int = 1000) -> np.ndarray:
    """Entropic transport plan with uniform marginals; ``reg`` is relative to ``max(cost)``."""
    import ot

    n, m = cost.shape
    a, b = np.full(n, 1.0 / n), np.full(m, 1.0 / m)
    if m == 1 or n == 1:  # the marginals fix the plan
        return np.outer(a, b)
    scale = float(cost.max())
    if scale <= 0:
        return np.outer(a, b)
    plan, info = ot.sinkhorn(a, b, cost, reg * scale, method="sinkhorn_log", numItermax=num_iter, stopThr=1e-9,
                             log=True, warn=False)
    err = float(info["err"][-1]) if info.get("err") else 0.0
    if err > 1e-6:
        log.warning("Sinkhorn stopped after %d iterations with marginal error %.2g (reg %.3g)", num_iter, err, reg)
    return plan


def ot_rewards(
    episode: np.ndarray, expert: np.ndarray, config: RewardConfig = RewardConfig(), scale: float = 1.0
) -> tuple[np.ndarray, dict]:
    """Per-step OT rewards.

    Args:
        episode: (T, d) features of the episode's frames (observation after each step, in order).
        expert: (M, d) features of the expert demonstration's frames.
        config: frame selection and solver settings.
        scale: reward scale.

    Returns:
        rewards (T,) float64, zero on unmatched steps; and a dict with the ``cost`` matrix, the ``plan`` and the
        indices of the matched episode (``episode_idx``) and expert (``expert_idx``) frames.
    """
    x = _as_features("episode", episode)
    y = _as_features("expert", expert)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"episode features have dim {x.shape[1]} but expert features have dim {y.shape[1]}")
    n = len(x) if config.episode_frames is None else min(config.episode_frames, len(x))
    k = len(y) if config.expert_frames is None else min(config.expert_frames, len(y))
    ei, xi = np.arange(len(x) - n, len(x)), np.arange(len(y) - k, len(y))
    cost = cosine_cost(x[ei], y[xi])
    plan = ot_plan(cost, config.reg, config.num_iter)
    rewards = np.zeros(len(x))
    rewards[ei] = -scale * np.sum(plan * cost, axis=1)
    return rewards, {"cost": cost, "plan": plan, "episode_idx": ei, "expert_idx": xi}


class OTRewarder:
    """OT reward against one expert demonstration, with the scale set after the first episode and then frozen."""

    def __init__(self, expert_features: np.ndarray, config: RewardConfig = RewardConfig()):
        self.expert = _as_features("expert", expert_features)
        self.config = config
        self.scale: float | None = None

    def __call__(self, episode_features: np.ndarray) -> tuple[np.ndarray, dict]:
        if self.scale is None:
            raw, info = ot_rewards(episode_features, self.expert, self.config, 1.0)
            total = abs(raw.sum())
            self.scale = self.config.target_sum / total if total > 1e-12 else 1.0
            return raw * self.scale, info
        return ot_rewards(episode_features, self.expert, self.config, self.scale)

    def state_dict(self) -> dict:
        return {"scale": self.scale}

    def load_state_dict(self, state: dict) -> None:
        self.scale = state["scale"]
