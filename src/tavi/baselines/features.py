"""Per-step observation features shared by the offline baselines (T-Dex, BC-BeT).

Blocks (each ``(N, D)`` float32):

* ``image``: the frozen image encoder's features of the camera frame (``uint8 (H, W, 3)``);
* ``tactile``: the frozen tactile encoder's features of the ``(15, 4, 4, 3)`` taxel forces (N), or, with no tactile
  encoder, the per-pad summed x, y, z force (45-d, newtons; the same stand-in ``tavi run`` uses by default);
* ``proprio``: 16 hand joint angles (rad) ⊕ palm position (m) and quaternion (w, x, y, z): 23-d.

The encoders are saved beside a fitted baseline (``image_encoder.pt``, ``tactile_encoder.pt``) so a saved policy
directory is self-contained.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np

from ..io import InputError

log = logging.getLogger(__name__)

MODALITIES = ("image", "tactile", "proprio")


class FeatureEncoder(Protocol):
    """What the baselines need of an encoder: ``encode(raw (N, ...)) -> (N, D) float32``."""

    def encode(self, x: np.ndarray, batch_size: int = 256) -> np.ndarray: ...


def pad_force_sums(tactile: np.ndarray) -> np.ndarray:
    """(N, 15, 4, 4, 3) newtons → (N, 45): per pad, the summed x, y and z force."""
    t = np.asarray(tactile, dtype=np.float32)
    if t.ndim != 5 or t.shape[1:] != (15, 4, 4, 3):
        raise ValueError(f"tactile readings must have shape (N, 15, 4, 4, 3), got {t.shape}")
    return t.sum(axis=(2, 3)).reshape(len(t), -1)


def check_modalities(modalities: Sequence[str]) -> tuple[str, ...]:
    mods = tuple(modalities)
    bad = [m for m in mods if m not in MODALITIES]
    if not mods or bad or len(set(mods)) != len(mods):
        raise InputError(f"baseline modalities must be distinct names from {MODALITIES}, got {list(mods)}")
    return mods


@dataclass
class ObservationFeatures:
    """Turns observations into per-modality feature blocks with frozen encoders.

    Args:
        image_encoder: needed when ``image`` is a modality.
        tactile_encoder: None uses :func:`pad_force_sums`.
        modalities: a non-empty subset of :data:`MODALITIES`, in the order the blocks are concatenated.
    """

    image_encoder: FeatureEncoder | None
    tactile_encoder: FeatureEncoder | None
    modalities: tuple[str, ...] = ("image", "tactile")

    def __post_init__(self):
        self.modalities = check_modalities(self.modalities)
        if "image" in self.modalities and self.image_encoder is None:
            raise InputError("the baseline uses image features but no image encoder was given")

    def blocks(self, images: np.ndarray | None, tactile: np.ndarray | None, hand_joints: np.ndarray | None,
               arm_pose: np.ndarray | None) -> dict[str, np.ndarray]:
        """Feature blocks for N observations; arrays of modalities not in use may be None."""
        out = {}
        if "image" in self.modalities:
            out["image"] = np.asarray(self.image_encoder.encode(np.asarray(images)), dtype=np.float32)
        if "tactile" in self.modalities:
            out["tactile"] = (pad_force_sums(tactile) if self.tactile_encoder is None else
                              np.asarray(self.tactile_encoder.encode(np.asarray(tactile)), dtype=np.float32))
        if "proprio" in self.modalities:
            out["proprio"] = np.concatenate([np.asarray(hand_joints, np.float32),
                                             np.asarray(arm_pose, np.float32)], axis=-1)
        return out

    def demo_blocks(self, demos) -> dict[str, np.ndarray]:
        """Blocks of every frame of a list of :class:`tavi.data.AlignedDemo`, concatenated in order."""
        parts = [self.blocks(d.image, d.tactile, d.hand_joints, d.arm_pose) for d in demos]
        return {k: np.concatenate([p[k] for p in parts]) for k in self.modalities}

    def obs_blocks(self, obs: dict) -> dict[str, np.ndarray]:
        """Blocks of one env observation, each ``(1, D)``."""
        def get(key):
            return None if key not in obs else np.asarray(obs[key])[None]
        return self.blocks(get("image"), get("tactile"), get("hand_joints"), get("arm_pose"))

    # ------------------------------------------------------------------------------------------- files
    def save(self, directory: Path) -> dict:
        """Write the encoders into ``directory``; returns the config entries that :meth:`load` reads."""
        from ..encoders.encoder import save_encoder

        cfg = {"modalities": list(self.modalities), "image_encoder": None, "tactile_encoder": None}
        for key, enc in (("image_encoder", self.image_encoder), ("tactile_encoder", self.tactile_encoder)):
            if enc is not None:
                save_encoder(enc, Path(directory) / f"{key}.pt")
                cfg[key] = f"{key}.pt"
        return cfg

    @classmethod
    def load(cls, directory: Path, cfg: dict, device=None) -> "ObservationFeatures":
        from ..encoders.encoder import load_encoder

        encs = {}
        for key in ("image_encoder", "tactile_encoder"):
            name = cfg.get(key)
            encs[key] = load_encoder(Path(directory) / name, device=device) if name else None
        return cls(encs["image_encoder"], encs["tactile_encoder"], tuple(cfg["modalities"]))


def check_demos(demos, need_tactile: bool) -> None:
    """Refuse an empty demo list or demos without the tactile stream the baseline needs."""
    if not demos:
        raise InputError("a baseline needs at least one demonstration, got none")
    for i, d in enumerate(demos):
        if need_tactile and d.tactile is None:
            raise InputError(f"demonstration {i} has no tactile stream, which the baseline's tactile block needs")


def read_policy_meta(path, meta_name: str, fmt: str, version: int, what: str) -> dict:
    """The metadata JSON of a saved baseline policy directory, checked (a one-line InputError otherwise)."""
    import json
    from pathlib import Path

    from ..io import InputError

    path = Path(path)
    meta_path = path / meta_name
    if not meta_path.is_file():
        raise InputError(f"{path}: not a {what} policy directory (no {meta_name})")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise InputError(f"{meta_path}: not readable JSON ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != fmt or meta.get("version") != version:
        raise InputError(f"{meta_path}: not a version-{version} {what} policy file (format/version fields)")
    return meta

