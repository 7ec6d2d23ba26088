"""Training loops: the TAVI image encoder and its baselines on task demonstrations, BYOL for the tactile encoder.

Image losses (``TrainConfig.loss``):

* ``tavi`` — InfoNCE(z_t, z_{t+k}) + λ · MSE(head(z_t, z_{t+k}), Δs), Δs = s_{t+k} − s_t standardised per dim;
* ``contrastive`` — InfoNCE only;  ``joint`` — the joint-change MSE only;
* ``byol`` — BYOL on augmented single frames;
* ``bc`` — the same 3-layer CNN + an MLP head trained end to end to predict the demonstrated (standardised) actions.
"""

from __future__ import annotations

import copy
import csv
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from .augment import image_views, random_shift, tactile_views
from ..data.preprocess import AlignedDemo
from .data import joint_change_target, stack_demos, time_contrastive_pairs
from .encoder import Encoder, default_device, scale_tactile
from .losses import BYOL, JointChangeHead, info_nce, joint_change_loss
from .nets import mlp
from .tactile import PlayData, axis_scale, tactile_representation

log = logging.getLogger(__name__)

IMAGE_LOSSES = ("tavi", "contrastive", "joint", "byol", "bc")


@dataclass
class TrainConfig:
    """Training settings. ``joint_weight`` is λ of the TAVI loss (see README: chosen so that λ·MSE ≈ InfoNCE).

    ``augment``: random ±4 px shifts of the training images for the tavi/contrastive/joint/bc losses (on by
    default since 2026-12-15: without them the InfoNCE encoder was hypersensitive to a few pixels and the OT reward
    misranked outcomes, docs/experiments/2026-12-15-reward-ranking.md; the authors' code uses none; BYOL always
    uses its own augmentations).

    ``threads``: torch CPU threads (None: torch's default). 1 by default: on a small shared CPU, multi-threaded
    torch slows down by up to 10× when another process holds a core (threads spin waiting for each other).
    """

    loss: str = "tavi"
    steps: int = 1500
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 1e-5
    temperature: float = 0.1
    joint_weight: float = 20.0
    k: int = 5
    out_dim: int = 128
    image_size: int = 84
    tau: float = 0.99
    val_every: int = 100
    max_minutes: float | None = None
    seed: int = 0
    threads: int | None = 1
    augment: bool = True
    # InfoNCE: leave out of the negatives the keys whose anchor is within this fraction of the episode of the
    # query's (the same moment of another demonstration). 0 = every other key is a negative (in-batch negatives).
    phase_window: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.steps < 1 or self.batch_size < 2:
            raise ValueError("steps must be ≥ 1 and batch_size ≥ 2")


class ScalarLogger:
    """TensorBoard scalars (``torch.utils.tensorboard``), or a CSV file if TensorBoard is unavailable."""

    def __init__(self, logdir: str | Path | None):
        self._tb = self._csv = None
        if logdir is None:
            return
        Path(logdir).mkdir(parents=True, exist_ok=True)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(str(logdir))
        except Exception as e:  # noqa: BLE001 - tensorboard missing or broken: fall back to CSV
            log.warning("TensorBoard unavailable (%s); logging scalars to %s/scalars.csv", e, logdir)
            self._file = open(Path(logdir) / "scalars.csv", "w", newline="")
            self._csv = csv.writer(self._file)
            self._csv.writerow(["tag", "step", "value"])

    def scalar(self, tag: str, value: float, step: int) -> None:
        if self._tb is not None:
            self._tb.add_scalar(tag, value, step)
        elif self._csv is not None:
            self._csv.writerow([tag, step, value])

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
        elif self._csv is not None:
            self._file.close()


def _standardise(x: np.ndarray, floor: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    return x.mean(0).astype(np.float32), np.maximum(x.std(0), floor).astype(np.float32)


def _frame_phase(lengths: list[int]) -> np.ndarray:
    """Progress t / (T - 1) of every frame of the concatenated demonstrations (float32)."""
    return np.concatenate([np.arange(T) / max(T - 1, 1) for T in lengths]).astype(np.float32)


def _images_tensor(images: np.ndarray, device: torch.device) -> torch.Tensor:
    """(N, H, W, 3) uint8 → (N, 3, H, W) uint8 tensor on ``device``."""
    return torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).contiguous().to(device)


