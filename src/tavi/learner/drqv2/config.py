"""Settings of the DrQ-v2 learner (defaults: the paper's Appendix, except where stated)."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class DrQv2Config:
    """DrQ-v2 (DDPG, clipped double Q, n-step returns, scheduled exploration noise) on feature vectors.

    Paper defaults: Adam 1e-4, exploration std 0.1 (clip 0.3), tau 0.01, actor updated every 4 env steps, critic
    every 2, target every 4, batch 256, buffer 150 000, n-step 3, discount 0.99.

    ``terminal_at_end``: the task is judged on its last frames and every episode has the same length, so by default
    the episode's last transition is terminal (no bootstrap past it: learner-audit B3, a bootstrap from the static
    end state drifts the critic's targets). False treats the time limit as a truncation, as DrQ-v2 does on DMC.
    The replay buffer stores raw OT rewards; they are multiplied by the run's reward scale
    (:class:`tavi.learner.agent.RewardScale`) when sampled, so every transition sees the same scale.
    """

    lr: float = 1e-4
    hidden_dim: int = 256
    feature_dim: int = 64
    batch_size: int = 256
    buffer_size: int = 150_000
    nstep: int = 3
    discount: float = 0.99
    tau: float = 0.01
    critic_every: int = 2
    actor_every: int = 4
    target_every: int = 4
    std_start: float = 0.1
    std_end: float = 0.1
    std_steps: int = 1
    std_clip: float = 0.3
    seed_steps: int = 1000  # no updates before this many env steps
    ou_steps: int = 1000  # OU noise replaces the actor's output for the first exploration steps
    ou_sigma: float = 0.8
    ou_theta: float = 0.15
    ou_dt: float = 0.01
    terminal_at_end: bool = True

    def __post_init__(self):
        for f in ("hidden_dim", "feature_dim", "batch_size", "buffer_size", "nstep", "critic_every", "actor_every",
                  "target_every", "std_steps"):
            if getattr(self, f) < 1:
                raise ValueError(f"drqv2.{f} must be >= 1, got {getattr(self, f)}")
        for f in ("seed_steps", "ou_steps", "std_start", "std_end", "std_clip", "ou_sigma", "ou_theta"):
            if getattr(self, f) < 0:
                raise ValueError(f"drqv2.{f} must be >= 0, got {getattr(self, f)}")
        if not 0 < self.lr or not 0 < self.tau <= 1 or not 0 < self.discount <= 1 or self.ou_dt <= 0:
            raise ValueError("drqv2.lr and ou_dt must be > 0, tau and discount in (0, 1]")

    def std(self, step: int) -> float:
        """Linear schedule from ``std_start`` to ``std_end`` over ``std_steps`` env steps."""
        w = min(max(step / max(self.std_steps, 1), 0.0), 1.0)
        return self.std_start + w * (self.std_end - self.std_start)

    def to_dict(self) -> dict:
        return asdict(self)
