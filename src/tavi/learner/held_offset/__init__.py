"""The episode-level learner: one arm offset per episode from the first frame, a GP contextual bandit."""

from .agent import (ARM_XY_DIMS, HeldOffsetAgent, ImageChangeContext, TableChangeContext, background_image,
                    context_from_dict, fit_wrist_prior, image_change_moments, wrist_prior_loo_error)
from .config import CONTEXTS, MIN_PRIOR_DEMOS, REFERENCES, WRIST_PRIORS, HeldOffsetConfig
from .gp import GP

__all__ = ["ARM_XY_DIMS", "CONTEXTS", "GP", "HeldOffsetAgent", "HeldOffsetConfig", "ImageChangeContext",
           "MIN_PRIOR_DEMOS", "REFERENCES", "TableChangeContext", "WRIST_PRIORS", "background_image",
           "context_from_dict", "fit_wrist_prior", "image_change_moments", "wrist_prior_loo_error"]
