"""Augmentations for BYOL, on batched float tensors (no torchvision)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def random_shift(x: torch.Tensor, pad: int = 4) -> torch.Tensor:
    """Random translation of each image by up to ``pad`` pixels, edges replicated (DrQ-style, via grid_sample).

    x: (B, C, H, W) → same shape.
    """
    B, C, H, W = x.shape
    shift = (torch.randint(-pad, pad + 1, (B, 2), device=x.device).to(x.dtype)) * 2.0 / torch.tensor(
        [W, H], device=x.device, dtype=x.dtype)
    theta = torch.zeros(B, 2, 3, device=x.device, dtype=x.dtype)
    theta[:, 0, 0] = theta[:, 1, 1] = 1.0
    theta[:, :, 2] = shift
    grid = F.affine_grid(theta, (B, C, H, W), align_corners=False)
    return F.grid_sample(x, grid, mode="nearest", padding_mode="border", align_corners=False)


def color_jitter(x: torch.Tensor, strength: float = 0.4, p: float = 0.8) -> torch.Tensor:
    """Random brightness, contrast and saturation per image (with probability ``p``); x in [-0.5, 0.5]."""
    B = x.shape[0]
    apply = (torch.rand(B, 1, 1, 1, device=x.device) < p).float()
    def u():
        return 1 + strength * (2 * torch.rand(B, 1, 1, 1, device=x.device) - 1)
    y = x * u()  # brightness around grey
    mean = y.mean(dim=(1, 2, 3), keepdim=True)
    y = (y - mean) * u() + mean  # contrast
    gray = y.mean(dim=1, keepdim=True)
    y = (y - gray) * u() + gray  # saturation
    return apply * y + (1 - apply) * x


def random_grayscale(x: torch.Tensor, p: float = 0.2) -> torch.Tensor:
    apply = (torch.rand(x.shape[0], 1, 1, 1, device=x.device) < p).float()
    return apply * x.mean(dim=1, keepdim=True).expand_as(x) + (1 - apply) * x


def gaussian_blur(x: torch.Tensor, p: float = 0.5, sigma: tuple[float, float] = (1.0, 2.0)) -> torch.Tensor:
    """3×3 Gaussian blur with a random σ per batch (probability ``p`` per image). x: (B, C, H, W)."""
    s = float(torch.empty(1).uniform_(*sigma))
    g = torch.exp(-torch.tensor([-1.0, 0.0, 1.0]) ** 2 / (2 * s * s))
    k = (g[:, None] * g[None, :]) / (g.sum() ** 2)
    C = x.shape[1]
    w = k.to(x).expand(C, 1, 3, 3)
    y = F.conv2d(F.pad(x, (1, 1, 1, 1), mode="replicate"), w, groups=C)
    apply = (torch.rand(x.shape[0], 1, 1, 1, device=x.device) < p).float()
    return apply * y + (1 - apply) * x


def image_views(x: torch.Tensor) -> torch.Tensor:
    """One BYOL view of camera images: shift, colour jitter, grayscale, blur."""
    return gaussian_blur(random_grayscale(color_jitter(random_shift(x))), p=0.2)


def tactile_views(x: torch.Tensor, noise: float = 0.05) -> torch.Tensor:
    """One BYOL view of normalised tactile inputs of any layout (B, ...): random gain, additive noise, and for
    image-like inputs (B, 3, H, W) a 3×3 blur with probability 0.5 (T-Dex blurs its tactile images)."""
    B = x.shape[0]
    shape = (B,) + (1,) * (x.ndim - 1)
    y = x * (1 + 0.2 * (2 * torch.rand(shape, device=x.device) - 1)) + noise * torch.randn_like(x)
    if x.ndim == 4 and x.shape[1] == 3:
        y = gaussian_blur(y, p=0.5)
    return y
