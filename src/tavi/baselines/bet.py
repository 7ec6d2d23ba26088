"""BC-BeT (Behavior Transformers, Shafiullah et al. 2022) on frozen encoder features.

* Actions (23-d absolute targets) are standardised per dimension and binned by k-means (64 bins; SciPy's
  ``kmeans2`` with k-means++ initialisation).
* A small causal transformer (6 layers, 6 heads, 120-d embedding, as in the paper's BeT config) reads a short window
  of per-step observation features (image ⊕ tactile ⊕ proprio, each dimension standardised over the demo frames)
  and predicts, at every position, the bin of that step's action (focal loss, γ = 2) and a per-bin offset from the
  bin centre (MSE on the true bin only).
* At act time the bin is sampled from the softmax of the last position's logits (``temperature``) and its offset
  is added to the centre; the result is mapped back to action units.

The transformer is torch's ``nn.TransformerEncoder`` with a causal mask (pre-norm, GELU). It trains on the CPU by
default, on a GPU when present (:func:`tavi._device.pick_device`).
"""

from __future__ import annotations

import json
import logging
import time
import warnings
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .._device import pick_device
from ..io import InputError, atomic_dir
from .features import ObservationFeatures, check_demos, check_modalities, read_policy_meta

log = logging.getLogger(__name__)

FORMAT = "tavi-bet"
VERSION = 1