def _to_input(u8: torch.Tensor) -> torch.Tensor:
    return u8.float().div_(255.0).sub_(0.5)


class _ImageObjective:
    """Builds the trainable modules and the batch loss for one image loss type."""

    def __init__(self, cfg: TrainConfig, train: dict, device: torch.device):
        self.cfg, self.device = cfg, device
        self.encoder = Encoder({"modality": "image", "backbone": "small_cnn", "loss": cfg.loss,
                                "image_size": cfg.image_size, "out_dim": cfg.out_dim}).to(device)
        d = self.encoder.out_dim
        self.modules = nn.ModuleDict({"encoder": self.encoder})
        if cfg.loss in ("tavi", "contrastive", "joint"):
            pairs = time_contrastive_pairs(train["lengths"].tolist(), cfg.k)
            target = joint_change_target(train["states"], pairs)
            self.t_mean, self.t_std = _standardise(target)
            if cfg.loss != "contrastive":
                self.modules["head"] = JointChangeHead(d, target.shape[1])
        elif cfg.loss == "bc":
            self.t_mean, self.t_std = _standardise(train["actions"])
            self.modules["head"] = mlp(d, (256, 128), 23)
        elif cfg.loss == "byol":
            self.byol = BYOL(self.encoder.backbone, d, tau=cfg.tau).to(device)
            self.modules["byol"] = self.byol
        else:
            raise ValueError(f"unknown image loss {cfg.loss!r}; known: {', '.join(IMAGE_LOSSES)}")

    def parameters(self):
        if self.cfg.loss == "byol":
            return self.byol.online_parameters()
        return [p for p in self.modules.parameters() if p.requires_grad]

    def sampler(self, data: dict) -> Callable[[np.random.Generator, int], tuple]:
        """Returns f(rng, batch) → tensors for :meth:`loss`."""
        imgs = _images_tensor(data["images"], self.device)
        if self.cfg.loss in ("tavi", "contrastive", "joint"):
            pairs = time_contrastive_pairs(data["lengths"].tolist(), self.cfg.k)
            tgt = torch.from_numpy((joint_change_target(data["states"], pairs) - self.t_mean) / self.t_std)
            tgt, pairs_t = tgt.to(self.device), torch.from_numpy(pairs).to(self.device)

            phase = torch.from_numpy(_frame_phase(data["lengths"].tolist())).to(self.device)

            def f(rng, b):
                i = torch.from_numpy(rng.choice(len(pairs), size=min(b, len(pairs)), replace=False)).to(self.device)
                p = pairs_t[i]
                return _to_input(imgs[p[:, 0]]), _to_input(imgs[p[:, 1]]), tgt[i], phase[p[:, 0]]
            return f
        if self.cfg.loss == "bc":
            acts = torch.from_numpy((data["actions"] - self.t_mean) / self.t_std).to(self.device)

            def f(rng, b):
                i = torch.from_numpy(rng.choice(len(imgs), size=min(b, len(imgs)), replace=False)).to(self.device)
                return _to_input(imgs[i]), acts[i]
            return f

        def f(rng, b):  # byol
            i = torch.from_numpy(rng.choice(len(imgs), size=min(b, len(imgs)), replace=False)).to(self.device)
            x = _to_input(imgs[i])
            return (x,)
        return f

    def loss(self, batch: tuple) -> tuple[torch.Tensor, dict[str, float]]:
        cfg = self.cfg
        if cfg.augment and cfg.loss != "byol" and self.encoder.training:
            batch = tuple(random_shift(b) if b.ndim == 4 else b for b in batch)
        if cfg.loss == "byol":
            (x,) = batch
            l = self.byol.loss(image_views(x), image_views(x))
            return l, {"byol": l.item()}
        if cfg.loss == "bc":
            x, a = batch
            l = nn.functional.mse_loss(self.modules["head"](self.encoder(x)), a)
            return l, {"bc_mse": l.item()}
        x_t, x_tk, tgt, phase = batch
        z_t, z_tk = self.encoder(x_t), self.encoder(x_tk)
        parts: dict[str, float] = {}
        total = torch.zeros((), device=self.device)
        if cfg.loss in ("tavi", "contrastive"):
            nce = info_nce(z_t, z_tk, cfg.temperature, phase, cfg.phase_window)
            total = total + nce
            parts["infonce"] = nce.item()
        if cfg.loss in ("tavi", "joint"):
            mse = joint_change_loss(self.modules["head"], z_t, z_tk, tgt)
            total = total + (cfg.joint_weight if cfg.loss == "tavi" else 1.0) * mse
            parts["joint_mse"] = mse.item()
        return total, parts

    def after_step(self) -> None:
        if self.cfg.loss == "byol":
            self.byol.update_target()


