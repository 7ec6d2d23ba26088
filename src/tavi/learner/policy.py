"""A trained TAVI run as a policy: open-loop base + the actor's mean offset (no exploration noise)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from ..tasks import Placement
from .online import CHECKPOINT, TaviTrainer, TrainConfig
from .residual import compose_action


class ResidualPolicy:
    """Load a run directory written by :func:`tavi.learner.online.train_tavi` and act with the actor's mean."""

    name = "tavi"

    def __init__(self, run_dir: str | Path):
        run_dir = Path(run_dir)
        for f in ("config.json", CHECKPOINT):
            if not (run_dir / f).is_file():
                raise ValueError(f"{run_dir} is not a TAVI run directory: {f} is missing")
        self.config = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
        self.trainer = TaviTrainer(self.config, run_dir)
        self.trainer.load_state_dict(torch.load(run_dir / CHECKPOINT, weights_only=False))
        self.name = f"tavi:{run_dir.name}"

    @property
    def task(self) -> str:
        return self.config.task

    def reset(self, placement: Placement) -> None:
        self.trainer.agent.episode_start()

    def act(self, obs: dict, step: int) -> np.ndarray:
        tr = self.trainer
        vec, _ = tr.policy_vector(obs, step)
        out = tr.agent.act(vec, step, eval_mode=True, scale=tr.action_scale(step))
        return compose_action(tr.base_action(step), out, tr.scale, tr.mask, tr.low, tr.high, tr.pivot)
