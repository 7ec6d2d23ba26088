"""Settings of the held-offset learner (the measurements behind the defaults: docs/, not here)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

#: ``table_change`` (default): where the object lies on the table, from the first image and the calibrated camera;
#: ``image_change``: where the first image differs from the demonstration's, in image coordinates (no calibration
#: needed: the alternative for a camera without one).
CONTEXTS = ("table_change", "image_change")
WRIST_PRIORS = ("demos", "identity")
#: The image a ``table_change`` context with the demonstrations' wrist prior is taken against (``reference``).
REFERENCES = ("auto", "background", "demo")
#: The least number of demonstrations besides the expert's that calibrate the wrist prior (an affine map of a 2-d
#: context has 3 coefficients per output).
MIN_PRIOR_DEMOS = 5


@dataclass(frozen=True)
class HeldOffsetConfig:
    """The held-offset learner: a GP contextual bandit over one arm offset per episode.

    Attributes:
        context: see :data:`CONTEXTS`.
        change_threshold: summed |RGB difference| (0-765) of a pixel that counts as changed.
        change_moments: image_change: how many of the moments (centroid x, y, mass, xx, yy, xy) make the context.
        kernel: the GP critic's kernel: relative (table_change only; the payoff is a function of the offset
            relative to the object's estimated shift), shift (the offset minus a learned linear map of the
            context, plus a slow dependence on the context), or auto (relative for table_change, else shift).
        ucb_beta: training picks the candidate with the best mean + ucb_beta * std (standardised returns).
        min_offset_length_scale: lower bound of the GP's length scales along the offset dims (actor units).
        shift_prior: shift kernel: weight of |A - A_prior|² in the fit (A_prior: identity for table_change, else
            the least-squares map of the best quarter of the episodes).
        seed_episodes: uniform random offsets before the first fit.
        relative_box: table_change: > 0 confines the offsets to this half-width (actor units) around the object's
            estimated shift; 0: the whole box.
        prior_box: the relative box's half-width around a demonstrations' wrist prior (``wrist_prior``), whose
            estimate is closer than the identity's.
        candidates: candidate offsets searched for the best (a fixed set, drawn once from the seed).
        fit_episodes: the GP's hyperparameters are fitted on at most this many episodes (the newest half of them and
            a seeded random draw of the older ones), and its posterior conditioned on every episode: the cost of a
            refit stops growing with the cube of the episodes (a long run on a real rig). Runs of up to this many
            episodes fit on all of them.
        extrapolate: shift kernel: a context beyond the range of the episodes' contexts so far (per entry) gets the
            choice at the nearest context within it, moved along the learned shift map A by the difference (and
            clipped to the box); False: the GP's choice there (its posterior reverts to the prior away from the data).
        wrist_prior: table_change: ``demos`` (when the run has at least :data:`MIN_PRIOR_DEMOS` demonstrations
            besides the expert's, as ``tavi run`` records): the object's estimated shift is the least-squares affine
            map from those demonstrations' first-image contexts to their wrist offsets (from the expert's) at first
            touch, the relative box around it has the half-width ``prior_box``, and the relative kernel's fixed map is
            its slope; ``identity`` (or too few demonstrations): the context less the mean of the episodes'
            contexts, mapped one to one.
        reference: with the demonstrations' wrist prior, the image the ``table_change`` context is the change
            against: ``background`` (the per-pixel median of the demonstrations' first images: the scene without
            the object, which lies elsewhere in each; the context is then where the object is, with no
            cancellation where it overlaps the demonstration's), ``demo`` (the expert demonstration's first
            image, as without a prior) or ``auto`` (whichever of the two predicts the demonstrations' wrists
            better, by leave-one-out error: few demonstrations of a large object leave it on the median).
    """

    context: Literal["table_change", "image_change"] = "table_change"
    change_threshold: float = 30.0
    change_moments: int = 2
    kernel: Literal["auto", "shift", "relative"] = "auto"
    ucb_beta: float = 1.5
    min_offset_length_scale: float = 0.15
    shift_prior: float = 20.0
    seed_episodes: int = 20
    relative_box: float = 0.75
    prior_box: float = 0.1
    candidates: int = 4096
    fit_episodes: int = 150
    extrapolate: bool = False
    wrist_prior: Literal["demos", "identity"] = "demos"
    reference: Literal["auto", "background", "demo"] = "auto"

    def __post_init__(self):
        if self.context not in CONTEXTS:
            raise ValueError(f"held_offset.context must be one of {CONTEXTS}, got {self.context!r}")
        for f in ("change_moments", "seed_episodes", "candidates", "fit_episodes"):
            if getattr(self, f) < 1:
                raise ValueError(f"held_offset.{f} must be >= 1, got {getattr(self, f)}")
        if self.change_moments > 6:
            raise ValueError(f"held_offset.change_moments must be 1..6, got {self.change_moments}")
        if self.kernel not in ("auto", "shift", "relative"):
            raise ValueError(f"held_offset.kernel must be auto, shift or relative, got {self.kernel!r}")
        if self.kernel == "relative" and self.context != "table_change":
            raise ValueError("held_offset.kernel relative needs context table_change (the object's shift in offset "
                             f"units), got context {self.context!r}")
        if self.wrist_prior not in WRIST_PRIORS:
            raise ValueError(f"held_offset.wrist_prior must be one of {WRIST_PRIORS}, got {self.wrist_prior!r}")
        if self.reference not in REFERENCES:
            raise ValueError(f"held_offset.reference must be one of {REFERENCES}, got {self.reference!r}")
        if min(self.relative_box, self.prior_box, self.ucb_beta, self.shift_prior, self.change_threshold) < 0:
            raise ValueError("held_offset.relative_box, prior_box, ucb_beta, shift_prior and change_threshold must be "
                             ">= 0")
        if self.min_offset_length_scale <= 0:
            raise ValueError(f"held_offset.min_offset_length_scale must be > 0, got {self.min_offset_length_scale}")

    @property
    def gp_kernel(self) -> str:
        """The kernel in use: ``kernel``, with auto resolved."""
        if self.kernel != "auto":
            return self.kernel
        return "relative" if self.context == "table_change" else "shift"

    def to_dict(self) -> dict:
        return asdict(self)
