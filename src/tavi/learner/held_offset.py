"""An episode-level residual learner: one offset per episode, chosen from the first frame, held through the episode.

Beyond the paper. DrQ-v2 learns a per-step offset from a reward that only arrives with the episode's last frames;
when what the base policy gets wrong is *where the object lies* (a grasp to shift by a few centimetres, the same
for the whole reach), that is a contextual bandit: context = the first frame, action = the offset, payoff = the
episode's OT return. This learner solves that bandit directly:

* **context** (``context``), from the first frame only, never from object state:
  ``"image_change"``: where the first frame differs from the demonstration's first frame — the centroid
  (and, with ``change_moments`` > 2, the mass and second moments) of the pixels that changed (the robot starts at
  the same home pose, so what changed is the object: its old and new place), standardised with the statistics of
  the training episodes so far;
  ``"table_change"`` (default): the centroid of that change seen through the calibrated camera (the env's
  ``camera``) — back-projected onto the horizontal plane at the task's ``object_height`` — times 2 (the change
  covers the object's old and new place, and its centroid lies half-way between them), in units of the arm
  offset: where the object lies on the table, plus a constant (its place in the demonstration). A shift of the
  object asks for the same shift of the wrist, so the shift map below starts at, and is pulled towards, the
  identity (x to dim 16, y to dim 17) instead of the best episodes' fit (measured at the evaluation placements:
  within 5-6 mm of the object's true shift, std 2-3 mm); with ``kernel="relative"`` it is fixed there;
  ``"features"``: the first frame's image features (the policy input's ``start`` block, else its ``image`` block
  at step 0) projected on their first ``context_dims`` principal components, refitted on the first frames of all
  training episodes so far. That projection is not whitened: the components keep their relative scale.
* **critic** ``Q(context, offset) -> episode return``, refitted on every episode so far after each episode (returns
  standardised): a Gaussian process (``critic="gp"``, default; marginal-likelihood fit) or a bootstrapped ensemble
  of small MLPs (``"ensemble"``). The GP's kernel ``kernel="shift"`` (the default with the image_change and features
  contexts) is an RBF on the context and on
  *the offset minus a learned linear function of the context*: where the object lies moves the good offset with
  it, and what succeeds relative to that shift is the same everywhere, so ~100 episodes suffice to learn both.
  The shift map is pulled towards a least-squares fit of the best quarter of the episodes' offsets on their
  contexts (``shift_prior``), or towards the identity for ``table_change``. ``kernel="relative"`` (table_change
  only, and its default) keeps just the second part, the map fixed at the identity: an RBF on the offset relative
  to the object's estimated shift, the same landscape for every placement, which pools all episodes into one
  low-dimensional fit. ``kernel="ard"`` is a plain RBF with one length scale per input.
* **acting**: the first ``seed_episodes`` offsets are uniform random (over the box, or, with ``relative_box``
  (table_change; 0.75 by default), within that half-width around the object's estimated shift); then, in
  training, the best of a fixed set of candidate offsets (with ``relative_box``, those within it) by the GP's
  upper confidence bound (or, for the ensemble, Thompson sampling: one member drawn per episode). Evaluation takes
  the best posterior mean (less ``eval_std_penalty`` std; the ensemble's mean). The offset is in actor units
  ([-1, 1] per masked dim), multiplied by the task's offset scale and by the per-step mask multiplier
  (``--arm-offset-window reach`` confines it to the reach and grasp).

It plugs into :class:`tavi.learner.online.TaviTrainer` with the same interface as the DrQ-v2 agent
(``episode_start``, ``act``, ``end_episode``, ``state_dict``) plus ``set_context``, which the trainer calls with
the episode's first frame; it has no per-step updates.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from .._device import pick_device


CONTEXTS = ("image_change", "table_change", "features")
#: Action dims of the wrist's x and y position offsets: what a ``table_change`` context's two entries move.
ARM_XY_DIMS = (16, 17)


def image_change_moments(image: np.ndarray, reference: np.ndarray, threshold: float = 30.0) -> np.ndarray:
    """(6,) moments of where ``image`` differs from ``reference`` (uint8 (H, W, 3) each): the change mask is the
    pixels whose summed absolute channel difference exceeds ``threshold``, weighted by that difference; returns its
    centroid (x, y as fractions of the width and height), its mass (the mean weight over the image, in 0..3) and
    its second central moments (xx, yy, xy). All zeros when nothing changed."""
    a, b = np.asarray(image), np.asarray(reference)
    if a.shape != b.shape or a.ndim != 3:
        raise ValueError(f"image_change_moments needs two images of the same (H, W, C) shape, got {a.shape} and "
                         f"{b.shape}")
    d = np.abs(a.astype(np.float32) - b.astype(np.float32)).sum(-1) / 255.0
    d = np.where(d > threshold / 255.0, d, 0.0)
    m = float(d.sum())
    if m <= 0:
        return np.zeros(6)
    h, w = d.shape
    y, x = np.mgrid[0:h, 0:w]
    x, y = (x + 0.5) / w, (y + 0.5) / h
    cx, cy = float((d * x).sum() / m), float((d * y).sum() / m)
    return np.array([cx, cy, m / (h * w), float((d * (x - cx) ** 2).sum() / m), float((d * (y - cy) ** 2).sum() / m),
                     float((d * (x - cx) * (y - cy)).sum() / m)])


@dataclass(frozen=True)
class HeldOffsetConfig:
    context: str = "table_change"  # or "image_change", "features"
    change_threshold: float = 30.0  # image_change: summed |RGB difference| (0-765) that counts as changed
    change_moments: int = 2  # image_change: how many of the moments (centroid x, y, mass, xx, yy, xy) to use
    context_dims: int = 8  # features: principal components of the first frame's image features
    ensemble: int = 5  # critics in the bootstrapped ensemble
    hidden_dim: int = 64
    # "ensemble": bootstrapped MLPs, Thompson sampling; "gp": a Gaussian process (kernel below, fitted by marginal
    # likelihood), upper confidence bound mean + ucb_beta * std
    critic: str = "gp"
    ucb_beta: float = 1.5
    # gp, evaluation: the offset maximising mean - eval_std_penalty * std (0: the posterior mean). Measured on the
    # previous defaults' (kernel shift, whole box) 8 seeds, re-evaluated: 0.5 / 1 / 2 gave peg 8.6 / 8.9 / 8.9 and
    # sponge 7.8 / 7.6 / 7.9 (0: 8.0, 8.0)
    eval_std_penalty: float = 0.0
    # gp: "ard" (one length scale per input), "shift" (the payoff is a function of the offset minus a learned
    # linear function of the context, plus a slow dependence on the context) or "relative" (table_change only: a
    # function of the offset relative to the object's estimated shift alone, the map fixed at the identity).
    # Measured (with relative_box 0.75, the encoders of seeds 0-7): relative peg 9.4, sponge 8.5 of 10; shift
    # 8.9, 8.5. "auto" (default): "relative" for the table_change context, else "shift" (set when the config is made)
    kernel: str = "auto"
    # gp: lower bound of the kernel's length scales of the offset dims (actor units; 0.15 = 6 mm on the sponge's
    # wrist, 7.5 mm on the peg's): the sponge's failing stripes are about 5 mm wide. With the image_change context's
    # learned map 0.3 was better (shorter ones fitted noise); with table_change's identity map, 0.15 was
    min_offset_length_scale: float = 0.15
    # gp: upper bound of the offset dims' length scales (actor units; the action box is 2 wide). With kernel shift,
    # a flat fit along one dim (peg seed 5: 15) leaves that dim's choice to chance; a bound of 1 repaired that seed
    # (3 -> 7/10) and seed 6 (6 -> 10) but broke peg seed 2 (10 -> 5) and sponge seed 1 (9 -> 1): no bound by default
    max_offset_length_scale: float = 20.0
    # gp, ard and shift: lower bound of the context dims' length scales (standardised context units; at most 20,
    # the upper bound)
    min_context_length_scale: float = 0.05
    # gp, shift: weight of |A - A_prior|² added to the negative log marginal likelihood, A_prior = the least-squares
    # map from context to offset of the best-returning quarter of the episodes (context table_change: the identity)
    # (0: A by marginal likelihood alone)
    shift_prior: float = 20.0
    # "relu", or "tanh": saturating units, which extrapolate flatter beyond the offsets tried so far
    activation: str = "relu"
    fit_steps: int = 300  # full-batch Adam steps per critic per refit
    lr: float = 3e-3
    weight_decay: float = 1e-3
    seed_episodes: int = 20  # uniform random offsets before the first fit (10 was measured worse)
    # table_change: > 0 confines the offsets to this half-width (actor units) around the object's estimated shift
    # (the context less the mean context so far): the seed episodes' uniform draws and the candidates searched.
    # 0: the whole box. 0.75 (3 cm on the sponge's wrist, 3.75 cm on the peg's): the good corrections measured lie
    # within 2 cm, and beyond the box lie a miss that one sponge encoder (seed 1's) rewards like a success (the
    # wrist 4.8 cm off) and a second success band of the peg's. On 8 seeds (relative kernel): box 0.75 peg 9.4, sponge
    # 8.5; 0.5: 9.1, 7.4; whole box 9.1, 8.1. (Seed episodes alone within 0.6, kernel shift: peg 8.0, sponge 7.4.)
    relative_box: float = 0.75
    candidates: int = 4096  # candidate offsets searched for the best (a fixed set, drawn once)

    def __post_init__(self):
        for f in ("change_moments", "context_dims", "ensemble", "hidden_dim", "fit_steps", "seed_episodes",
                  "candidates"):
            if getattr(self, f) < 1:
                raise ValueError(f"held_offset.{f} must be >= 1, got {getattr(self, f)}")
        if self.critic not in ("ensemble", "gp"):
            raise ValueError(f"held_offset.critic must be ensemble or gp, got {self.critic!r}")
        if self.kernel == "auto":
            object.__setattr__(self, "kernel", "relative" if self.context == "table_change" else "shift")
        if self.kernel not in ("ard", "shift", "relative"):
            raise ValueError(f"held_offset.kernel must be auto, ard, shift or relative, got {self.kernel!r}")
        if self.kernel == "relative" and self.context != "table_change":  # say which setting to change
            raise ValueError("held_offset.kernel relative needs context table_change (the object's shift in offset "
                             f"units), got context {self.context!r}")
        if self.relative_box < 0 or self.min_context_length_scale <= 0:
            raise ValueError("held_offset.relative_box must be >= 0 and held_offset.min_context_length_scale > 0")
        if self.activation not in ("relu", "tanh"):
            raise ValueError(f"held_offset.activation must be relu or tanh, got {self.activation!r}")
        if self.change_moments > 6:
            raise ValueError(f"held_offset.change_moments must be 1..6, got {self.change_moments}")
        if self.context not in CONTEXTS:
            raise ValueError(f"held_offset.context must be one of {CONTEXTS}, got {self.context!r}")
        if self.shift_prior < 0 or not 0 < self.min_offset_length_scale <= self.max_offset_length_scale:
            raise ValueError("held_offset.shift_prior must be >= 0 and 0 < held_offset.min_offset_length_scale <= "
                             "max_offset_length_scale")
        if self.eval_std_penalty < 0 or self.ucb_beta < 0:
            raise ValueError("held_offset.eval_std_penalty and held_offset.ucb_beta must be >= 0")
        if self.lr <= 0 or self.weight_decay < 0:
            raise ValueError("held_offset.lr must be > 0 and held_offset.weight_decay >= 0")

    def to_dict(self) -> dict:
        return asdict(self)


def _mlp(n_in: int, hidden: int, activation: str = "relu") -> nn.Module:
    act = nn.Tanh if activation == "tanh" else nn.ReLU
    return nn.Sequential(nn.Linear(n_in, hidden), act(), nn.Linear(hidden, hidden), act(), nn.Linear(hidden, 1))


class _GP:
    """Exact GP regression with an RBF kernel on a learned linear map ``P`` of the inputs (``k = sf² exp(-|P(x -
    x')|² / 2)``); hyperparameters by maximising the marginal likelihood, from each of ``inits`` (the best fit is
    kept). Not saved: the agent refits it from its stored episodes (the fit is deterministic).

    ``kernel``: ``"ard"``, one length scale per input (P diagonal); ``"shift"``, for inputs (context c: the first
    ``n_ctx`` columns; offset a: the rest), the distance is |(c - c') / lc|² + |((a - a') - A (c - c')) / la|² with
    the shift map A (n_a, n_ctx) learned too — a payoff that depends on the offset *relative to a linear function
    of the context* (the same correction, moved with the object) gets long length scales along that shift and short
    ones across it; ``"relative"``, only the second term, with A fixed at ``inits[0]``. ``inits``: starting values
    of A (None: zeros). The offset dims' length scales stay within [``min_offset_ls``, ``max_offset_ls``], the
    context dims' within [``min_context_ls``, 20]."""

    def __init__(self, x: np.ndarray, y: np.ndarray, kernel: str = "ard", n_ctx: int = 0, steps: int = 150,
                 lr: float = 0.05, inits: list[np.ndarray | None] | None = None, min_offset_ls: float = 0.05,
                 prior_mean: np.ndarray | None = None, prior_weight: float = 0.0, max_offset_ls: float = 20.0,
                 min_context_ls: float = 0.05):
        self.x = torch.as_tensor(x, dtype=torch.float64)
        y = torch.as_tensor(y, dtype=torch.float64)
        self.kernel, self.n_ctx = kernel, n_ctx
        d = self.x.shape[1]
        n_a = d - n_ctx
        n = len(y)
        eye = torch.eye(n, dtype=torch.float64)
        best = None
        if kernel == "relative" and not (inits and inits[0] is not None):
            raise ValueError("the relative kernel needs its fixed map as inits[0]")
        for a0 in (inits or [None]):
            log_ls = torch.zeros(d, dtype=torch.float64)  # length scales start at 1 (unit inputs)
            if kernel == "shift":
                log_ls[:n_ctx] = np.log(max(3.0, min(min_context_ls, 20.0)))  # the context alone starts nearly ignored
            log_ls.requires_grad_(True)
            w = torch.zeros((n_a, n_ctx), dtype=torch.float64) if a0 is None \
                else torch.as_tensor(np.asarray(a0, np.float64).reshape(n_a, n_ctx)).clone()
            w.requires_grad_(kernel == "shift")  # "relative": the map stays at its start
            log_sf = torch.zeros((), dtype=torch.float64, requires_grad=True)
            log_sn = torch.tensor(np.log(0.3), dtype=torch.float64, requires_grad=True)
            params = [log_ls, log_sf, log_sn] + ([w] if kernel == "shift" else [])
            opt = torch.optim.Adam(params, lr=lr)
            for i in range(steps + 1):
                K = self._k(self.x, self.x, self._proj(log_ls, w), log_sf) + (torch.exp(2 * log_sn) + 1e-6) * eye
                L = torch.linalg.cholesky(K)
                alpha = torch.cholesky_solve(y[:, None], L)
                nll = 0.5 * (y[:, None] * alpha).sum() + torch.log(torch.diagonal(L)).sum()
                if prior_weight > 0 and prior_mean is not None:
                    nll = nll + prior_weight * ((w - torch.as_tensor(prior_mean, dtype=torch.float64)) ** 2).sum()
                if i == steps:
                    break
                opt.zero_grad()
                nll.backward()
                opt.step()
                with torch.no_grad():
                    log_ls[:n_ctx].clamp_(np.log(min(min_context_ls, 20.0)), np.log(20.0))
                    log_ls[n_ctx:].clamp_(np.log(min_offset_ls), np.log(max(max_offset_ls, min_offset_ls)))
                    log_sn.clamp_(np.log(1e-3), np.log(2.0))
            if best is None or float(nll.detach()) < best[0]:  # keep the factorisation of the best start
                best = (float(nll.detach()), self._proj(log_ls, w).detach(), log_sf.detach(), w.detach(),
                        L.detach(), alpha.detach())
        _, self.P, self.log_sf, self.w, self.L, self.alpha = best

    def _proj(self, log_ls, w):
        d = len(log_ls)
        if self.kernel == "ard":
            return torch.diag(torch.exp(-log_ls))
        k = self.n_ctx
        inv = torch.exp(-log_ls)
        bottom = torch.cat([-inv[k:, None] * w, torch.diag(inv[k:])], 1)
        if self.kernel == "relative":  # the offset relative to the map of the context, nothing else
            return bottom
        top = torch.cat([torch.diag(inv[:k]), torch.zeros((k, d - k), dtype=torch.float64)], 1)
        return torch.cat([top, bottom], 0)

    @staticmethod
    def _k(a, b, P, log_sf):
        d2 = (((a[:, None, :] - b[None, :, :]) @ P.T) ** 2).sum(-1)
        return torch.exp(2 * log_sf) * torch.exp(-0.5 * d2)

    @torch.no_grad()
    def predict(self, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xs = torch.as_tensor(xs, dtype=torch.float64)
        ks = self._k(xs, self.x, self.P, self.log_sf)
        mean = (ks @ self.alpha)[:, 0]
        v = torch.cholesky_solve(ks.T, self.L)
        var = torch.exp(2 * self.log_sf) - (ks * v.T).sum(-1)
        return mean.numpy(), torch.sqrt(var.clamp(min=1e-12)).numpy()



class HeldOffsetAgent:
    """The learner; actions in actor units, [-1, 1]^action_dim, zero on masked dims (like the DrQ-v2 agent's)."""

    per_step_updates = False

    def __init__(self, obs_dim: int, action_dim: int, config: HeldOffsetConfig = HeldOffsetConfig(),
                 mask: np.ndarray | None = None, device: str | None = None, seed: int = 0):
        self.config = config
        self.device = pick_device(device)
        self.obs_dim, self.action_dim = obs_dim, action_dim
        mask = np.ones(action_dim) if mask is None else np.asarray(mask, dtype=np.float64)
        if mask.shape != (action_dim,):
            raise ValueError(f"mask must have shape ({action_dim},), got {mask.shape}")
        self.dims = np.flatnonzero(mask)
        if len(self.dims) == 0:
            raise ValueError("the offset mask has no dims to learn")
        self.rng = np.random.default_rng(seed)
        self._set_seed(seed)
        self.contexts: list[np.ndarray] = []  # raw first-frame context vectors
        self.offsets: list[np.ndarray] = []  # chosen offsets (masked dims)
        self.returns: list[float] = []
        self.critics: list[nn.Module] = []
        self.pca: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # mean, components (k, D), scales
        self.ret_stats = (0.0, 1.0)
        self.held: np.ndarray | None = None  # offset (masked dims) of the running episode
        self._episode_ctx: np.ndarray | None = None  # raw context of the running episode (set_context)

    def _set_seed(self, seed: int) -> None:
        self.seed = seed
        cand = np.random.default_rng(seed + 7).uniform(-1, 1, (self.config.candidates, len(self.dims)))
        cand[0] = 0.0  # the base policy is always a candidate
        self.candidates = cand.astype(np.float32)

    # ----------------------------------------------------------------------------------------------- context
    def _project(self, raw: np.ndarray) -> np.ndarray:
        mean, comps, scale = self.pca
        return ((np.asarray(raw, np.float64) - mean) @ comps.T / scale).astype(np.float32)

    def _fit_pca(self) -> None:
        """The context projection: standardisation (image_change, table_change) or principal components
        (features)."""
        x = np.stack(self.contexts).astype(np.float64)
        mean = x.mean(0)
        if self.config.context != "features":
            std = x.std(0)
            std = np.maximum(std, 1e-3 * max(float(std.max()), 1e-12))
            self.pca = (mean, np.eye(x.shape[1]), std)
            return
        _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
        k = min(self.config.context_dims, len(x) - 1, vt.shape[0])
        scale = max(float(s[0]) / np.sqrt(len(x)), 1e-8)  # one scale for all components: not whitened
        self.pca = (mean, vt[:k], np.full(k, scale))

    # ----------------------------------------------------------------------------------------------- critics
    def _fit(self) -> None:
        c = self.config
        self._fit_pca()
        ctx = np.stack([self._project(r) for r in self.contexts])
        xn = np.concatenate([ctx, np.stack(self.offsets)], 1).astype(np.float32)
        ret = np.asarray(self.returns, np.float64)
        self.ret_stats = (float(ret.mean()), float(max(ret.std(), 1e-6)))
        yn = ((ret - self.ret_stats[0]) / self.ret_stats[1]).astype(np.float32)
        if c.critic == "gp":
            inits, prior = None, None
            if c.kernel in ("shift", "relative") and c.context == "table_change":  # the object's shift is the wrist's
                prior = self._identity_map()
                inits = [prior]
            elif c.kernel == "shift":  # from no shift, and from the offsets of the best episodes regressed on context
                prior = self._elite_map(ctx, 0.25)
                inits = [None, prior, self._elite_map(ctx, 0.1)]
            self.critics = [_GP(xn, yn, kernel=c.kernel, n_ctx=ctx.shape[1],
                                inits=inits, min_offset_ls=c.min_offset_length_scale, prior_mean=prior,
                                prior_weight=c.shift_prior, max_offset_ls=c.max_offset_length_scale,
                                min_context_ls=c.min_context_length_scale)]
            return
        x = torch.as_tensor(xn, device=self.device)
        y = torch.as_tensor(yn, device=self.device)[:, None]
        gen = torch.Generator().manual_seed(self.seed * 100_003 + len(self.returns))
        self.critics = []
        for _ in range(c.ensemble):
            idx = torch.as_tensor(self.rng.integers(0, len(x), len(x)), device=self.device)  # bootstrap sample
            net = _mlp(x.shape[1], c.hidden_dim, c.activation)
            for p in net.parameters():  # seeded init, independent of torch's global RNG
                if p.dim() > 1:
                    nn.init.kaiming_uniform_(p, a=np.sqrt(5), generator=gen)
                else:
                    nn.init.uniform_(p, -0.05, 0.05, generator=gen)
            net = net.to(self.device)
            opt = torch.optim.Adam(net.parameters(), lr=c.lr, weight_decay=c.weight_decay)
            for _ in range(c.fit_steps):
                loss = ((net(x[idx]) - y[idx]) ** 2).mean()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            self.critics.append(net.eval())

    def _elite_map(self, ctx: np.ndarray, fraction: float = 0.25) -> np.ndarray:
        """(n_dims, n_ctx) least-squares slope of the offsets of the best-returning ``fraction`` of the episodes (at
        least 4, at most all) on their projected contexts: a first guess of how the good offset moves with the
        context."""
        k = min(len(self.returns), max(4, int(len(self.returns) * fraction)))
        top = np.argsort(-np.asarray(self.returns))[:k]
        X = np.concatenate([ctx[top], np.ones((k, 1))], 1).astype(np.float64)
        coef, *_ = np.linalg.lstsq(X, np.stack(self.offsets)[top].astype(np.float64), rcond=None)
        return coef[:-1].T

    def _xy_map(self) -> np.ndarray:
        """(n_dims, 2) 0/1 map from a ``table_change`` context's (x, y) to the learned offset dims: x moves dim 16,
        y dim 17, one to one."""
        out = np.zeros((len(self.dims), len(ARM_XY_DIMS)))
        for i, d in enumerate(self.dims):
            if d in ARM_XY_DIMS:
                out[i, ARM_XY_DIMS.index(d)] = 1.0
        return out

    def _identity_map(self) -> np.ndarray:
        """The shift map of a ``table_change`` context (in the offset's units) in projected context units."""
        std = self.pca[2]
        if len(std) != len(ARM_XY_DIMS):
            raise ValueError(f"a table_change context has {len(ARM_XY_DIMS)} entries, got {len(std)}")
        return self._xy_map() * std[None, :]

    @torch.no_grad()
    def values(self, context: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """(ensemble, N) predicted episode returns of ``offsets`` (N, n_dims) for one raw context vector."""
        if not self.critics:
            raise ValueError("the critics are not fitted yet")
        z = np.repeat(self._project(context)[None], len(offsets), 0)
        x = np.concatenate([z, np.asarray(offsets, np.float32)], 1)
        if self.config.critic == "gp":  # (2, N): mean - std and mean + std: .mean(0) is the mean
            mean, std = self.critics[0].predict(x)
            q = np.stack([mean - std, mean + std])
        else:
            xt = torch.as_tensor(x, device=self.device)
            q = torch.stack([net(xt)[:, 0] for net in self.critics]).cpu().numpy()
        return q * self.ret_stats[1] + self.ret_stats[0]

    def _choose(self, context: np.ndarray, eval_mode: bool) -> np.ndarray:
        if not self.critics:  # before the first fit: the base policy in evaluation, random offsets in training
            if eval_mode:
                return np.zeros(len(self.dims))
            u = self.rng.uniform(-1, 1, len(self.dims))
            if self.config.relative_box > 0 and self.config.context == "table_change":
                return np.clip(u * self.config.relative_box + self._estimated_shift(context), -1.0, 1.0)
            return u
        cand = self.candidates
        if self.config.relative_box > 0 and self.config.context == "table_change":
            near = np.all(np.abs(cand - self._estimated_shift(context)) <= self.config.relative_box, 1)
            if near.any():  # else (a shift beyond the box's reach) the whole box
                cand = cand[near]
        q = self.values(context, cand)
        if self.config.critic == "gp":  # upper confidence bound in training, the posterior mean in evaluation
            mean, std = q.mean(0), (q[1] - q[0]) / 2
            v = mean - self.config.eval_std_penalty * std if eval_mode else mean + self.config.ucb_beta * std
        else:
            v = q.mean(0) if eval_mode else q[self.rng.integers(len(q))]
        return cand[int(np.argmax(v))].astype(np.float64)

    def _estimated_shift(self, context: np.ndarray) -> np.ndarray:
        """(n_dims,) the object's estimated shift from a raw ``table_change`` context, in offset units: the context
        less the mean context so far (the contexts' constant is twice the demonstration's object place, and the
        placements centre on it), on the wrist's x and y dims."""
        shift = np.asarray(context, np.float64) - np.stack(self.contexts + [np.asarray(context)]).mean(0)
        return self._xy_map() @ shift

    # ------------------------------------------------------------------------------------------------ acting
    def episode_start(self) -> None:
        self.held, self._episode_ctx = None, None

    def set_context(self, context: np.ndarray) -> None:
        """The running episode's context (raw: image-change moments, the object's shift on the table or image
        features of its first frame). Non-finite entries (nothing changed in the image: the object lies where it
        lay in the demonstration) take the mean of the training episodes' contexts so far (0 before any)."""
        ctx = np.asarray(context, np.float64).reshape(-1).copy()
        bad = ~np.isfinite(ctx)
        if bad.any():
            fill = np.mean(self.contexts, 0) if self.contexts else np.zeros_like(ctx)
            ctx[bad] = fill[bad]
        self._episode_ctx = ctx

    def act(self, obs: np.ndarray, step: int, eval_mode: bool = False, scale: np.ndarray | None = None) -> np.ndarray:
        """The episode's held offset (chosen at its first step from the context), times the mask multiplier
        ``scale``. ``obs`` is not used: the offset depends on the episode's first frame only."""
        if self.held is None:
            if self._episode_ctx is None:
                raise ValueError("set_context must be called at the start of each episode, before act")
            self.held = self._choose(self._episode_ctx, eval_mode)
        out = np.zeros(self.action_dim)
        out[self.dims] = self.held
        return out * (1.0 if scale is None else np.asarray(scale, dtype=np.float64))

    def end_episode(self, episode_return: float) -> dict[str, float]:
        """Record the finished training episode's (context, offset, return) and refit."""
        if self.held is None:
            raise ValueError("end_episode called before the episode's first act")
        self.contexts.append(self._episode_ctx)
        self.offsets.append(self.held.astype(np.float32))
        self.returns.append(float(episode_return))
        if len(self.returns) >= self.config.seed_episodes:
            self._fit()
        return {"offset_norm": float(np.linalg.norm(self.held))}

    def update(self, batch, step: int) -> dict[str, float]:
        return {}

    # ------------------------------------------------------------------------------------------------- state
    def state_dict(self) -> dict:
        return copy.deepcopy({
            "contexts": [c.tolist() for c in self.contexts], "offsets": [o.tolist() for o in self.offsets],
            "returns": list(self.returns),
            "critics": [] if self.config.critic == "gp" else [n.state_dict() for n in self.critics],
            "pca": None if self.pca is None else [v.tolist() for v in self.pca],
            "ret_stats": list(self.ret_stats), "rng": self.rng.bit_generator.state,
            "held": None if self.held is None else self.held.tolist(),
            "episode_ctx": None if self._episode_ctx is None else self._episode_ctx.tolist(),
            "seed": self.seed, "config": self.config.to_dict(),
        })

    def load_state_dict(self, s: dict) -> None:
        self._set_seed(int(s["seed"]))
        self.contexts = [np.asarray(c, np.float64) for c in s["contexts"]]
        self.offsets = [np.asarray(o, np.float32) for o in s["offsets"]]
        self.returns = [float(r) for r in s["returns"]]
        self.pca = None if s["pca"] is None else tuple(np.asarray(v, np.float64) for v in s["pca"])
        self.ret_stats = tuple(s["ret_stats"])
        self.critics = []
        for sd in s["critics"]:
            n_in = sd["0.weight"].shape[1]
            net = _mlp(n_in, self.config.hidden_dim, self.config.activation).to(self.device)
            net.load_state_dict(sd)
            self.critics.append(net.eval())
        if self.config.critic == "gp" and len(self.returns) >= self.config.seed_episodes:
            self._fit()  # deterministic: the GP is refitted from the stored episodes
        self.rng.bit_generator.state = s["rng"]
        self.held = None if s["held"] is None else np.asarray(s["held"], np.float64)
        self._episode_ctx = None if s["episode_ctx"] is None else np.asarray(s["episode_ctx"], np.float64)
