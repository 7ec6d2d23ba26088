"""An episode-level residual learner: one offset per episode, chosen from the first frame, held through the episode.

Beyond the paper. DrQ-v2 learns a per-step offset from a reward that only arrives with the episode's last frames;
when what the base policy gets wrong is *where the object lies* (a grasp to shift by a few centimetres, the same
for the whole reach), that is a contextual bandit: context = the first frame, action = the offset, payoff = the
episode's OT return. This learner solves that bandit directly:

* **context**: the first frame's image features (the policy input's ``start`` block, else its ``image`` block at
  step 0), projected on their first ``context_dims`` principal components, refitted on the first frames of all
  training episodes so far (unsupervised; no object state is ever used). The projection is not whitened: the
  components keep their relative scale, so low-variance ones weigh little.
* **critic**: a bootstrapped ensemble of small MLPs ``Q(context, offset) -> episode return``, refitted from scratch
  on every episode so far after each episode (returns standardised).
* **acting**: in training, Thompson sampling: one ensemble member drawn per episode, its best offset among a fixed
  set of candidate offsets; the first ``seed_episodes`` offsets are uniform random. Evaluation takes the ensemble
  mean's best. The offset is in actor units ([-1, 1] per masked dim), multiplied by the task's offset scale and by
  the per-step mask multiplier (``--arm-offset-window reach`` confines it to the reach and grasp).

It plugs into :class:`tavi.learner.online.TaviTrainer` with the same interface as the DrQ-v2 agent
(``episode_start``, ``act``, ``end_episode``, ``state_dict``), and has no per-step updates.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from .._device import pick_device


@dataclass(frozen=True)
class HeldOffsetConfig:
    context_dims: int = 8  # principal components of the first frame's image features
    ensemble: int = 5  # critics in the bootstrapped ensemble
    hidden_dim: int = 64
    fit_steps: int = 300  # full-batch Adam steps per critic per refit
    lr: float = 3e-3
    weight_decay: float = 1e-3
    seed_episodes: int = 10  # uniform random offsets before the first fit
    candidates: int = 4096  # candidate offsets searched for the best (a fixed set, drawn once)

    def __post_init__(self):
        for f in ("context_dims", "ensemble", "hidden_dim", "fit_steps", "seed_episodes", "candidates"):
            if getattr(self, f) < 1:
                raise ValueError(f"held_offset.{f} must be >= 1, got {getattr(self, f)}")
        if self.lr <= 0 or self.weight_decay < 0:
            raise ValueError("held_offset.lr must be > 0 and held_offset.weight_decay >= 0")

    def to_dict(self) -> dict:
        return asdict(self)


def _mlp(n_in: int, hidden: int) -> nn.Module:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))


class HeldOffsetAgent:
    """The learner; actions in actor units, [-1, 1]^action_dim, zero on masked dims (like the DrQ-v2 agent's)."""

    per_step_updates = False

    def __init__(self, obs_dim: int, action_dim: int, config: HeldOffsetConfig = HeldOffsetConfig(),
                 mask: np.ndarray | None = None, context: slice | None = None, device: str | None = None,
                 seed: int = 0):
        self.config = c = config
        self.device = pick_device(device)
        self.obs_dim, self.action_dim = obs_dim, action_dim
        mask = np.ones(action_dim) if mask is None else np.asarray(mask, dtype=np.float64)
        if mask.shape != (action_dim,):
            raise ValueError(f"mask must have shape ({action_dim},), got {mask.shape}")
        self.dims = np.flatnonzero(mask)
        if len(self.dims) == 0:
            raise ValueError("the offset mask has no dims to learn")
        self.context = context if context is not None else slice(0, obs_dim)
        self.rng = np.random.default_rng(seed)
        self._set_seed(seed)
        self.contexts: list[np.ndarray] = []  # raw first-frame context vectors
        self.offsets: list[np.ndarray] = []  # chosen offsets (masked dims)
        self.returns: list[float] = []
        self.critics: list[nn.Module] = []
        self.pca: tuple[np.ndarray, np.ndarray, float] | None = None  # mean, components (k, D), scale
        self.ret_stats = (0.0, 1.0)
        self.held: np.ndarray | None = None  # offset (masked dims) of the running episode
        self._episode_ctx: np.ndarray | None = None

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
        x = np.stack(self.contexts).astype(np.float64)
        mean = x.mean(0)
        _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
        k = min(self.config.context_dims, len(x) - 1, vt.shape[0])
        scale = max(float(s[0]) / np.sqrt(len(x)), 1e-8)  # one scale for all components: not whitened
        self.pca = (mean, vt[:k], scale)

    # ----------------------------------------------------------------------------------------------- critics
    def _fit(self) -> None:
        c = self.config
        self._fit_pca()
        ctx = np.stack([self._project(r) for r in self.contexts])
        x = torch.as_tensor(np.concatenate([ctx, np.stack(self.offsets)], 1), dtype=torch.float32,
                            device=self.device)
        ret = np.asarray(self.returns, np.float64)
        self.ret_stats = (float(ret.mean()), float(max(ret.std(), 1e-6)))
        y = torch.as_tensor((ret - self.ret_stats[0]) / self.ret_stats[1], dtype=torch.float32,
                            device=self.device)[:, None]
        gen = torch.Generator().manual_seed(self.seed * 100_003 + len(self.returns))
        self.critics = []
        for _ in range(c.ensemble):
            idx = torch.as_tensor(self.rng.integers(0, len(x), len(x)), device=self.device)  # bootstrap sample
            net = _mlp(x.shape[1], c.hidden_dim)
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

    @torch.no_grad()
    def values(self, context: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """(ensemble, N) predicted episode returns of ``offsets`` (N, n_dims) for one raw context vector."""
        if not self.critics:
            raise ValueError("the critics are not fitted yet")
        z = np.repeat(self._project(context)[None], len(offsets), 0)
        x = torch.as_tensor(np.concatenate([z, np.asarray(offsets, np.float32)], 1), device=self.device)
        q = torch.stack([net(x)[:, 0] for net in self.critics]).cpu().numpy()
        return q * self.ret_stats[1] + self.ret_stats[0]

    def _choose(self, context: np.ndarray, eval_mode: bool) -> np.ndarray:
        if not self.critics:  # before the first fit: the base policy in evaluation, random offsets in training
            if eval_mode:
                return np.zeros(len(self.dims))
            return self.rng.uniform(-1, 1, len(self.dims))
        q = self.values(context, self.candidates)
        v = q.mean(0) if eval_mode else q[self.rng.integers(len(q))]
        return self.candidates[int(np.argmax(v))].astype(np.float64)

    # ------------------------------------------------------------------------------------------------ acting
    def episode_start(self) -> None:
        self.held, self._episode_ctx = None, None

    def act(self, obs: np.ndarray, step: int, eval_mode: bool = False, scale: np.ndarray | None = None) -> np.ndarray:
        """The episode's held offset (chosen at its first step from ``obs``), times the mask multiplier ``scale``."""
        if self.held is None:
            self._episode_ctx = np.asarray(obs, np.float64)[self.context].copy()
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
            "returns": list(self.returns), "critics": [n.state_dict() for n in self.critics],
            "pca": None if self.pca is None else [self.pca[0].tolist(), self.pca[1].tolist(), self.pca[2]],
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
        self.pca = None if s["pca"] is None else (np.asarray(s["pca"][0]), np.asarray(s["pca"][1]), float(s["pca"][2]))
        self.ret_stats = tuple(s["ret_stats"])
        self.critics = []
        for sd in s["critics"]:
            n_in = sd["0.weight"].shape[1]
            net = _mlp(n_in, self.config.hidden_dim).to(self.device)
            net.load_state_dict(sd)
            self.critics.append(net.eval())
        self.rng.bit_generator.state = s["rng"]
        self.held = None if s["held"] is None else np.asarray(s["held"], np.float64)
        self._episode_ctx = None if s["episode_ctx"] is None else np.asarray(s["episode_ctx"], np.float64)
