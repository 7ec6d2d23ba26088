"""Losses: InfoNCE with in-batch negatives, the joint-change loss, and BYOL with an EMA target network."""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn

from .nets import mlp


def info_nce(query: torch.Tensor, keys: torch.Tensor, temperature: float = 0.1,
             phase: torch.Tensor | None = None, phase_window: float = 0.0) -> torch.Tensor:
    """InfoNCE (van den Oord et al.) with in-batch negatives, one direction.

    ``query[i]`` (z_t) and ``keys[i]`` (z_{t+k}) are a positive pair; the other keys of the batch are the
    negatives. Logits are cosine similarities divided by ``temperature``.

    Args:
        query: (B, D) anchors. keys: (B, D) positives.
        phase: optional (B,) progress of each anchor through its demonstration, in [0, 1]; with ``phase_window``
            > 0, keys whose anchor lies within that window of phase are left out of the negatives (TCN takes its
            negatives from other moments of the task, not from the same moment).
    Returns:
        scalar: mean over i of −log softmax_j(cos(q_i, k_j)/τ)[i].
    """
    if query.shape != keys.shape or query.ndim != 2:
        raise ValueError(f"query and keys must both be (B, D), got {tuple(query.shape)} and {tuple(keys.shape)}")
    if temperature <= 0:
        raise ValueError(f"temperature must be positive, got {temperature}")
    logits = F.normalize(query, dim=1) @ F.normalize(keys, dim=1).T / temperature
    if phase is not None and phase_window > 0:
        # keys at (nearly) the same phase of the task — the same moment of another demonstration — are not
        # negatives: pushing them apart teaches the encoder to tell demonstrations apart, not task progress
        same = (phase[:, None] - phase[None, :]).abs() < phase_window
        same.fill_diagonal_(False)
        logits = logits.masked_fill(same, float("-inf"))
    return F.cross_entropy(logits, torch.arange(len(query), device=query.device))


class JointChangeHead(nn.Module):
    """MLP on [z_t, z_{t+k}] predicting the standardised state change (s_{t+k} − s_t) (23-d)."""

    def __init__(self, feat_dim: int, state_dim: int = 23, hidden: tuple[int, ...] = (256, 64)):
        super().__init__()
        self.net = mlp(2 * feat_dim, hidden, state_dim)

    def forward(self, z_t: torch.Tensor, z_tk: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([z_t, z_tk], dim=1))


def joint_change_loss(head: JointChangeHead, z_t: torch.Tensor, z_tk: torch.Tensor,
                      target: torch.Tensor) -> torch.Tensor:
    """MSE between ``head(z_t, z_tk)`` and ``target`` (B, 23), the standardised s_{t+k} − s_t."""
    return F.mse_loss(head(z_t, z_tk), target)


def byol_loss(p: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """BYOL regression loss 2 − 2·cos(p, z), mean over the batch; ``z`` is treated as a constant."""
    return (2 - 2 * F.cosine_similarity(p, z.detach(), dim=1)).mean()


class BYOL(nn.Module):
    """BYOL (Grill et al. 2020): online encoder + projector + predictor, and a target encoder + projector that
    follow the online weights by an exponential moving average.

    After each optimiser step call :meth:`update_target`: θ_target ← τ·θ_target + (1 − τ)·θ_online.
    The representation used downstream is the online encoder's output.
    """

    def __init__(self, encoder: nn.Module, feat_dim: int, proj_dim: int = 128, hidden: int = 512,
                 tau: float = 0.99):
        super().__init__()
        if not 0.0 <= tau <= 1.0:
            raise ValueError(f"tau must be in [0, 1], got {tau}")
        self.tau = tau
        self.online_encoder = encoder
        self.online_projector = mlp(feat_dim, (hidden,), proj_dim, batchnorm=True)
        self.predictor = mlp(proj_dim, (hidden,), proj_dim, batchnorm=True)
        self.target_encoder = copy.deepcopy(encoder)
        self.target_projector = copy.deepcopy(self.online_projector)
        for p in self._target_params():
            p.requires_grad_(False)

    def _online_params(self):
        yield from self.online_encoder.parameters()
        yield from self.online_projector.parameters()

    def _target_params(self):
        yield from self.target_encoder.parameters()
        yield from self.target_projector.parameters()

    def online_parameters(self):
        """Parameters the optimiser updates (online encoder, projector, predictor)."""
        return list(self._online_params()) + list(self.predictor.parameters())

    @torch.no_grad()
    def update_target(self) -> None:
        """EMA step of the target network (parameters and BatchNorm buffers)."""
        for pt, po in zip(self._target_params(), self._online_params()):
            pt.mul_(self.tau).add_(po.detach(), alpha=1 - self.tau)
        for mods in ((self.target_encoder, self.online_encoder), (self.target_projector, self.online_projector)):
            for bt, bo in zip(mods[0].buffers(), mods[1].buffers()):
                bt.copy_(bo)

    def loss(self, view1: torch.Tensor, view2: torch.Tensor) -> torch.Tensor:
        """Symmetric BYOL loss on two augmented views (B, ...) of the same inputs."""
        p1 = self.predictor(self.online_projector(self.online_encoder(view1)))
        p2 = self.predictor(self.online_projector(self.online_encoder(view2)))
        with torch.no_grad():
            z1 = self.target_projector(self.target_encoder(view1))
            z2 = self.target_projector(self.target_encoder(view2))
        return byol_loss(p1, z2) + byol_loss(p2, z1)