@dataclass
class BeTConfig:
    """BC-BeT settings (defaults: the paper's BeT: 64 bins, 6 layers, 6 heads, 120-d embedding).

    Attributes:
        window: observation window length in steps (the reference's sequence length: 3).
        offset_weight: weight of the offset MSE (standardised action units) against the focal loss.
        steps, batch_size, lr, weight_decay: AdamW training of the transformer (batch = windows; the held-out
            loss levels off by 500-1000 steps: docs/baselines.md, ``python -m tavi.bench.bet_curve``).
        temperature: softmax temperature of bin sampling at act time.
        threads: torch CPU threads while training (None: torch's default).
    """

    n_bins: int = 64
    window: int = 3
    n_layer: int = 6
    n_head: int = 6
    n_embd: int = 120
    dropout: float = 0.1
    focal_gamma: float = 2.0
    offset_weight: float = 10.0
    steps: int = 1000
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 0.1
    kmeans_iters: int = 50
    temperature: float = 1.0
    modalities: tuple[str, ...] = ("image", "tactile", "proprio")
    seed: int = 0
    threads: int | None = 1

    def __post_init__(self):
        self.modalities = check_modalities(self.modalities)
        for name in ("n_bins", "window", "n_layer", "n_head", "n_embd", "steps", "batch_size", "kmeans_iters"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise InputError(f"BeT {name} must be a positive integer, got {v!r}")
        if self.n_embd % self.n_head:
            raise InputError(f"BeT n_embd ({self.n_embd}) must be divisible by n_head ({self.n_head})")
        if not self.temperature > 0 or not self.lr > 0 or self.offset_weight < 0 or not 0 <= self.dropout < 1:
            raise InputError("BeT temperature and lr must be > 0, offset_weight ≥ 0, dropout in [0, 1)")


def _stats(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and std of (N, D); a dimension that hardly moves gets the floor of a tenth of the median
    std (so it is not blown up to unit variance from noise)."""
    std = x.std(0)
    floor = max(0.1 * float(np.median(std)), 1e-6)
    return x.mean(0).astype(np.float32), np.maximum(std, floor).astype(np.float32)


def kmeans_bins(actions: np.ndarray, n_bins: int, iters: int = 50, seed: int = 0) -> np.ndarray:
    """k-means centres (n_bins, A) of (N, A) actions (SciPy ``kmeans2``, k-means++ start)."""
    from scipy.cluster.vq import kmeans2

    a = np.asarray(actions, np.float64)
    if len(a) < n_bins:
        raise InputError(f"BeT needs at least n_bins = {n_bins} action frames to fit its bins, got {len(a)}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        centres, _ = kmeans2(a, n_bins, iter=iters, minit="++", seed=np.random.default_rng(seed))
    if caught:
        log.info("k-means: %s", caught[0].message)
    return centres.astype(np.float32)


def focal_loss(logits: torch.Tensor, target: torch.Tensor, gamma: float = 2.0) -> torch.Tensor:
    """Mean focal loss −(1 − p_t)^γ log p_t of (N, K) logits against (N,) class indices (γ = 0: cross-entropy)."""
    logp = F.log_softmax(logits, dim=-1).gather(1, target[:, None]).squeeze(1)
    return (-((1 - logp.exp()) ** gamma) * logp).mean()


class BeTModel(nn.Module):
    """Causal transformer: (B, T, obs_dim) standardised features → (B, T, K) bin logits, (B, T, K, A) offsets."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: BeTConfig):
        super().__init__()
        self.act_dim, self.n_bins = act_dim, cfg.n_bins
        self.inp = nn.Linear(obs_dim, cfg.n_embd)
        self.pos = nn.Parameter(torch.zeros(1, cfg.window, cfg.n_embd))
        self.drop = nn.Dropout(cfg.dropout)
        layer = nn.TransformerEncoderLayer(cfg.n_embd, cfg.n_head, 4 * cfg.n_embd, cfg.dropout, activation="gelu",
                                           batch_first=True, norm_first=True)
        self.blocks = nn.TransformerEncoder(layer, cfg.n_layer, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.n_embd)
        self.head = nn.Linear(cfg.n_embd, cfg.n_bins * (1 + act_dim))
        nn.init.normal_(self.pos, std=0.02)
        mask = torch.triu(torch.full((cfg.window, cfg.window), float("-inf")), diagonal=1)
        self.register_buffer("causal", mask, persistent=False)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        B, T, _ = x.shape
        h = self.drop(self.inp(x) + self.pos[:, :T])
        h = self.norm(self.blocks(h, mask=self.causal[:T, :T], is_causal=True))
        out = self.head(h)
        logits = out[..., : self.n_bins]
        offsets = out[..., self.n_bins:].reshape(B, T, self.n_bins, self.act_dim)
        return logits, offsets


def bet_loss(model: BeTModel, obs: torch.Tensor, actions: torch.Tensor, centres: torch.Tensor, gamma: float,
             offset_weight: float) -> tuple[torch.Tensor, dict[str, float]]:
    """BeT loss of a batch: obs (B, T, D) and standardised actions (B, T, A); centres (K, A)."""
    logits, offsets = model(obs)
    a = actions.reshape(-1, actions.shape[-1])
    bins = torch.cdist(a, centres).argmin(1)
    cls = focal_loss(logits.reshape(-1, logits.shape[-1]), bins, gamma)
    off = offsets.reshape(-1, *offsets.shape[2:])[torch.arange(len(a), device=a.device), bins]
    mse = F.mse_loss(off, a - centres[bins])
    return cls + offset_weight * mse, {"focal": float(cls.detach()), "offset_mse": float(mse.detach())}


def window_indices(lengths: list[int], window: int) -> np.ndarray:
    """(N, window) global frame indices of the window ending at every frame; the start of a demo is padded by
    repeating its first frame (as at the start of an episode)."""
    out, start = [], 0
    for T in lengths:
        t = np.arange(T)[:, None] + np.arange(-window + 1, 1)[None]
        out.append(start + np.clip(t, 0, None))
        start += T
    return np.concatenate(out).astype(np.int64)


class BeTPolicy:
    """BC-BeT policy (:mod:`tavi.evaluation` interface). Sampling is seeded by ``seed``: the same policy object
    replays the same sequence of draws for the same observations.

    Args:
        features: frozen encoders and modalities (concatenated in that order).
        model: trained :class:`BeTModel`.
        centres: (K, A) bin centres, standardised action units.
        obs_stats / act_stats: (mean, std) per dimension of the concatenated features and of the actions.
    """

    name = "bet"

    def __init__(self, features: ObservationFeatures, model: BeTModel, centres: np.ndarray,
                 obs_stats: tuple[np.ndarray, np.ndarray], act_stats: tuple[np.ndarray, np.ndarray],
                 config: BeTConfig, seed: int | None = None):
        self.features, self.config = features, config
        self.model = model.eval()
        self.device = next(model.parameters()).device
        self.centres = torch.as_tensor(np.asarray(centres, np.float32), device=self.device)
        self.obs_stats = tuple(np.asarray(s, np.float32) for s in obs_stats)
        self.act_stats = tuple(np.asarray(s, np.float32) for s in act_stats)
        self.seed = config.seed if seed is None else seed
        self._gen = torch.Generator(device=self.device).manual_seed(self.seed)
        self._window: deque[np.ndarray] = deque(maxlen=config.window)

    def reset(self, placement=None) -> None:
        self._window.clear()

    def standardise(self, x: np.ndarray) -> np.ndarray:
        """(N, D) concatenated raw features → standardised (clipped to ±10) as the model was trained on."""
        mean, std = self.obs_stats
        return np.clip((np.asarray(x, np.float32) - mean) / std, -10, 10).astype(np.float32)

    def obs_vector(self, blocks: dict[str, np.ndarray]) -> np.ndarray:
        """Standardised, concatenated features (N, D) of feature blocks (each (N, D_m), the features' order)."""
        return self.standardise(np.concatenate([blocks[m] for m in self.features.modalities], axis=-1))

    @torch.no_grad()
    def sample(self, obs_window: np.ndarray, n: int = 1) -> np.ndarray:
        """``n`` action draws (n, A) in action units for one standardised window (T, D) (its last step acts)."""
        x = torch.as_tensor(obs_window[None], device=self.device)
        logits, offsets = self.model(x)
        logits, offsets = logits[0, -1] / self.config.temperature, offsets[0, -1]
        bins = torch.multinomial(F.softmax(logits, -1), n, replacement=True, generator=self._gen)
        a = (self.centres[bins] + offsets[bins]).cpu().numpy()
        mean, std = self.act_stats
        return (a * std + mean).astype(np.float64)

    def act_vector(self, x: np.ndarray) -> np.ndarray:
        """The action for one standardised feature vector (D,), appended to the episode's window."""
        if not self._window:
            self._window.extend([x] * self.config.window)  # an episode starts with a window of its first frame
        else:
            self._window.append(x)
        return self.sample(np.stack(self._window))[0]

    def act(self, obs: dict, step: int) -> np.ndarray:
        """(23,) absolute action for one env observation."""
        return self.act_vector(self.obs_vector(self.features.obs_blocks(obs))[0])

    # ------------------------------------------------------------------------------------------- files
    def save(self, path: str | Path, overwrite: bool = False) -> Path:
        """Write the policy directory ``path``: ``bet.json`` (config, sizes), ``model.pt`` (weights, bins,
        normalisation) and the encoders; atomically."""
        with atomic_dir(path, overwrite=overwrite) as tmp:
            enc = self.features.save(tmp)
            torch.save({"state_dict": {k: v.detach().cpu() for k, v in self.model.state_dict().items()},
                        "centres": self.centres.cpu(),
                        "obs_mean": torch.from_numpy(self.obs_stats[0]), "obs_std": torch.from_numpy(self.obs_stats[1]),
                        "act_mean": torch.from_numpy(self.act_stats[0]), "act_std": torch.from_numpy(self.act_stats[1])},
                       tmp / "model.pt")
            meta = {"format": FORMAT, "version": VERSION,
                    "config": {**asdict(self.config), "modalities": list(self.config.modalities)},
                    "obs_dim": int(self.model.inp.in_features), "act_dim": int(self.model.act_dim), "features": enc}
            (tmp / "bet.json").write_text(json.dumps(meta, indent=2) + "\n")
        return Path(path)

    @classmethod
    def load(cls, path: str | Path, device=None) -> "BeTPolicy":
        """Load a directory written by :meth:`save` (a clear :class:`~tavi.io.InputError` if it is not one)."""
        path = Path(path)
        meta = read_policy_meta(path, "bet.json", FORMAT, VERSION, "BeT")
        dev = pick_device(device)
        try:
            cfg = BeTConfig(**{**meta["config"], "modalities": tuple(meta["config"]["modalities"])})
            blob = torch.load(path / "model.pt", map_location="cpu", weights_only=True)
            model = BeTModel(int(meta["obs_dim"]), int(meta["act_dim"]), cfg)
            model.load_state_dict(blob["state_dict"])
        except (KeyError, TypeError, OSError, RuntimeError, ValueError) as e:
            raise InputError(f"{path}: broken BeT policy ({type(e).__name__}: {e})") from None
        features = ObservationFeatures.load(path, meta["features"], device=dev)
        return cls(features, model.to(dev), blob["centres"].numpy(),
                   (blob["obs_mean"].numpy(), blob["obs_std"].numpy()),
                   (blob["act_mean"].numpy(), blob["act_std"].numpy()), cfg)


def fit_bet_arrays(obs: np.ndarray, actions: np.ndarray, lengths: list[int], config: BeTConfig | None = None,
                   features: ObservationFeatures | None = None, device=None,
                   progress: bool = False) -> tuple[BeTPolicy, dict]:
    """Train BeT on per-step feature vectors.

    Args:
        obs: (N, D) concatenated (unstandardised) observation features of all demo frames, demo after demo.
        actions: (N, A) the action sent after each frame.
        lengths: frames per demo (sum = N); windows never cross demos.
        features: the encoders that made ``obs`` (kept with the policy for acting in the env); None for a policy
            used only through :meth:`BeTPolicy.sample` / :meth:`BeTPolicy.act_vector`.
    Returns:
        the policy and a history dict (``loss``, ``focal``, ``offset_mse`` per logged step, ``seconds``).
    """
    cfg = config or BeTConfig()
    obs, actions = np.asarray(obs, np.float32), np.asarray(actions, np.float32)
    if obs.ndim != 2 or actions.ndim != 2 or len(obs) != len(actions) or sum(lengths) != len(obs):
        raise ValueError(f"BeT data: obs (N, D) and actions (N, A) with N = sum(lengths); got {obs.shape}, "
                         f"{actions.shape}, sum(lengths) = {sum(lengths)}")
    dev = pick_device(device)
    old_threads = torch.get_num_threads()
    if cfg.threads and dev.type == "cpu":
        torch.set_num_threads(cfg.threads)
    try:
        t0 = time.perf_counter()
        obs_stats, act_stats = _stats(obs), _stats(actions)
        x = np.clip((obs - obs_stats[0]) / obs_stats[1], -10, 10).astype(np.float32)
        a = ((actions - act_stats[0]) / act_stats[1]).astype(np.float32)
        centres = kmeans_bins(a, cfg.n_bins, cfg.kmeans_iters, cfg.seed)
        torch.manual_seed(cfg.seed)
        model = BeTModel(x.shape[1], a.shape[1], cfg).to(dev)
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, betas=(0.9, 0.95))
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.steps, eta_min=cfg.lr * 0.1)
        idx = window_indices(list(lengths), cfg.window)
        xt, at = torch.from_numpy(x).to(dev), torch.from_numpy(a).to(dev)
        ct = torch.from_numpy(centres).to(dev)
        rng = np.random.default_rng(cfg.seed)
        hist: dict = {"step": [], "loss": [], "focal": [], "offset_mse": []}
        from tqdm import tqdm

        model.train()
        for step in tqdm(range(cfg.steps), desc="BeT", disable=not progress, leave=False):
            w = torch.from_numpy(idx[rng.integers(0, len(idx), cfg.batch_size)]).to(dev)
            loss, parts = bet_loss(model, xt[w], at[w], ct, cfg.focal_gamma, cfg.offset_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            sched.step()
            if step % 100 == 0 or step == cfg.steps - 1:
                hist["step"].append(step)
                hist["loss"].append(float(loss.detach()))
                hist["focal"].append(parts["focal"])
                hist["offset_mse"].append(parts["offset_mse"])
        hist["seconds"] = time.perf_counter() - t0
    finally:
        torch.set_num_threads(old_threads)
    log.info("trained BeT (%d frames, %d bins) in %.1f s: loss %.3f", len(x), cfg.n_bins, hist["seconds"],
             hist["loss"][-1])
    feats = features or ObservationFeatures(None, None, ("proprio",))
    return BeTPolicy(feats, model.eval(), centres, obs_stats, act_stats, cfg), hist


def fit_bet(demos, image_encoder=None, tactile_encoder=None, config: BeTConfig | None = None, device=None,
            progress: bool = False) -> tuple[BeTPolicy, dict]:
    """Train BC-BeT on demonstrations with frozen encoders.

    Args:
        demos: list of :class:`tavi.data.AlignedDemo`.
        image_encoder: frozen image encoder, needed for the ``image`` modality.
        tactile_encoder: frozen tactile encoder; None uses the per-pad force sums.
        config: :class:`BeTConfig` (default: the paper's sizes, image + tactile + proprio).
    Returns:
        the policy and the training history.
    """
    cfg = config or BeTConfig()
    check_demos(demos, "tactile" in cfg.modalities)
    features = ObservationFeatures(image_encoder, tactile_encoder, cfg.modalities)
    blocks = features.demo_blocks(demos)
    obs = np.concatenate([blocks[m] for m in cfg.modalities], axis=-1)
    actions = np.concatenate([np.asarray(d.action, np.float32) for d in demos])
    return fit_bet_arrays(obs, actions, [len(d) for d in demos], cfg, features, device, progress)
