"""Backbones: a small 3-layer CNN for 84×84 camera images (chosen for CPU speed) and the tactile backbones."""

from __future__ import annotations

import torch
from torch import nn


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, batchnorm: bool = False) -> nn.Sequential:
    """Linear–(BN)–ReLU layers, then a final Linear."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h)] + ([nn.BatchNorm1d(h)] if batchnorm else []) + [nn.ReLU(inplace=True)]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


def _conv_out(size: int, k: int, s: int, p: int = 0) -> int:
    return (size + 2 * p - k) // s + 1


class SmallCNN(nn.Module):
    """3 conv layers — 4×4 stride-4 patchify (32 ch), 3×3 stride 2 (64), 3×3 stride 1 (64) — then Linear +
    LayerNorm.

    Input (B, 3, S, S) float in about [-0.5, 0.5]; output (B, out_dim). At S = 84 the feature map is 64×8×8
    (84 → 21 → 10 → 8). The stride-4 first layer makes training about 3× cheaper on a CPU than a stride-2 stack.
    """

    def __init__(self, image_size: int = 84, out_dim: int = 128, in_channels: int = 3):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(in_channels, 32, 4, stride=4), nn.ReLU(inplace=True),
            nn.Conv2d(32, 64, 3, stride=2), nn.ReLU(inplace=True),
            nn.Conv2d(64, 64, 3, stride=1), nn.ReLU(inplace=True),
        )
        s = image_size
        for k, st in ((4, 4), (3, 2), (3, 1)):
            s = _conv_out(s, k, st)
        if s < 1:
            raise ValueError(f"image_size {image_size} is too small for SmallCNN")
        self.fc = nn.Sequential(nn.Linear(64 * s * s, out_dim), nn.LayerNorm(out_dim))
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(x).flatten(1))


class TactileImageCNN(nn.Module):
    """Encoder of the whole-hand tactile image (B, 3, 16, 16): 3 conv layers (16→16→8→4), Linear to ``out_dim``."""

    def __init__(self, out_dim: int = 64, in_channels: int = 3, side: int = 16):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(in_channels, 32, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(32, 64, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(64, 64, 3, stride=2, padding=1), nn.ReLU(inplace=True),
        )
        s = _conv_out(_conv_out(side, 3, 2, 1), 3, 2, 1)
        self.fc = nn.Linear(64 * s * s, out_dim)
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(x).flatten(1))


class PadStackCNN(nn.Module):
    """Encoder of the per-pad stack (B, 45, 4, 4) (15 pads × 3 axes as channels): 2 conv layers, Linear."""

    def __init__(self, out_dim: int = 64, in_channels: int = 45):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(in_channels, 64, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(64, 64, 3, padding=1), nn.ReLU(inplace=True),
        )
        self.fc = nn.Linear(64 * 16, out_dim)
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(x).flatten(1))


class RawMLP(nn.Module):
    """Encoder of the raw 720-d tactile vector: MLP 720 → 256 → out_dim."""

    def __init__(self, out_dim: int = 64, in_dim: int = 720):
        super().__init__()
        self.net = mlp(in_dim, (256,), out_dim)
        self.out_dim = out_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.flatten(1))
