"""Policy inputs: frozen image and tactile features, proprioception and the base action, normalised.

Each input block can be switched off, which is how the paper's baselines are made: AVI (no tactile input) drops
``tactile``, "tactile only" drops ``image``. Normalisation statistics (per-dimension mean and std) are computed once
from the expert demonstration's frames and then frozen; they are saved with the run. The demonstration alone
under-states how far other episodes move (learner-audit B1: joints the residual moves, and pads the demo never
touched, hardly vary in it), so each dimension's std has a floor tied to its physical scale
(:func:`physical_std_floors`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

POLICY_INPUTS = ("image", "tactile", "proprio", "base")
#: Optional extra block: the image features of the episode's first frame (where the object was before the hand
#: reached it and occluded it).
OPTIONAL_INPUTS = ("start",)


#: Std floors of physical quantities: a rotation (quaternion components), and the per-pad force sums (N).
QUAT_STD_FLOOR = 0.05
PAD_FORCE_STD_FLOOR = 0.5


def physical_std_floors(task_config, tactile_encoded: bool = False) -> dict[str, np.ndarray]:
    """Per-dimension std floors of the proprio (16 hand joints, rad; wrist position, m; quaternion), base (23-d
    action) and, for the raw per-pad force sums, tactile (45,) blocks: a joint or wrist coordinate at least the
    residual's offset scale (a full-scale offset then reads about one std), a quaternion component 0.05, a pad's
    force sum 0.5 N. Learned (encoder) features have no physical scale and get none."""
    hand, arm = float(task_config.hand_offset_scale), float(task_config.arm_offset_scale)
    pose = np.concatenate([np.full(16, hand), np.full(3, arm), np.full(4, QUAT_STD_FLOOR)])
    out = {"proprio": pose, "base": pose.copy()}
    if not tactile_encoded:
        out["tactile"] = np.full(45, PAD_FORCE_STD_FLOOR)
    return out


class FeatureEncoder(Protocol):
    def encode(self, x: np.ndarray, batch_size: int = 256) -> np.ndarray: ...


def raw_tactile_features(tactile: np.ndarray) -> np.ndarray:
    """(N, 15, 4, 4, 3) -> (N, 45): per pad, the summed x, y and z force (a compact stand-in for an encoder)."""
    t = np.asarray(tactile, dtype=np.float32)
    return t.sum(axis=(2, 3)).reshape(len(t), -1)


@dataclass
class FeatureExtractor:
    """Turns observations (+ the base action) into the policy's input vector.

    Args:
        image_encoder: frozen image encoder (``encode(uint8 (N, H, W, 3)) -> (N, D)``), needed when ``image`` is an
            input or the reward uses image features.
        tactile_encoder: frozen tactile encoder (``encode((N, 15, 4, 4, 3)) -> (N, D)``); None uses
            :func:`raw_tactile_features`.
        inputs: which blocks make up the policy input, a subset of ``POLICY_INPUTS``.
    """

    image_encoder: FeatureEncoder | None
    tactile_encoder: FeatureEncoder | None
    inputs: tuple[str, ...] = POLICY_INPUTS
    stats: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def __post_init__(self):
        allowed = POLICY_INPUTS + OPTIONAL_INPUTS
        bad = [i for i in self.inputs if i not in allowed]
        if bad or not self.inputs:
            raise ValueError(f"policy inputs must be a non-empty subset of {allowed}, got {self.inputs}")
        if ("image" in self.inputs or "start" in self.inputs) and self.image_encoder is None:
            raise ValueError("the policy uses image features but no image encoder was given")

    # ---------------------------------------------------------------------------------------- raw blocks
    def image_features(self, images: np.ndarray) -> np.ndarray:
        if self.image_encoder is None:
            raise ValueError("no image encoder was given")
        return np.asarray(self.image_encoder.encode(np.asarray(images)), dtype=np.float32)

    def tactile_features(self, tactile: np.ndarray) -> np.ndarray:
        if self.tactile_encoder is None:
            return raw_tactile_features(tactile)
        return np.asarray(self.tactile_encoder.encode(np.asarray(tactile)), dtype=np.float32)

    def blocks(self, images, tactile, hand_joints, arm_pose, base, image_feats=None,
               start_feats=None) -> dict[str, np.ndarray]:
        """Unnormalised blocks for N observations; pass ``image_feats`` to reuse already computed features and
        ``start_feats`` (N, D) for the ``start`` block."""
        out = {}
        if "image" in self.inputs or "start" in self.inputs:
            feats = self.image_features(images) if image_feats is None else np.asarray(image_feats)
        if "image" in self.inputs:
            out["image"] = feats
        if "start" in self.inputs:
            out["start"] = feats[:1].repeat(len(feats), 0) if start_feats is None else np.asarray(start_feats)
        if "tactile" in self.inputs:
            out["tactile"] = self.tactile_features(tactile)
        if "proprio" in self.inputs:
            out["proprio"] = np.concatenate([np.asarray(hand_joints), np.asarray(arm_pose)], axis=-1)
        if "base" in self.inputs:
            out["base"] = np.asarray(base, dtype=np.float32)
        return out

    def fit(self, blocks: dict[str, np.ndarray], image_features: np.ndarray | None = None,
            floors: dict[str, np.ndarray] | None = None) -> None:
        """Freeze per-dimension normalisation stats from N samples of each block (the demonstration's frames).

        A dimension that hardly moves in those frames (the wrist's x in a demo that only moves up and down) gets
        the std floor of a tenth of its block's median std and, where ``floors`` gives one for its block (D,), of
        its physical scale, so that other episodes do not land at the clip.
        The ``start`` block lives in the image feature space and is constant within an episode, so it uses the
        statistics of the demonstration's image features (``image_features``, else the ``image`` block).
        """
        floors = floors or {}

        def stats(v: np.ndarray, physical=None) -> tuple[np.ndarray, np.ndarray]:
            std = v.std(0)
            floor = max(0.1 * float(np.median(std)), 1e-3 * (float(np.abs(v).mean()) + 1e-6))
            std = np.maximum(std, floor)
            if physical is not None:
                physical = np.asarray(physical, np.float64)
                if physical.shape != std.shape:
                    raise ValueError(f"std floor of shape {physical.shape} for a block of {std.shape[0]} dims")
                std = np.maximum(std, physical)
            return v.mean(0), std.astype(np.float32)

        self.stats = {k: stats(v, floors.get(k)) for k, v in blocks.items() if k != "start"}
        if "start" in blocks:
            src = image_features if image_features is not None else blocks.get("image")
            if src is None:
                raise ValueError("the start block needs the demonstration's image features")
            self.stats["start"] = stats(np.asarray(src, dtype=np.float32))

    def step_vector(self, obs: dict, base: np.ndarray, t: int, start_feats=None):
        """Normalised policy input (dim,) of one observation at step ``t`` (the base action ``base`` (23,));
        ``start_feats`` carries the episode's first image features (set at t = 0). Returns (vector, this image's
        features or None, start_feats)."""
        img = self.image_features(obs["image"][None]) if self.image_encoder is not None else None
        if t == 0:
            start_feats = img
        blk = self.blocks(None, obs["tactile"][None], obs["hand_joints"][None], obs["arm_pose"][None],
                          np.asarray(base)[None], img, start_feats)
        return self.vector(blk)[0], (img[0] if img is not None else None), start_feats

    def block_slice(self, name: str) -> slice:
        """Where block ``name`` lies in :meth:`vector`'s output (needs the fitted stats)."""
        if name not in self.inputs:
            raise ValueError(f"{name!r} is not a policy input ({self.inputs})")
        start = 0
        for k in self.inputs:
            n = len(self.stats[k][0])
            if k == name:
                return slice(start, start + n)
            start += n
        raise AssertionError("unreachable")

    def vector(self, blocks: dict[str, np.ndarray]) -> np.ndarray:
        """Normalised, concatenated policy input (N, dim)."""
        parts = []
        for k in self.inputs:
            mean, std = self.stats[k]
            parts.append(np.clip((blocks[k] - mean) / std, -10, 10))
        return np.concatenate(parts, axis=-1).astype(np.float32)

    def state_dict(self) -> dict:
        return {"inputs": list(self.inputs), "stats": {k: [m.tolist(), s.tolist()] for k, (m, s) in self.stats.items()}}

    def load_stats(self, state: dict) -> None:
        self.stats = {k: (np.asarray(m, np.float32), np.asarray(s, np.float32)) for k, (m, s) in state["stats"].items()}
