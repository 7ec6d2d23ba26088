"""The main job (``tavi run`` / ``make run``): the paper's whole method on one simulated task."""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

from .data import record_demo, save_demo, write_video
from .io import atomic_file
from .envs import TaviEnv
from .evaluation import OpenLoopPolicy, evaluate
from .tasks import DEFAULT_TASK

log = logging.getLogger(__name__)


def write_json(obj, path: str | os.PathLike) -> Path:
    """Write JSON atomically."""
    path = Path(path)
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2) + "\n")
    return path


def run_main(task: str = DEFAULT_TASK, out: str | os.PathLike = "runs/default", seed: int = 0,
             quick: bool = False, steps: int | None = None, progress: bool = True,
             learner: dict | None = None) -> dict:
    """The whole method on one task: expert demo → image encoder → online TAVI training → evaluation → report.

    Args:
        quick: tiny sizes (encoder and RL steps), to check that everything runs in well under a minute.
        steps: env steps of online training (default 10 000, the paper's ~30-minute budget; 300 with ``quick``).
        learner: other :class:`~tavi.learner.online.TrainConfig` settings (``policy_inputs``,
            ``arm_offset_window``, ``finite_horizon``, ``learner``...), with DrQ-v2's under ``agent`` and the
            held-offset learner's under ``held_offset`` (dicts of :class:`~tavi.learner.drqv2.DrQv2Config` /
            :class:`~tavi.learner.held_offset.HeldOffsetConfig` fields, or config objects); default: the paper's.

    Writes into ``out``: ``demo.h5``/``demo.mp4``, ``encoders/``, ``train/`` (the training run), ``eval/`` videos,
    ``results.json`` and ``report.html``.
    """
    from .encoders.cli import train_command
    from .evaluation.report import write_report
    from .learner.drqv2 import DrQv2Config
    from .learner.features import OPTIONAL_INPUTS, POLICY_INPUTS
    from .learner.held_offset import HeldOffsetConfig
    from .learner.online import TrainConfig, check_learner_inputs, train_tavi
    from .learner.policy import ResidualPolicy

    t0 = time.perf_counter()
    # settings are checked before the demo and the encoder are made
    n_steps = steps if steps is not None else (300 if quick else 10_000)
    learner = dict(learner or {})
    allowed = {f.name for f in fields(TrainConfig)} - {"task", "steps", "seed", "image_encoder", "video_every"}
    bad = sorted(set(learner) - allowed)
    if bad:
        raise ValueError(f"unknown learner settings for tavi run: {bad}; allowed: {sorted(allowed)}")
    agent = {**({"seed_steps": 100, "ou_steps": 100, "batch_size": 64} if quick else {}), **learner.pop("agent", {})}
    try:
        agent_cfg = DrQv2Config(**agent)
        if isinstance(learner.get("held_offset"), dict):
            learner["held_offset"] = HeldOffsetConfig(**learner["held_offset"])
    except TypeError as e:
        raise ValueError(f"unknown agent or held_offset setting: {e}") from None
    inputs = tuple(learner.get("policy_inputs", POLICY_INPUTS))
    if not inputs or set(inputs) - set(POLICY_INPUTS + OPTIONAL_INPUTS):
        raise ValueError(f"policy inputs must be a non-empty subset of {POLICY_INPUTS + OPTIONAL_INPUTS}, "
                         f"got {inputs}")
    check_learner_inputs(learner.get("learner", "drqv2"), learner.get("held_offset", HeldOffsetConfig()), inputs)
    # the remaining settings are checked by a config without the encoder (made further down) and so without image
    # inputs
    TrainConfig(task=task, steps=n_steps, seed=seed, agent=agent_cfg,
                **{**learner, "policy_inputs": ("proprio",), "reward_features": "tactile", "learner": "drqv2"})
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = TaviEnv(task, render_mode="rgb_array")

    # 1. the expert demonstration
    demo, frames = record_demo(env, seed=seed, video=True)
    save_demo(demo, out / "demo.h5")
    write_video(frames, out / "demo.mp4")
    log.info("recorded %s demonstration: %d steps, success=%s", task, len(demo), demo.metadata["success"])

    # 2. the image encoder (TAVI loss) on the task's demonstrations
    enc_kwargs = {"demos": 4, "steps": 30} if quick else {}
    enc = train_command(task, "image", "tavi", out=out / "encoders" / "image_tavi.pt", seed=seed,
                        root=out / "encoders", progress=progress, **enc_kwargs)
    t_enc = time.perf_counter() - t0

    # 3. online residual RL with the OT reward
    cfg = TrainConfig(task=task, steps=n_steps, seed=seed, image_encoder=enc["path"], agent=agent_cfg,
                      video_every=0 if quick else 25, **learner)
    trainer = train_tavi(cfg, out / "train", progress=progress)
    t_train = time.perf_counter() - t0 - t_enc

    # 4. evaluation at the 10 evaluation placements: TAVI against its open-loop base policy
    policy = ResidualPolicy(out / "train")
    eval_env = TaviEnv(task, image_size=cfg.image_size, render_mode="rgb_array")
    tavi_res, eps = evaluate(eval_env, policy, placements="eval", seed=seed, video_episodes=2)
    videos = [str(write_video(ep.frames, out / "eval" / f"tavi_{i:02d}.mp4")) for i, ep in enumerate(eps[:2])]
    fast = TaviEnv(task, render_image=False)
    base_res, _ = evaluate(fast, OpenLoopPolicy(demo.actions), placements="eval", seed=seed)
    for e in (env, eval_env, fast):
        e.close()

    wall = time.perf_counter() - t0
    results = {
        "task": task, "method": "tavi", "learner": cfg.learner, "seed": seed, "quick": quick,
        "success_rate": tavi_res.success_rate, "base_success_rate": base_res.success_rate,
        "successes": tavi_res.successes, "base_successes": base_res.successes, "episodes": tavi_res.episodes,
        "env_steps": trainer.global_step, "train_episodes": trainer.episode,
        "train_success_last20": float(np.mean([h["success"] for h in trainer.history[-20:]])),
        "encoder": enc["path"], "wall_s": round(wall, 1), "encoder_s": round(t_enc, 1),
        "train_s": round(t_train, 1), "train_config": cfg.to_dict(),
        "per_episode": {"tavi": tavi_res.per_episode, "openloop": base_res.per_episode},
    }
    write_json(results, out / "results.json")
    table = {"TAVI": {"successes": tavi_res.successes, "episodes": tavi_res.episodes},
             "open-loop base policy": {"successes": base_res.successes, "episodes": base_res.episodes}}
    report_fields = {k: v for k, v in results.items() if k != "per_episode"}
    write_report(out, {**report_fields, "table": table}, trainer.history, trainer.examples,
                 video=videos[0] if videos else None)
    return results


def demo_actions(task: str, seed: int = 0) -> np.ndarray:
    """Actions of the nominal expert demonstration, recorded on the fly (no images needed)."""
    env = TaviEnv(task, render_image=False)
    demo, _ = record_demo(env, seed=seed)
    env.close()
    return demo.actions
