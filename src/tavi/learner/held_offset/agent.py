"""An episode-level residual learner: one offset per episode, chosen from the first frame, held through the episode.

Beyond the paper. DrQ-v2 learns a per-step offset from a reward that only arrives with the episode's last frames;
when what the base policy gets wrong is *where the object lies* (a grasp to shift by a few centimetres, the same
for the whole reach), that is a contextual bandit: context = the first frame, action = the offset, payoff = the
episode's OT return. This learner solves that bandit directly:

* **context** (``context``), from the first frame only, never from object state:
  ``"image_change"``: where the first frame differs from the demonstration's first frame — the centroid
  (and, with ``change_moments`` > 2, the mass and second moments) of the pixels that changed (the robot starts at
  the same home pose, so what changed is the object: its old and new place), standardised with the statistics of
  the training episodes so far (no camera calibration needed);
  ``"table_change"`` (default): the centroid of that change seen through the calibrated camera (the env's
  ``camera``) — back-projected onto the horizontal plane at the task's ``object_height`` — times 2 (the change
  covers the object's old and new place, and its centroid lies half-way between them), in units of the arm
  offset: where the object lies on the table, plus a constant (its place in the demonstration). A shift of the
  object asks for the same shift of the wrist, so the shift map below starts at, and is pulled towards, the
  identity (x to dim 16, y to dim 17) instead of the best episodes' fit; with ``kernel="relative"`` it is fixed there.
* **critic** ``Q(context, offset) -> episode return``, refitted on every episode so far after each episode (returns
  standardised): a Gaussian process (:mod:`.gp`) whose kernel ``kernel="relative"`` (the default with the
  table_change context) is an RBF on the offset relative to the object's estimated shift — the same landscape for
  every placement, which pools all episodes into one low-dimensional fit — and ``kernel="shift"`` (the default with
  image_change) an RBF on the context and on *the offset minus a learned linear function of the context*, the map
  pulled towards a least-squares fit of the best quarter of the episodes' offsets on their contexts
  (``shift_prior``).
* **acting**: the first ``seed_episodes`` offsets are uniform random (over the box, or, with ``relative_box``
  (table_change; 0.75 by default; ``prior_box``, 0.1, around a wrist prior fitted on the run's other
  demonstrations, :func:`fit_wrist_prior`), within that half-width around the object's estimated shift); then, in
  training, the best of a fixed set of candidate offsets (with ``relative_box``, those within it) by the GP's
  upper confidence bound. Evaluation takes
  the best posterior mean. The offset is in actor units
  ([-1, 1] per masked dim), multiplied by the task's offset scale and by the per-step mask multiplier
  (``--arm-offset-window reach`` confines it to the reach and grasp).

The context is computed by the agent from the episode's first observation (:class:`TableChangeContext`,
:class:`ImageChangeContext`); the agent has no per-step updates.
"""

from __future__ import annotations

import copy

import numpy as np
import torch

from ..agent import EpisodeStart
from .config import MIN_PRIOR_DEMOS, HeldOffsetConfig
from .gp import GP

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


class ImageChangeContext:
    """Raw ``image_change`` context of a first observation: the first ``moments`` of
    :func:`image_change_moments` against the demonstration's first image."""

    def __init__(self, demo_first_image: np.ndarray, threshold: float = 30.0, moments: int = 2):
        self.reference = np.asarray(demo_first_image, np.uint8)
        self.threshold, self.moments = threshold, moments

    def __call__(self, obs: dict) -> np.ndarray:
        return image_change_moments(obs["image"], self.reference, self.threshold)[:self.moments]

    def to_dict(self) -> dict:
        return {"kind": "image_change", "demo_first_image": self.reference, "threshold": self.threshold,
                "moments": self.moments}


