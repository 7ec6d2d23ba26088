"""Record a demonstration in simulation by running the task's scripted expert."""

from __future__ import annotations

import numpy as np

from ..envs import TaviEnv
from ..envs.scene import CONTROL_HZ
from ..evaluation.evaluate import run_episode
from ..evaluation.policies import ExpertPolicy
from ..tasks import Placement
from .demo import Demo, Stream


def record_demo(
    env: TaviEnv, placement: Placement | None = None, seed: int = 0, video: bool = False
) -> tuple[Demo, list[np.ndarray]]:
    """Run the expert once (at the task's nominal placement by default) and package it as a :class:`Demo`.

    Returns the demonstration and, if ``video``, the rendered frames (``env`` needs ``render_mode="rgb_array"``).
    """
    placement = placement or env.config.nominal
    ep = run_episode(env, ExpertPolicy(env.task), placement=placement, seed=seed, record=True, video=video)
    obs = ep.observations
    actions = np.asarray(ep.actions, dtype=np.float32)
    n = len(obs)
    ts = np.arange(n) / CONTROL_HZ
    commanded = np.concatenate([np.concatenate([env.config.home_joints, env.config.home_arm])[None], actions])
    streams = {
        "image": Stream(np.stack([o["image"] for o in obs]), ts, "rgb", "front camera"),
        "tactile": Stream(np.stack([o["tactile"] for o in obs]), ts, "N", "15 pads x 4x4 taxels x (x, y, z)"),
        "hand_joints": Stream(np.stack([o["hand_joints"] for o in obs]), ts, "rad", "measured joint angles"),
        "hand_commanded": Stream(commanded[:, :16].astype(np.float32), ts, "rad", "joint targets in execution"),
        "arm_pose": Stream(np.stack([o["arm_pose"] for o in obs]), ts, "m, quaternion wxyz", "palm pose"),
        "arm_commanded": Stream(commanded[:, 16:].astype(np.float32), ts, "m, quaternion wxyz", "palm target"),
    }
    actual = env.placement
    demo = Demo(
        task=env.config.name,
        streams=streams,
        actions=actions,
        action_timestamps=ts[:-1].copy(),
        control_hz=float(CONTROL_HZ),
        metadata={
            "placement": [actual.x, actual.y, actual.yaw],
            "requested_placement": [placement.x, placement.y, placement.yaw],
            "seed": seed,
            "success": ep.success,
            "policy": "expert",
            "image_size": env.image_size,
        },
    )
    return demo, ep.frames
