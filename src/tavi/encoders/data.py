"""Task data for the image encoders: per-demonstration arrays and time-contrastive pairs.

A dataset is a list of :class:`tavi.data.AlignedDemo` (10 Hz, one per demonstration), read from demonstration
files (:func:`encoder_demos`, what ``tavi run`` uses) or from scripted rollouts (:func:`collect_task_demos`). Pairs
``(t, t+k)`` never cross a demonstration boundary: the positive is clamped to the demo's last frame.
"""

from __future__ import annotations

import logging
import os

import numpy as np
from tqdm import tqdm

from ..data.preprocess import AlignedDemo

log = logging.getLogger(__name__)

#: Robot state used by the joint-change loss: 16 hand joints (rad), then palm position (m) and quaternion (w,x,y,z).
STATE_DIM = 23


def demo_from_episode(ep, name: str = "demo", task: str = "") -> AlignedDemo:
    """A recorded :class:`tavi.envs.rollout.Episode` (T+1 observations, T actions) as an :class:`AlignedDemo`;
    the last frame, which has no command of its own, repeats the last command, as a demonstration file's last
    aligned row does."""
    obs = ep.observations
    if not obs or len(ep.actions) != len(obs) - 1:
        raise ValueError("episode must be recorded (run_episode(..., record=True))")
    acts = np.asarray(ep.actions, dtype=np.float32)
    acts = np.concatenate([acts, acts[-1:]], axis=0)
    return AlignedDemo.from_arrays(
        np.stack([o["image"] for o in obs]), np.stack([o["hand_joints"] for o in obs]).astype(np.float32),
        np.stack([o["arm_pose"] for o in obs]).astype(np.float32), acts,
        np.stack([o["tactile"] for o in obs]).astype(np.float32), success=bool(ep.success), name=name, task=task)


def encoder_demos(source) -> list[AlignedDemo]:
    """The encoder's demonstrations: ``source`` is a demonstration path (:func:`tavi.data.training.load_demos`)
    or a list of :class:`AlignedDemo`. All must share one image size (:class:`tavi.io.InputError` otherwise)."""
    from ..data.training import load_demos
    from ..io import InputError

    aligned = load_demos(source) if isinstance(source, (str, os.PathLike)) else list(source)
    sizes = {tuple(d.image.shape[1:]) for d in aligned}
    if len(sizes) > 1:
        raise InputError(f"{source if isinstance(source, (str, os.PathLike)) else 'demo'}: demonstrations with "
                         f"different image sizes {sorted(sizes)}; the encoder needs one")
    for d in aligned:
        if len(d) < 2:
            raise InputError(f"{d.metadata.get('read_from', d.name)}: {len(d)} aligned step(s), a demonstration "
                             "needs at least 2")
    return aligned


def collect_task_demos(task: str, n_extra: int = 19, seed: int = 0, image_size: int = 84,
                       progress: bool = True) -> list[AlignedDemo]:
    """The task's expert demonstration (nominal placement, ``seed``) plus ``n_extra`` scripted demonstrations at
    placements drawn from the task's training distribution (seeded by ``seed``)."""
    from ..envs import TaviEnv
    from ..evaluation import ExpertPolicy, run_episode

    env = TaviEnv(task, image_size=image_size)
    policy = ExpertPolicy(env.task)
    rng = np.random.default_rng(seed + 7919)
    placements = [env.config.nominal] + [env.config.train_placements.sample(env.config.nominal, rng)
                                         for _ in range(n_extra)]
    demos = []
    for i, p in enumerate(tqdm(placements, desc=f"{task} demos", disable=not progress, leave=False)):
        ep = run_episode(env, policy, placement=p, seed=seed + i, record=True)
        demos.append(demo_from_episode(ep, name=f"demo_{i:02d}", task=task))
    env.close()
    log.info("collected %d demos of %s (%d frames, %d successes)", len(demos), task,
             sum(len(d) for d in demos), sum(d.success for d in demos))
    return demos


def drop_still_frames(demo: AlignedDemo) -> AlignedDemo:
    """The paper's preprocessing rule for still transitions, applied to a 10 Hz demonstration: keep a frame only
    once the fingertips (palm frame) or the palm have moved 1 cm along their path since the last kept frame (the
    first and last frames are kept; :func:`tavi.data.preprocess.keep_mask`).

    Besides being the paper's rule, it keeps the time-contrastive loss well posed: among frames where nothing
    moves (the end of a demonstration, after the hand has left) it can only learn to tell frames apart by noise.
    """
    from ..data.preprocess import PreprocessConfig, keep_mask
    from ..robot.allegro import fingertip_positions

    keep = np.flatnonzero(keep_mask(fingertip_positions(demo.hand_joints), demo.arm_pose[:, :3], PreprocessConfig()))
    if len(keep) < 2:
        keep = np.array([0, len(demo) - 1])
    return demo.select(keep)


def split_by_demo(demos: list[AlignedDemo], val_fraction: float = 0.1,
                  seed: int = 0) -> tuple[list[AlignedDemo], list[AlignedDemo]]:
    """Split demonstrations (never frames) into train and validation; demo 0 (the expert demo) stays in train.

    With fewer than 3 demos, or ``val_fraction`` 0, the validation list is empty.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    n_val = int(round(val_fraction * len(demos))) if len(demos) >= 3 else 0
    if n_val == 0:
        return list(demos), []
    rest = np.random.default_rng(seed).permutation(np.arange(1, len(demos)))
    val_idx = set(rest[:n_val].tolist())
    return ([d for i, d in enumerate(demos) if i not in val_idx], [d for i, d in enumerate(demos) if i in val_idx])


def time_contrastive_pairs(lengths: list[int], k: int = 5) -> np.ndarray:
    """Positive pairs (t, t+k) as global frame indices into the concatenated demos.

    For every demo of length T, anchors are t = 0 … T−2 and the positive is min(t + k, T − 1), so a pair never
    leaves its demonstration.

    Returns:
        (P, 2) int64 array of [anchor, positive] global indices.
    """
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    out, start = [], 0
    for T in lengths:
        t = np.arange(T - 1)
        out.append(np.stack([start + t, start + np.minimum(t + k, T - 1)], axis=1))
        start += T
    return np.concatenate(out).astype(np.int64) if out else np.zeros((0, 2), np.int64)


def joint_change_target(states: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """s_{t+k} − s_t for each pair: (P, 23) float32 (hand rad, arm m and quaternion units)."""
    return (states[pairs[:, 1]] - states[pairs[:, 0]]).astype(np.float32)


def stack_demos(demos: list[AlignedDemo]) -> dict[str, np.ndarray]:
    """Concatenate demos frame-wise: images (N,H,W,3), states (N,23), actions (N,23), lengths (D,)."""
    return {
        "images": np.concatenate([d.image for d in demos]),
        "states": np.concatenate([d.state for d in demos]),
        "actions": np.concatenate([d.action for d in demos]).astype(np.float32),
        "lengths": np.array([len(d) for d in demos], dtype=np.int64),
    }
