"""The episode-level learner: one arm offset per episode from the first frame, a GP contextual bandit."""

from .agent import (ARM_XY_DIMS, HeldOffsetAgent, ImageChangeContext, TableChangeContext, context_from_dict,
                    fit_wrist_prior, image_change_moments)
from .config import CONTEXTS, MIN_PRIOR_DEMOS, WRIST_PRIORS, HeldOffsetConfig
from .gp import GP

__all__ = ["ARM_XY_DIMS", "CONTEXTS", "GP", "HeldOffsetAgent", "HeldOffsetConfig", "ImageChangeContext",
           "MIN_PRIOR_DEMOS", "TableChangeContext", "WRIST_PRIORS", "context_from_dict", "fit_wrist_prior",
           "image_change_moments"]
