"""The registry of learners: how a run's config and :class:`~tavi.learner.agent.LearnerSetup` make an agent, and how
a saved policy state makes an acting agent again. Adding a learner is an entry in :data:`LEARNERS` and, for its
acting part, in :data:`AGENT_KINDS`."""

from __future__ import annotations

from typing import Callable

import numpy as np

from .agent import Agent, LearnerSetup
from .drqv2 import DrQv2Agent
from .held_offset import (HeldOffsetAgent, ImageChangeContext, TableChangeContext, background_image, fit_wrist_prior,
                          wrist_prior_loo_error)
from .residual import ACTION_DIM, ARM_DIMS, HAND_DIMS
from .touch_offset import TouchOffsetAgent
from .two_level import TwoLevelAgent


def _part(mask: np.ndarray, dims: slice, what: str) -> np.ndarray:
    out = np.zeros_like(np.asarray(mask, np.float64))
    out[dims] = np.asarray(mask, np.float64)[dims]
    if not out.any():
        raise ValueError(f"the offset mask has no {what} dims for this learner; set residual_dims")
    return out


def _drqv2(cfg, setup: LearnerSetup, mask: np.ndarray) -> DrQv2Agent:
    c = cfg.drqv2
    return DrQv2Agent(setup.obs_dim, ACTION_DIM, c, mask=mask, seed=setup.seed,
                      capacity=min(c.buffer_size, setup.steps + 1000), reward_scale=setup.reward_scale)


def _held_offset(cfg, setup: LearnerSetup, mask: np.ndarray) -> HeldOffsetAgent:
    c = cfg.held_offset
    if c.context == "table_change":
        context = TableChangeContext(setup.demo_first_image, setup.camera, setup.object_height,
                                     setup.arm_offset_scale, c.change_threshold)
    else:
        context = ImageChangeContext(setup.demo_first_image, c.change_threshold, c.change_moments)
    prior = None
    if c.context == "table_change" and c.wrist_prior == "demos" and setup.demo_wrist is not None:
        prior_context = context
        if c.reference != "demo":  # against the scene without the object, seen in the demos' first images
            images = np.concatenate([np.asarray(setup.demo_first_image)[None], np.asarray(setup.demo_wrist[0])])
            background = TableChangeContext(background_image(images), setup.camera, setup.object_height,
                                            setup.arm_offset_scale, c.change_threshold)
            if c.reference == "background" or (wrist_prior_loo_error(background, *setup.demo_wrist)
                                                < wrist_prior_loo_error(context, *setup.demo_wrist)):
                prior_context = background
        prior = fit_wrist_prior(prior_context, *setup.demo_wrist)
        if prior is not None:
            context = prior_context
    return HeldOffsetAgent(setup.obs_dim, ACTION_DIM, c, mask=mask, seed=setup.seed, context=context,
                           wrist_prior=prior)


def _touch_offset(cfg, setup: LearnerSetup, mask: np.ndarray) -> TouchOffsetAgent:
    if "tactile" in cfg.inputs and setup.tactile_slice is None:
        raise ValueError("the touch_offset learner reads the raw per-pad forces of the policy input; it does not "
                         "work with a tactile encoder (drop --tactile-encoder)")
    direction = None
    if cfg.touch_offset.space == "grip":
        if setup.grip_direction is None:
            raise ValueError("touch_offset.space grip needs a task with a grip direction; use --touch-offset.space mask")
        d = np.zeros(ACTION_DIM)
        d[:16] = np.asarray(setup.grip_direction, np.float64)
        d *= mask > 0
        if not d.any():
            raise ValueError("the task's grip direction moves none of the run's hand dims; use --touch-offset.space "
                             "mask or set residual_dims")
        direction = d / np.abs(d).max()
    return TouchOffsetAgent(setup.obs_dim, ACTION_DIM, cfg.touch_offset, mask=mask, seed=setup.seed,
                            demo_touch=setup.demo_touch, tactile_slice=setup.tactile_slice, direction=direction,
                            tactile_stats=setup.tactile_stats)


