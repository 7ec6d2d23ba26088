"""The episode-level learner: one arm offset per episode from the first frame, a GP contextual bandit."""

from .agent import (ARM_XY_DIMS, HeldOffsetAgent, ImageChangeContext, TableChangeContext, context_from_dict,
                    image_change_moments)
from .config import CONTEXTS, HeldOffsetConfig
from .gp import GP

__all__ = ["ARM_XY_DIMS", "CONTEXTS", "GP", "HeldOffsetAgent", "HeldOffsetConfig", "ImageChangeContext",
           "TableChangeContext", "context_from_dict", "image_change_moments"]
