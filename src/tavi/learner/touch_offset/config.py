"""Settings of the touch-offset learner (the measurements behind the defaults: docs/, not here)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal


@dataclass(frozen=True)
class TouchOffsetConfig:
    """The touch-offset learner: a GP contextual bandit over one finger offset per episode, chosen from the pads.

    Attributes:
        touch_threshold: N; the demonstration touches the object while its pads' total normal force exceeds this;
            its hold is its longest run of touching steps.
        read_delay: the offset is chosen this many control steps after the start of the demonstration's hold, from
            the pads at that step (the object's weight has come onto the fingers).
        space: ``grip`` (one squeeze along the task's grip direction, ``Task.grip_direction``, on the run's hand
            dims; the task must define one) or ``mask`` (one offset per hand dim of the run's mask).
        ucb_beta, min_offset_length_scale, shift_prior, seed_episodes, candidates, fit_episodes, extrapolate: the GP
            bandit's settings, as in :class:`tavi.learner.held_offset.HeldOffsetConfig` (shift kernel: the offset
            minus a learned linear map of the context, pulled towards the best episodes' least-squares map).
    """

    touch_threshold: float = 0.2
    read_delay: int = 3
    space: Literal["grip", "mask"] = "mask"
    ucb_beta: float = 1.5
    min_offset_length_scale: float = 0.15
    shift_prior: float = 20.0
    seed_episodes: int = 20
    candidates: int = 4096
    fit_episodes: int = 150
    extrapolate: bool = True

    def __post_init__(self):
        for f in ("seed_episodes", "candidates", "fit_episodes"):
            if getattr(self, f) < 1:
                raise ValueError(f"touch_offset.{f} must be >= 1, got {getattr(self, f)}")
        if self.read_delay < 0 or self.touch_threshold < 0 or self.ucb_beta < 0 or self.shift_prior < 0:
            raise ValueError("touch_offset.read_delay, touch_threshold, ucb_beta and shift_prior must be >= 0")
        if self.space not in ("grip", "mask"):
            raise ValueError(f"touch_offset.space must be grip or mask, got {self.space!r}")
        if self.min_offset_length_scale <= 0:
            raise ValueError(f"touch_offset.min_offset_length_scale must be > 0, got {self.min_offset_length_scale}")

    def bandit(self):
        """The GP bandit's settings (a :class:`~tavi.learner.held_offset.HeldOffsetConfig`, shift kernel)."""
        from ..held_offset import HeldOffsetConfig

        return HeldOffsetConfig(context="image_change", kernel="shift", ucb_beta=self.ucb_beta,
                                min_offset_length_scale=self.min_offset_length_scale, shift_prior=self.shift_prior,
                                seed_episodes=self.seed_episodes, relative_box=0.0, candidates=self.candidates,
                                fit_episodes=self.fit_episodes, extrapolate=self.extrapolate)

    def to_dict(self) -> dict:
        return asdict(self)