class TableChangeContext:
    """Raw ``table_change`` context (2,) of a first observation: the centroid of the change against a reference
    image (the demonstration's first image, or the scene without the object, :func:`background_image`),
    back-projected through the calibrated camera onto the plane at ``object_height`` (m), times 2, in units of the
    arm offset (``arm_offset_scale`` m per actor unit). NaN when nothing changed.

    Args:
        camera: the env camera's calibration (a ``tavi.envs.scene.CameraConfig`` or its dict).
    """

    def __init__(self, demo_first_image: np.ndarray, camera, object_height: float, arm_offset_scale: float,
                 threshold: float = 30.0):
        from ...envs.scene import CameraConfig

        if camera is None:
            raise ValueError("the held_offset learner's table_change context needs the env camera's calibration")
        self.camera = camera if isinstance(camera, CameraConfig) else CameraConfig(**{
            k: tuple(v) if isinstance(v, list) else v for k, v in dict(camera).items()})
        self.reference = np.asarray(demo_first_image, np.uint8)
        self.object_height, self.arm_offset_scale, self.threshold = float(object_height), float(arm_offset_scale), \
            threshold

    def __call__(self, obs: dict) -> np.ndarray:
        m = image_change_moments(obs["image"], self.reference, self.threshold)
        if m[2] <= 0:  # nothing changed
            return np.full(2, np.nan)
        xy = self.camera.backproject(m[0], m[1], self.object_height)
        return 2.0 * np.asarray(xy, np.float64) / self.arm_offset_scale

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return {"kind": "table_change", "demo_first_image": self.reference, "camera": asdict(self.camera),
                "object_height": self.object_height, "arm_offset_scale": self.arm_offset_scale,
                "threshold": self.threshold}


def background_image(images) -> np.ndarray:
    """(H, W, 3) uint8 per-pixel median of first images (N, H, W, 3) whose object lies in a different place in each:
    the scene without the object wherever fewer than half of them cover a pixel."""
    ims = np.asarray(images)
    if ims.ndim != 4 or len(ims) < 2:
        raise ValueError(f"background_image needs (N >= 2, H, W, C) images, got shape {ims.shape}")
    return np.median(ims, axis=0).round().astype(np.uint8)


def _prior_rows(context, first_images, wrist_offsets) -> tuple[np.ndarray, np.ndarray]:
    """(x (n, 3) = [ctx_x, ctx_y, 1], y (n, 2)) of the demonstrations with a finite context and wrist offset."""
    ctx = np.array([context({"image": im}) for im in first_images], np.float64).reshape(-1, 2)
    y = np.asarray(wrist_offsets, np.float64).reshape(-1, 2)
    ok = np.all(np.isfinite(ctx), 1) & np.all(np.isfinite(y), 1)
    return np.c_[ctx[ok], np.ones(int(ok.sum()))], y[ok]


def _affine_fit(x: np.ndarray, y: np.ndarray, min_demos: int) -> np.ndarray | None:
    if len(y) < min_demos or np.linalg.matrix_rank(x) < 3:
        return None
    return np.linalg.lstsq(x, y, rcond=None)[0]


def fit_wrist_prior(context, first_images, wrist_offsets, min_demos: int = MIN_PRIOR_DEMOS) -> np.ndarray | None:
    """(3, 2) least-squares affine map ``[ctx_x, ctx_y, 1] @ coef`` from the raw ``table_change`` contexts of
    demonstrations' first images (N, H, W, 3) to their wrist offsets (N, 2; actor units, from the expert
    demonstration's, at first touch), or None when fewer than ``min_demos`` have a context (their object moved) or
    the contexts do not span two dimensions."""
    return _affine_fit(*_prior_rows(context, first_images, wrist_offsets), min_demos)


def wrist_prior_loo_error(context, first_images, wrist_offsets) -> float:
    """Leave-one-out RMS error (actor units) of :func:`fit_wrist_prior`'s map on the demonstrations: each one's
    wrist offset predicted by the map fitted on the others; inf where a fit is impossible (too few demonstrations
    with a context, or contexts on a line)."""
    x, y = _prior_rows(context, first_images, wrist_offsets)
    errors = []
    for i in range(len(y)):
        keep = np.arange(len(y)) != i
        coef = _affine_fit(x[keep], y[keep], MIN_PRIOR_DEMOS)
        if coef is None:
            return float("inf")
        errors.append(x[i] @ coef - y[i])
    return float(np.sqrt(np.mean(np.sum(np.square(errors), 1)))) if errors else float("inf")


def context_from_dict(d: dict | None):
    if d is None:
        return None
    d = dict(d)
    kind = d.pop("kind")
    return {"image_change": ImageChangeContext, "table_change": TableChangeContext}[kind](**d)