def _run(objective, train_f, val_f, cfg: TrainConfig, logger: ScalarLogger, progress: bool,
         desc: str) -> dict[str, Any]:
    """Generic optimisation loop; keeps the weights with the best validation loss (the last if no validation)."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng, vrng = np.random.default_rng(cfg.seed), np.random.default_rng(cfg.seed + 1)
    opt = torch.optim.Adam(objective.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    t0 = time.perf_counter()
    hist: dict[str, Any] = {"train": [], "val": []}
    best, best_state = float("inf"), None
    bar = tqdm(range(cfg.steps), desc=desc, disable=not progress, leave=False)
    step = 0
    for step in bar:
        objective.modules.train()
        loss, parts = objective.loss(train_f(rng, cfg.batch_size))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        objective.after_step()
        if step % 10 == 0 or step == cfg.steps - 1:
            logger.scalar("train/loss", loss.item(), step)
            for k, v in parts.items():
                logger.scalar(f"train/{k}", v, step)
            hist["train"].append({"step": step, "loss": loss.item(), **parts})
            bar.set_postfix(loss=f"{loss.item():.3f}")
        last = step == cfg.steps - 1
        timed_out = cfg.max_minutes is not None and time.perf_counter() - t0 > 60 * cfg.max_minutes
        if val_f is not None and (step % cfg.val_every == 0 or last or timed_out):
            objective.modules.eval()
            with torch.no_grad():
                vals = [objective.loss(val_f(vrng, cfg.batch_size)) for _ in range(4)]
            v = float(np.mean([float(l) for l, _ in vals]))
            logger.scalar("val/loss", v, step)
            hist["val"].append({"step": step, "loss": v})
            if v < best:
                best, best_state = v, copy.deepcopy(objective.encoder.backbone.state_dict())
        if timed_out:
            log.warning("%s: stopped at step %d (time limit %.1f min)", desc, step, cfg.max_minutes)
            break
    if best_state is not None:
        objective.encoder.backbone.load_state_dict(best_state)
    hist.update(steps_done=step + 1, seconds=time.perf_counter() - t0, best_val=None if best_state is None else best)
    return hist


def train_image_encoder(train_demos: list[AlignedDemo], cfg: TrainConfig, val_demos: list[AlignedDemo] | None = None,
                        task: str | None = None, logdir: str | Path | None = None,
                        progress: bool = True) -> tuple[Encoder, dict[str, Any]]:
    """Train an image encoder with ``cfg.loss`` on the task demonstrations (lists of per-demo arrays).

    Returns the encoder (eval mode; its config holds the training settings and results) and the loss history.
    """
    if not train_demos:
        raise ValueError("no training demonstrations")
    size = train_demos[0].image.shape[1]
    if size != cfg.image_size:
        raise ValueError(f"demo images are {size}×{size}, config image_size is {cfg.image_size}")
    device = default_device()
    train = stack_demos(train_demos)
    torch.manual_seed(cfg.seed)  # the networks' initial weights, as well as the training, follow the seed
    obj = _ImageObjective(cfg, train, device)
    val_f = obj.sampler(stack_demos(val_demos)) if val_demos else None
    logger = ScalarLogger(logdir)
    try:
        hist = _run(obj, obj.sampler(train), val_f, cfg, logger, progress, f"{task or 'task'} {cfg.loss}")
    finally:
        logger.close()
    enc = obj.encoder.eval()
    enc.config.update(task=task, train=asdict(cfg), train_demos=len(train_demos),
                      val_demos=len(val_demos or []), train_frames=int(len(train["images"])),
                      train_seconds=hist["seconds"], steps_done=hist["steps_done"], best_val=hist["best_val"],
                      device=str(device),
                      final_train=hist["train"][-1] if hist["train"] else None)
    log.info("trained %s encoder for %s in %.1f s", cfg.loss, task, hist["seconds"])
    return enc, hist


class _TactileObjective:
    def __init__(self, cfg: TrainConfig, repr_kind: str, scale: np.ndarray, device: torch.device):
        from .encoder import TACTILE_BACKBONES

        self.cfg, self.device, self.repr_kind = cfg, device, repr_kind
        self.encoder = Encoder({"modality": "tactile", "backbone": TACTILE_BACKBONES[repr_kind], "loss": "byol",
                                "tactile_repr": repr_kind, "tactile_scale": scale.tolist(),
                                "out_dim": cfg.out_dim}).to(device)
        self.byol = BYOL(self.encoder.backbone, self.encoder.out_dim, tau=cfg.tau).to(device)
        self.modules = nn.ModuleDict({"encoder": self.encoder, "byol": self.byol})

    def parameters(self):
        return self.byol.online_parameters()

    def sampler(self, readings: np.ndarray):
        rep = torch.from_numpy(tactile_representation(readings, self.repr_kind)).to(self.device)
        scale = torch.tensor(self.encoder.config["tactile_scale"], dtype=torch.float32, device=self.device)
        x_all = scale_tactile(rep, scale, self.repr_kind)

        def f(rng, b):
            i = torch.from_numpy(rng.choice(len(x_all), size=min(b, len(x_all)), replace=False)).to(self.device)
            return (x_all[i],)
        return f

    def loss(self, batch):
        (x,) = batch
        l = self.byol.loss(tactile_views(x), tactile_views(x))
        return l, {"byol": l.item()}

    def after_step(self) -> None:
        self.byol.update_target()


def train_tactile_encoder(play: PlayData, cfg: TrainConfig, repr_kind: str = "image", task: str | None = None,
                          val_fraction: float = 0.1, logdir: str | Path | None = None,
                          progress: bool = True) -> tuple[Encoder, dict[str, Any]]:
    """BYOL pretraining of a tactile encoder on play data; validation = whole held-out play episodes."""
    device = default_device()
    eps = np.unique(play.episode)
    n_val = int(round(val_fraction * len(eps))) if len(eps) >= 3 else 0
    val_eps = set(np.random.default_rng(cfg.seed).permutation(eps)[:n_val].tolist())
    is_val = np.isin(play.episode, list(val_eps))
    train_x, val_x = play.tactile[~is_val], play.tactile[is_val]
    torch.manual_seed(cfg.seed)  # the networks' initial weights, as well as the training, follow the seed
    obj = _TactileObjective(cfg, repr_kind, axis_scale(train_x), device)
    logger = ScalarLogger(logdir)
    try:
        hist = _run(obj, obj.sampler(train_x), obj.sampler(val_x) if len(val_x) >= 4 else None, cfg, logger,
                    progress, f"{task or 'task'} tactile byol")
    finally:
        logger.close()
    enc = obj.encoder.eval()
    enc.config.update(task=task, train=asdict(cfg), play_frames=int(len(play.tactile)),
                      contact_fraction=play.contact_fraction, train_seconds=hist["seconds"],
                      steps_done=hist["steps_done"], best_val=hist["best_val"], device=str(device))
    return enc, hist