#: learner name -> (config, setup) -> agent. "drqv2": the paper's per-step residual on the run's whole offset mask;
#: "held_offset": one arm offset per episode from the first frame, on the mask's arm dims; "two_level": the held
#: offset on the arm dims and DrQ-v2 on the hand dims, one OT reward; "touch_offset": one finger offset per episode
#: from the pads, on the hand dims; "held_touch": the held offset on the arm dims and the touch offset on the hand
#: dims, one OT reward.
LEARNERS: dict[str, Callable[..., Agent]] = {
    "drqv2": lambda cfg, s: _drqv2(cfg, s, s.mask),
    "held_offset": lambda cfg, s: _held_offset(cfg, s, _part(s.mask, ARM_DIMS, "arm")),
    "two_level": lambda cfg, s: TwoLevelAgent({
        "held_offset": _held_offset(cfg, s, _part(s.mask, ARM_DIMS, "arm")),
        "drqv2": _drqv2(cfg, s, _part(s.mask, HAND_DIMS, "hand"))}),
    "touch_offset": lambda cfg, s: _touch_offset(cfg, s, _part(s.mask, HAND_DIMS, "hand")),
    "held_touch": lambda cfg, s: TwoLevelAgent({
        "held_offset": _held_offset(cfg, s, _part(s.mask, ARM_DIMS, "arm")),
        "touch_offset": _touch_offset(cfg, s, _part(s.mask, HAND_DIMS, "hand"))}),
}
#: Which settings sections each learner reads (a setting in another section is an error at the CLI).
LEARNER_SECTIONS = {"drqv2": ("drqv2",), "held_offset": ("held_offset",), "two_level": ("drqv2", "held_offset"),
                    "touch_offset": ("touch_offset",), "held_touch": ("held_offset", "touch_offset")}
AGENT_KINDS = {"drqv2": DrQv2Agent, "held_offset": HeldOffsetAgent, "two_level": TwoLevelAgent,
               "touch_offset": TouchOffsetAgent}


def check_learner(cfg, mask: np.ndarray) -> None:
    """The learner's needs from the run's offset mask, checked before any work (clear errors)."""
    if cfg.learner not in LEARNERS:
        raise ValueError(f"learner must be one of {tuple(LEARNERS)}, got {cfg.learner!r}")
    if cfg.learner in ("held_offset", "two_level", "held_touch"):
        arm = _part(mask, ARM_DIMS, "arm")
        if cfg.held_offset.context == "table_change" and not arm[16:18].any():
            raise ValueError("the held_offset learner's table_change context moves the wrist's x and y (dims 16 "
                             "and 17); the offset mask has neither")
    if cfg.learner in ("two_level", "touch_offset", "held_touch"):
        _part(mask, HAND_DIMS, "hand")


def make_agent(cfg, setup: LearnerSetup) -> Agent:
    """The agent of ``cfg.learner`` (a :class:`~tavi.learner.config.TrainConfig`)."""
    if cfg.learner not in LEARNERS:
        raise ValueError(f"learner must be one of {tuple(LEARNERS)}, got {cfg.learner!r}")
    return LEARNERS[cfg.learner](cfg, setup)


def policy_state_of(agent) -> dict:
    """``{"kind": ..., "state": agent.policy_state()}`` for any registered agent type."""
    kind = next((k for k, cls in AGENT_KINDS.items() if type(agent) is cls), None)
    if kind is None:
        raise ValueError(f"{type(agent).__name__} is not a registered agent type")
    return {"kind": kind, "state": agent.policy_state()}


def agent_from_policy_state(s: dict, device: str | None = None):
    """The acting agent of a :func:`policy_state_of` dict."""
    if not isinstance(s, dict) or s.get("kind") not in AGENT_KINDS:
        raise ValueError(f"unknown agent kind {s.get('kind') if isinstance(s, dict) else s!r}")
    return AGENT_KINDS[s["kind"]].from_policy_state(s["state"], device)
