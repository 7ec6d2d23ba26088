"""A trained run as a policy that needs only what the run saved (``policy.pt`` and the encoder files): the agent's
acting part, the feature normalisation, the base actions, the offset mask and scale, the rotation pivot and the arm
offset window. No env, no expert rollout, no replay buffer, nothing written."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from ..io import InputError
from ..tasks import ORIGINAL_OBJECT, Placement
from .agent import EpisodeStart
from .config import resolve
from .features import FeatureExtractor
from .learners import agent_from_policy_state
from .residual import compose_action
from .trainer import POLICY, POLICY_FORMAT, POLICY_VERSION, action_scale_of


def _np(x):
    return x.numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


class TrainedPolicy:
    """Acts with the agent's evaluation action (DrQ-v2: the actor's mean; held offset: the best posterior mean)
    on top of the open-loop base. ``reset(placement)`` then ``act(obs, step) -> (23,)`` absolute action."""

    def __init__(self, state: dict, run_dir: Path, device: str | None = None):
        from ..encoders.encoder import load_encoder
        from ..envs.dexterous_env import _action_bounds

        self.run_dir = run_dir
        self.name = f"tavi:{run_dir.name}"
        self.task, self.image_size = state["task"], int(state["image_size"])
        self.method, self.learner, self.variation = state["method"], state["learner"], state["variation"]
        self.object = state.get("object", ORIGINAL_OBJECT)  # policies saved before objects existed: the original
        self.camera_shift = state.get("camera_shift", "none")  # policies saved before the option: none
        encs = []
        for key in ("image_encoder", "tactile_encoder"):
            p = state[key]
            if p:
                path = resolve(p, run_dir)
                if not path.is_file():
                    raise InputError(f"{run_dir / POLICY}: its {key} {path} is missing (the run directory must be "
                                     "moved together with its encoders)")
                encs.append(load_encoder(path))
            else:
                encs.append(None)
        self.features = FeatureExtractor(encs[0], encs[1], tuple(state["policy_inputs"]))
        self.features.load_stats(state["features"])
        self.demo_actions = _np(state["demo_actions"]).astype(np.float64)
        self.arm_weight = _np(state["arm_weight"]).astype(np.float64)
        self.mask, self.scale = _np(state["mask"]).astype(np.float64), _np(state["scale"]).astype(np.float64)
        self.pivot = None if state["pivot"] is None else tuple(state["pivot"])
        self.low, self.high = _action_bounds()
        self.agent = agent_from_policy_state(state["agent"], device)
        self._start_feats = None

    def base_action(self, t: int) -> np.ndarray:
        return self.demo_actions[min(t, len(self.demo_actions) - 1)]

    def reset(self, placement: Placement | None = None) -> None:
        self._start_feats = None

    def act(self, obs: dict, step: int) -> np.ndarray:
        vec, _, self._start_feats = self.features.step_vector(obs, self.base_action(step), step, self._start_feats)
        if step == 0:
            self.agent.episode_start(EpisodeStart(obs, vec), False)
        out = self.agent.act(vec, step, eval_mode=True, scale=action_scale_of(self.arm_weight, step))
        return compose_action(self.base_action(step), out, self.scale, self.mask, self.low, self.high, self.pivot)


def load_policy(run_dir: str | os.PathLike, device: str | None = None) -> TrainedPolicy:
    """The trained policy of a run directory (written by :func:`tavi.learner.trainer.train_tavi`)."""
    run_dir = Path(run_dir)
    path = run_dir / POLICY
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: not a directory (expected a TAVI training run)")
    if not path.is_file():
        raise InputError(f"{path}: missing (not a TAVI training run, or one that has not finished an episode)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001
        raise InputError(f"{path}: not a readable policy file ({type(e).__name__})") from None
    if not isinstance(state, dict) or state.get("format") != POLICY_FORMAT:
        raise InputError(f"{path}: not a TAVI policy file")
    if state.get("version") != POLICY_VERSION:
        raise InputError(f"{path}: policy file version {state.get('version')!r}, expected {POLICY_VERSION}")
    return TrainedPolicy(state, run_dir, device)