class HeldOffsetAgent:
    """The learner; actions in actor units, [-1, 1]^action_dim, zero off its mask (like the DrQ-v2 agent's).

    Args:
        obs_dim: policy input length (unused: the offset depends on the first observation's context only).
        mask: (action_dim,) 0/1 dims it moves.
        context: callable first-observation dict -> raw context (:class:`TableChangeContext`,
            :class:`ImageChangeContext`); None: :meth:`set_context` is called by hand before each episode's act.
    """

    def __init__(self, obs_dim: int, action_dim: int, config: HeldOffsetConfig = HeldOffsetConfig(),
                 mask: np.ndarray | None = None, device: str | None = None, seed: int = 0, context=None,
                 wrist_prior: np.ndarray | None = None):
        self.config = config
        self.wrist_prior = None if wrist_prior is None else np.asarray(wrist_prior, np.float64)
        if self.wrist_prior is not None and self.wrist_prior.shape != (3, 2):
            raise ValueError(f"wrist_prior must be (3, 2) affine coefficients, got {self.wrist_prior.shape}")
        self.obs_dim, self.action_dim = obs_dim, action_dim
        mask = np.ones(action_dim) if mask is None else np.asarray(mask, dtype=np.float64)
        if mask.shape != (action_dim,):
            raise ValueError(f"mask must have shape ({action_dim},), got {mask.shape}")
        self.mask = mask
        self.dims = np.flatnonzero(mask)
        if len(self.dims) == 0:
            raise ValueError("the offset mask has no dims to learn")
        if config.context == "table_change" and not set(ARM_XY_DIMS) & set(self.dims.tolist()):
            raise ValueError("the held_offset learner's table_change context moves the wrist's x and y (dims 16 and "
                             "17); the offset mask has neither")
        self.context = context
        self.rng = np.random.default_rng(seed)
        self._set_seed(seed)
        self.contexts: list[np.ndarray] = []  # raw first-frame context vectors
        self.offsets: list[np.ndarray] = []  # chosen offsets (masked dims)
        self.returns: list[float] = []
        self.gp: GP | None = None
        self.ctx_stats: tuple[np.ndarray, np.ndarray] | None = None  # mean, std of the raw contexts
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
        mean, std = self.ctx_stats
        return ((np.asarray(raw, np.float64) - mean) / std).astype(np.float32)

    def _fit_stats(self) -> None:
        x = np.stack(self.contexts).astype(np.float64)
        std = x.std(0)
        self.ctx_stats = (x.mean(0), np.maximum(std, 1e-3 * max(float(std.max()), 1e-12)))

    # ----------------------------------------------------------------------------------------------- critic
    def _fit(self) -> None:
        c = self.config
        self._fit_stats()
        ctx = np.stack([self._project(r) for r in self.contexts])
        xn = np.concatenate([ctx, np.stack(self.offsets)], 1).astype(np.float32)
        ret = np.asarray(self.returns, np.float64)
        self.ret_stats = (float(ret.mean()), float(max(ret.std(), 1e-6)))
        yn = ((ret - self.ret_stats[0]) / self.ret_stats[1]).astype(np.float32)
        if c.context == "table_change":  # the object's shift is the wrist's (or the demonstrations' map of it)
            prior = self._identity_map() if self.wrist_prior is None else self._prior_map()
            inits = [prior]
        else:  # from no shift, and from the offsets of the best episodes regressed on context
            prior = self._elite_map(ctx, 0.25)
            inits = [None, prior, self._elite_map(ctx, 0.1)]
        self.gp = GP(xn, yn, kernel=c.gp_kernel, n_ctx=ctx.shape[1], inits=inits,
                     min_offset_ls=c.min_offset_length_scale, prior_mean=prior, prior_weight=c.shift_prior,
                     fit_idx=self._fit_rows())

    def _fit_rows(self) -> np.ndarray | None:
        """The episodes the GP's hyperparameters are fitted on: all of them up to ``fit_episodes``; beyond, the
        newest half of that many and a random draw (seeded by the run's seed and the episode count, so a resumed
        run refits the same) of the older ones."""
        n, m = len(self.returns), self.config.fit_episodes
        if n <= m:
            return None
        recent = np.arange(n - m // 2, n)
        rng = np.random.default_rng((self.seed, n))
        older = rng.choice(n - m // 2, m - len(recent), replace=False)
        return np.sort(np.concatenate([older, recent]))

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

    def _prior_map(self) -> np.ndarray:
        """The slope of the demonstrations' wrist prior in projected context units (n_dims, 2)."""
        return self._xy_map() @ self.wrist_prior[:2].T * self.ctx_stats[1][None, :]

    def _identity_map(self) -> np.ndarray:
        """The shift map of a ``table_change`` context (in the offset's units) in projected context units."""
        std = self.ctx_stats[1]
        if len(std) != len(ARM_XY_DIMS):
            raise ValueError(f"a table_change context has {len(ARM_XY_DIMS)} entries, got {len(std)}")
        return self._xy_map() * std[None, :]

    @torch.no_grad()
    def values(self, context: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted episode return (mean, std), each (N,), of ``offsets`` (N, n_dims) for one raw context."""
        if self.gp is None:
            raise ValueError("the critic is not fitted yet")
        z = np.repeat(self._project(context)[None], len(offsets), 0)
        mean, std = self.gp.predict(np.concatenate([z, np.asarray(offsets, np.float32)], 1))
        return mean * self.ret_stats[1] + self.ret_stats[0], std * self.ret_stats[1]

    def _relative(self) -> bool:
        return self._box > 0 and self.config.context == "table_change"

    @property
    def _box(self) -> float:
        """The half-width of the relative box: ``prior_box`` around a demonstrations' wrist prior, else
        ``relative_box``."""
        return self.config.prior_box if self.wrist_prior is not None else self.config.relative_box

    def _choose(self, context: np.ndarray, eval_mode: bool) -> np.ndarray:
        if self.gp is None:  # before the first fit: the base policy in evaluation, random offsets in training
            if eval_mode:
                return np.zeros(len(self.dims))
            u = self.rng.uniform(-1, 1, len(self.dims))
            if self._relative():
                return np.clip(u * self._box + self._estimated_shift(context), -1.0, 1.0)
            return u
        cand = self.candidates
        if self._relative():
            near = np.all(np.abs(cand - self._estimated_shift(context)) <= self._box, 1)
            if near.any():  # else (a shift beyond the box's reach) the whole box
                cand = cand[near]
        along = np.zeros(len(self.dims))
        if self.config.extrapolate and self.gp.kernel == "shift":
            context, along = self._nearest_seen(context)
        mean, std = self.values(context, cand)
        v = mean if eval_mode else mean + self.config.ucb_beta * std
        return np.clip(cand[int(np.argmax(v))].astype(np.float64) + along, -1.0, 1.0)

    def _nearest_seen(self, context: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(raw context clipped per entry to the range of the episodes' contexts so far, (n_dims,) the fitted
        shift map applied to what the clipping took off, in offset units)."""
        raw = np.asarray(context, np.float64)
        seen = np.stack(self.contexts).astype(np.float64)
        clipped = np.clip(raw, seen.min(0), seen.max(0))
        dz = self._project(raw).astype(np.float64) - self._project(clipped).astype(np.float64)
        return clipped, self.gp.w.numpy() @ dz

    def _estimated_shift(self, context: np.ndarray) -> np.ndarray:
        """(n_dims,) the object's estimated shift from a raw ``table_change`` context, in offset units: the context
        less the mean context so far (the contexts' constant is twice the demonstration's object place, and the
        placements centre on it), on the wrist's x and y dims; with a wrist prior, its affine map of the context."""
        if self.wrist_prior is not None:
            return self._xy_map() @ (np.r_[np.asarray(context, np.float64), 1.0] @ self.wrist_prior)
        shift = np.asarray(context, np.float64) - np.stack(self.contexts + [np.asarray(context)]).mean(0)
        return self._xy_map() @ shift

    # ------------------------------------------------------------------------------------------------ acting
    def episode_start(self, start: EpisodeStart | None = None, train: bool = True) -> None:
        """Forget the last episode's offset; with a context function, compute this episode's context from its
        first observation."""
        self.held, self._episode_ctx = None, None
        if start is not None and self.context is not None:
            self.set_context(self.context(start.obs))

    def set_context(self, context: np.ndarray) -> None:
        """The running episode's raw context. Non-finite entries (nothing changed in the image: the object lies
        where it lay in the demonstration) take the mean of the training episodes' contexts so far (0 before
        any)."""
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
                raise ValueError("the episode's context is not set: episode_start needs the first observation (or "
                                 "call set_context) before act")
            self.held = self._choose(self._episode_ctx, eval_mode)
        out = np.zeros(self.action_dim)
        out[self.dims] = self.held
        return out * (1.0 if scale is None else np.asarray(scale, dtype=np.float64))

    def observe(self, vec, executed, next_vec, scale, next_scale) -> None:
        """Nothing per step: the payoff is the episode's return."""

    def update(self, step: int) -> dict[str, float]:
        return {}

    def end_episode(self, rewards) -> dict[str, float]:
        """Record the finished training episode's (context, offset, return = sum of ``rewards``) and refit."""
        if self.held is None:
            raise ValueError("end_episode called before the episode's first act")
        self.contexts.append(self._episode_ctx)
        self.offsets.append(self.held.astype(np.float32))
        self.returns.append(float(np.sum(rewards)))
        if len(self.returns) >= self.config.seed_episodes:
            self._fit()
        return {"offset_norm": float(np.linalg.norm(self.held))}

    # ------------------------------------------------------------------------------------------------- state
    def state_dict(self) -> dict:
        return copy.deepcopy({
            "contexts": [c.tolist() for c in self.contexts], "offsets": [o.tolist() for o in self.offsets],
            "returns": list(self.returns), "rng": self.rng.bit_generator.state,
            "held": None if self.held is None else self.held.tolist(),
            "episode_ctx": None if self._episode_ctx is None else self._episode_ctx.tolist(),
            "seed": self.seed, "config": self.config.to_dict(),
        })

    def load_state_dict(self, s: dict) -> None:
        self._set_seed(int(s["seed"]))
        self.contexts = [np.asarray(c, np.float64) for c in s["contexts"]]
        self.offsets = [np.asarray(o, np.float32) for o in s["offsets"]]
        self.returns = [float(r) for r in s["returns"]]
        self.gp, self.ctx_stats, self.ret_stats = None, None, (0.0, 1.0)
        if len(self.returns) >= self.config.seed_episodes:
            self._fit()  # deterministic: the GP is refitted from the stored episodes
        self.rng.bit_generator.state = s["rng"]
        self.held = None if s["held"] is None else np.asarray(s["held"], np.float64)
        self._episode_ctx = None if s["episode_ctx"] is None else np.asarray(s["episode_ctx"], np.float64)

    def policy_state(self) -> dict:
        """What acting needs: the fitted GP posterior, the context and return statistics, the training contexts
        (the object's estimated shift is relative to their mean), the mask, the candidates' seed, the context
        function's calibration."""
        return copy.deepcopy({
            "obs_dim": self.obs_dim, "action_dim": self.action_dim, "config": self.config.to_dict(),
            "mask": self.mask.tolist(), "seed": self.seed, "contexts": [c.tolist() for c in self.contexts],
            "gp": None if self.gp is None else self.gp.state_dict(),
            "ctx_stats": None if self.ctx_stats is None else [v.tolist() for v in self.ctx_stats],
            "ret_stats": list(self.ret_stats),
            "wrist_prior": None if self.wrist_prior is None else self.wrist_prior.tolist(),
            "context": None if self.context is None else self.context.to_dict()})

    @classmethod
    def from_policy_state(cls, s: dict, device: str | None = None) -> "HeldOffsetAgent":
        agent = cls(int(s["obs_dim"]), int(s["action_dim"]), HeldOffsetConfig(**s["config"]),
                    mask=np.asarray(s["mask"]), seed=int(s["seed"]), context=context_from_dict(s["context"]),
                    wrist_prior=s.get("wrist_prior"))
        agent.contexts = [np.asarray(c, np.float64) for c in s["contexts"]]
        agent.gp = None if s["gp"] is None else GP.from_state(s["gp"])
        agent.ctx_stats = None if s["ctx_stats"] is None else tuple(np.asarray(v, np.float64) for v in s["ctx_stats"])
        agent.ret_stats = tuple(s["ret_stats"])
        return agent
