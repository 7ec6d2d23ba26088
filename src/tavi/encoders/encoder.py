"""A trained encoder: backbone + input preprocessing + configuration; saved to and loaded from one file.

File format (``torch.save`` of a dict, loaded with ``weights_only=True``): ``format`` = ``"tavi-encoder"``,
``version`` = 1, ``config`` (plain JSON-like dict: modality, backbone, loss, task, input settings, training
settings and results), ``state_dict`` (the backbone's weights).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from .._device import pick_device
from ..io import atomic_file
from .nets import PadStackCNN, RawMLP, SmallCNN, TactileImageCNN
from .resnet import IMAGENET_MEAN, IMAGENET_STD, ResNet18
from .tactile import REPR_SHAPES, tactile_representation

log = logging.getLogger(__name__)

FORMAT = "tavi-encoder"
VERSION = 1
IMAGE_BACKBONES = ("small_cnn", "resnet18")
TACTILE_BACKBONES = {"image": "tactile_image_cnn", "stack": "pad_stack_cnn", "raw": "raw_mlp"}


class EncoderFileError(ValueError):
    """An encoder file is missing, unreadable, or not a valid tavi encoder."""


def default_device() -> torch.device:
    """cuda if available, else cpu (chosen at run time)."""
    return pick_device()


def build_backbone(config: dict[str, Any]) -> nn.Module:
    """Instantiate the backbone named in ``config`` (random weights)."""
    b, d = config["backbone"], int(config.get("out_dim", 128))
    if b == "small_cnn":
        return SmallCNN(int(config["image_size"]), d)
    if b == "resnet18":
        return ResNet18()
    if b == "tactile_image_cnn":
        return TactileImageCNN(d)
    if b == "pad_stack_cnn":
        return PadStackCNN(d)
    if b == "raw_mlp":
        return RawMLP(d)
    raise ValueError(f"unknown backbone {b!r}")


class Encoder(nn.Module):
    """Maps raw observations to feature vectors.

    * image encoders: input (N, H, W, 3) uint8 (H = W = ``config["image_size"]``) → (N, D) float32;
    * tactile encoders: input (N, 15, 4, 4, 3) newtons → (N, D) float32, through the representation named in
      ``config["tactile_repr"]``, divided by the per-axis force scale ``config["tactile_scale"]`` (N).
    """

    def __init__(self, config: dict[str, Any], backbone: nn.Module | None = None):
        super().__init__()
        if config.get("modality") not in ("image", "tactile"):
            raise ValueError(f"encoder modality must be 'image' or 'tactile', got {config.get('modality')!r}")
        self.config = dict(config)
        self.backbone = backbone if backbone is not None else build_backbone(config)
        self.out_dim = int(getattr(self.backbone, "out_dim", config.get("out_dim", 0)))
        self.config["out_dim"] = self.out_dim
        if self.modality == "image":
            if config["backbone"] == "resnet18":
                mean, std = np.array(IMAGENET_MEAN), np.array(IMAGENET_STD)
            else:  # x/255 - 0.5
                mean, std = np.full(3, 0.5), np.ones(3)
            self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1), persistent=False)
            self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1), persistent=False)

    @property
    def modality(self) -> str:
        return self.config["modality"]

    @property
    def input_shape(self) -> tuple[int, ...]:
        """Shape of one raw observation."""
        if self.modality == "image":
            s = int(self.config["image_size"])
            return (s, s, 3)
        return (15, 4, 4, 3)

    @property
    def device(self) -> torch.device:
        return next(self.backbone.parameters()).device

    def _check(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x)
        if x.shape == self.input_shape:
            x = x[None]
        if x.ndim != len(self.input_shape) + 1 or x.shape[1:] != self.input_shape:
            raise ValueError(f"{self.modality} encoder expects input of shape (N, {', '.join(map(str, self.input_shape))})"
                             f" or one observation {self.input_shape}, got {x.shape}")
        return x

    def preprocess(self, x: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Raw observations (N, *input_shape) → network input on the encoder's device."""
        if isinstance(x, torch.Tensor) and self.modality == "image" and x.ndim == 4 and x.shape[1] == 3:
            return x  # already preprocessed image batch (N, 3, H, W) float
        x = self._check(x.cpu().numpy() if isinstance(x, torch.Tensor) else x)
        dev = self.device
        if self.modality == "image":
            t = torch.from_numpy(np.ascontiguousarray(x)).to(dev).permute(0, 3, 1, 2).float().div_(255.0)
            return (t - self.mean) / self.std
        rep = tactile_representation(x, self.config["tactile_repr"])
        t = torch.from_numpy(rep).to(dev)
        scale = torch.tensor(self.config.get("tactile_scale", [1.0, 1.0, 1.0]), dtype=torch.float32, device=dev)
        return scale_tactile(t, scale, self.config["tactile_repr"])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Preprocessed input → (N, D) features."""
        return self.backbone(x)

    @torch.no_grad()
    def encode(self, x: np.ndarray, batch_size: int = 256) -> np.ndarray:
        """Raw observations (N, *input_shape) or one observation → (N, D) float32 features (eval mode)."""
        x = self._check(x)
        was = self.training
        self.eval()
        out = [self(self.preprocess(x[i: i + batch_size])).float().cpu().numpy() for i in range(0, len(x), batch_size)]
        self.train(was)
        return np.concatenate(out) if out else np.zeros((0, self.out_dim), np.float32)


def scale_tactile(t: torch.Tensor, scale: torch.Tensor, kind: str) -> torch.Tensor:
    """Divide a tactile representation batch by the per-axis force scale (3,)."""
    if kind == "image":
        return t / scale.view(1, 3, 1, 1)
    if kind == "stack":
        return t / scale.repeat(15).view(1, 45, 1, 1)
    return t / scale.repeat(240).view(1, 720)


def save_encoder(encoder: Encoder, path: str | Path) -> Path:
    """Write the encoder (config + weights) atomically to ``path``."""
    path = Path(path)
    payload = {"format": FORMAT, "version": VERSION, "config": _plain(encoder.config),
               "state_dict": {k: v.detach().cpu() for k, v in encoder.backbone.state_dict().items()}}
    with atomic_file(path) as tmp:
        torch.save(payload, tmp)
    return path


def load_encoder(path: str | Path, device: torch.device | str | None = None) -> Encoder:
    """Load an encoder saved by :func:`save_encoder`.

    Raises:
        EncoderFileError: missing or unreadable file, wrong format/version, bad config, or weights that do not fit
            the configured backbone (the message names the file and the problem).
    """
    path = Path(path)
    if not path.is_file():
        raise EncoderFileError(f"encoder file {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001
        raise EncoderFileError(f"{path}: not a readable encoder file ({type(e).__name__}: {e})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise EncoderFileError(f"{path}: not a tavi encoder file (format field missing or wrong)")
    if payload.get("version") != VERSION:
        raise EncoderFileError(f"{path}: encoder file version {payload.get('version')!r}, expected {VERSION}")
    config, sd = payload.get("config"), payload.get("state_dict")
    if not isinstance(config, dict) or not isinstance(sd, dict):
        raise EncoderFileError(f"{path}: encoder file lacks a config or state_dict")
    try:
        enc = Encoder(config)
    except (KeyError, ValueError, TypeError) as e:
        raise EncoderFileError(f"{path}: bad encoder config ({e})") from None
    want = enc.backbone.state_dict()
    bad = [k for k in want if k in sd and tuple(sd[k].shape) != tuple(want[k].shape)]
    missing, unexpected = sorted(set(want) - set(sd)), sorted(set(sd) - set(want))
    if bad or missing or unexpected:
        raise EncoderFileError(
            f"{path}: weights do not fit backbone {config.get('backbone')!r}: shape mismatch in {bad[:3]}, "
            f"missing {missing[:3]}, unexpected {unexpected[:3]}")
    enc.backbone.load_state_dict(sd)
    return enc.to(device or default_device()).eval()


def _plain(x):
    """Config → plain Python types (for weights_only loading)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def pretrained_resnet18_encoder(weights: str | Path, task: str | None = None) -> Encoder:
    """The "Pretrained" baseline: ImageNet ResNet-18 from a user-supplied weights file, on 84×84 images."""
    from .resnet import load_resnet18_weights

    net = load_resnet18_weights(weights)
    cfg = {"modality": "image", "backbone": "resnet18", "loss": "pretrained", "task": task, "image_size": 84,
           "weights_file": str(weights)}
    return Encoder(cfg, backbone=net).to(default_device()).eval()


__all__ = ["REPR_SHAPES", "Encoder", "EncoderFileError", "build_backbone", "default_device", "load_encoder",
           "pretrained_resnet18_encoder", "save_encoder"]
