"""DrQ-v2's learner (DDPG with clipped double Q, n-step returns, scheduled exploration noise) on feature inputs.

TAVI keeps its encoders frozen, so the learner works on cached feature vectors: no image augmentation and no
encoder in the update (the paper's random-resized-crop augmentation is applied, if at all, when features are
computed; see the train loop). The residual's offset mask is applied *inside* the actor, so the actions that the
critic learns on, and that the actor's loss differentiates through, are the executed ones.

Defaults are the paper's hyperparameters (Appendix): Adam 1e-4, exploration std 0.1 (clip 0.3), τ 0.01, actor
updated every 4 env steps, critic every 2, target every 4, batch 256, buffer 150 000, n-step 3, discount 0.99.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from .._device import pick_device


@dataclass(frozen=True)
class DrQv2Config:
    lr: float = 1e-4
    hidden_dim: int = 256
    feature_dim: int = 64
    batch_size: int = 256
    buffer_size: int = 150_000
    nstep: int = 3
    discount: float = 0.99
    tau: float = 0.01
    critic_every: int = 2
    actor_every: int = 4
    target_every: int = 4
    std_start: float = 0.1
    std_end: float = 0.1
    std_steps: int = 1
    std_clip: float = 0.3
    seed_steps: int = 1000  # no updates before this many env steps
    ou_steps: int = 1000  # OU noise replaces the actor's output for the first exploration steps
    ou_sigma: float = 0.8
    ou_theta: float = 0.15
    ou_dt: float = 0.01
    # Steps an exploration-noise sample is held before a fresh one is drawn. 1 (DrQ-v2): fresh noise every step.
    # Longer holds explore temporally consistent offsets (a shifted grasp), which i.i.d. noise averages away.
    noise_hold: int = 1
    # Critic target max(n-step TD target, Monte-Carlo return of the stored episode), as in MCAC (Wilcox et al.
    # 2022): the behaviour policy's return is a lower bound of the optimal value, and it carries a reward that
    # only comes at the end of the episode back to its first steps at once. Needs terminated episodes.
    mc_target: bool = False
    # Residual-policy-learning practice (Silver et al. 2018): the actor's last layer starts at zero, so the first
    # policy *is* the base policy, and the actor is not updated before ``actor_burnin_steps`` env steps, so that it
    # only follows a critic that has seen some data.
    actor_zero_init: bool = False
    actor_burnin_steps: int = 0
    # Weight of a penalty on the actor's mean offset (actor units, squared, mean over the masked dims), against a
    # Q term normalised by its mean magnitude as in TD3+BC: the residual stays near the base policy unless the
    # critic's gain outweighs it. 0 (DrQ-v2): no penalty.
    residual_penalty: float = 0.0
    # Weight of a self-imitation term (Oh et al. 2018, SIL) in the actor's loss: the actor's mean is pulled towards
    # stored actions whose episode's Monte-Carlo return beat the critic's value of the actor's own action,
    # weighted by that margin (normalised like the Q term). It makes the few, rare successes of the first episodes
    # teach the actor directly instead of only through the critic's gradient. Needs ``mc_target``'s stored
    # returns (finite-horizon episodes). 0 (DrQ-v2): off.
    self_imitation: float = 0.0

    def __post_init__(self):
        if self.noise_hold < 1:
            raise ValueError(f"noise_hold must be >= 1 step, got {self.noise_hold}")
        if self.self_imitation < 0 or self.residual_penalty < 0:
            raise ValueError("self_imitation and residual_penalty must be >= 0")

    def std(self, step: int) -> float:
        """Linear schedule from ``std_start`` to ``std_end`` over ``std_steps`` env steps."""
        w = min(max(step / max(self.std_steps, 1), 0.0), 1.0)
        return self.std_start + w * (self.std_end - self.std_start)

    def to_dict(self) -> dict:
        return asdict(self)


def _init(m: nn.Module) -> None:
    if isinstance(m, nn.Linear):
        nn.init.orthogonal_(m.weight.data)
        m.bias.data.fill_(0.0)


class Actor(nn.Module):
    """obs -> trunk (Linear, LayerNorm, tanh) -> MLP -> tanh mean, times the offset mask."""

    def __init__(self, obs_dim: int, action_dim: int, feature_dim: int, hidden_dim: int, mask: torch.Tensor):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(obs_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())
        self.policy = nn.Sequential(
            nn.Linear(feature_dim, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, hidden_dim), nn.ReLU(),
            nn.Linear(hidden_dim, action_dim))
        self.register_buffer("mask", mask)
        self.apply(_init)

    def _mask(self, scale: torch.Tensor | None) -> torch.Tensor:
        """The offset mask, times ``scale`` (B, action_dim) per sample where given (time-varying masks)."""
        return self.mask if scale is None else self.mask * scale

    def forward(self, obs: torch.Tensor, scale: torch.Tensor | None = None) -> torch.Tensor:
        """Mean action, masked (see :meth:`_mask`)."""
        return torch.tanh(self.policy(self.trunk(obs))) * self._mask(scale)

    def sample(self, obs: torch.Tensor, std: float, clip: float | None,
               scale: torch.Tensor | None = None) -> torch.Tensor:
        """Truncated-normal sample around the mean, masked; gradients flow through the mean."""
        mu = self(obs)
        eps = torch.randn_like(mu) * std
        if clip is not None:
            eps = eps.clamp(-clip, clip)
        x = mu + eps
        x = x - x.detach() + x.detach().clamp(-1.0, 1.0)  # straight-through clamp, as in DrQ-v2
        return x * self._mask(scale)


class Critic(nn.Module):
    """Twin Q heads on a shared trunk (Linear, LayerNorm, tanh) of the observation."""

    def __init__(self, obs_dim: int, action_dim: int, feature_dim: int, hidden_dim: int):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(obs_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())

        def q() -> nn.Module:
            return nn.Sequential(nn.Linear(feature_dim + action_dim, hidden_dim), nn.ReLU(),
                                 nn.Linear(hidden_dim, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, 1))

        self.q1, self.q2 = q(), q()
        self.apply(_init)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = torch.cat([self.trunk(obs), action], dim=-1)
        return self.q1(h), self.q2(h)


class OUNoise:
    """Ornstein-Uhlenbeck noise x += θ(μ - x)dt + σ√dt N(0, 1), μ = 0; restarted every episode."""

    def __init__(self, dim: int, sigma: float, theta: float, dt: float, rng: np.random.Generator):
        self.dim, self.sigma, self.theta, self.dt, self.rng = dim, sigma, theta, dt, rng
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(self.dim)

    def __call__(self) -> np.ndarray:
        self.x = self.x - self.theta * self.x * self.dt + self.sigma * math.sqrt(self.dt) * self.rng.normal(
            size=self.dim)
        return self.x.copy()


class DrQv2Agent:
    """The learner. Actions are in actor units, [-1, 1]^action_dim, zero on masked dims."""

    per_step_updates = True

    def __init__(self, obs_dim: int, action_dim: int, config: DrQv2Config = DrQv2Config(),
                 mask: np.ndarray | None = None, device: str | None = None, seed: int = 0):
        self.config = config
        self.device = pick_device(device)
        self.obs_dim, self.action_dim = obs_dim, action_dim
        torch.manual_seed(seed)
        m = torch.ones(action_dim) if mask is None else torch.as_tensor(np.asarray(mask, np.float32))
        if m.shape != (action_dim,):
            raise ValueError(f"mask must have shape ({action_dim},), got {tuple(m.shape)}")
        c = config
        self.actor = Actor(obs_dim, action_dim, c.feature_dim, c.hidden_dim, m).to(self.device)
        if c.actor_zero_init:
            last = self.actor.policy[-1]
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)
        self.critic = Critic(obs_dim, action_dim, c.feature_dim, c.hidden_dim).to(self.device)
        self.critic_target = copy.deepcopy(self.critic)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=c.lr)
        self.rng = np.random.default_rng(seed)
        self.ou = OUNoise(action_dim, c.ou_sigma, c.ou_theta, c.ou_dt, self.rng)
        self.mask_np = m.numpy().astype(np.float64)
        self.held_noise, self.held_age = np.zeros(action_dim), 0

    # ------------------------------------------------------------------------------------------------- acting
    def _tensor(self, x) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x, dtype=np.float32), device=self.device)

    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool = False, scale: np.ndarray | None = None) -> np.ndarray:
        """Action for one observation; ``step`` is the global env step (noise schedule, OU phase); ``scale``
        (action_dim,) multiplies the mask at this step."""
        s = np.ones(self.action_dim) if scale is None else np.asarray(scale, dtype=np.float64)
        return self._act(obs, step, eval_mode) * s

    def _act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        o = self._tensor(obs)[None]
        if eval_mode:
            return self.actor(o)[0].cpu().numpy().astype(np.float64)
        if step < self.config.ou_steps:  # early exploration: OU noise replaces the actor (as in the reference)
            return np.clip(self.ou(), -1.0, 1.0) * self.mask_np
        if self.config.noise_hold == 1:
            return self.actor.sample(o, self.config.std(step), None)[0].cpu().numpy().astype(np.float64)
        if self.held_age % self.config.noise_hold == 0:
            self.held_noise = self.rng.normal(size=self.action_dim) * self.config.std(step)
        self.held_age += 1
        mu = self.actor(o)[0].cpu().numpy().astype(np.float64)
        return np.clip(mu + self.held_noise, -1.0, 1.0) * self.mask_np

    def episode_start(self) -> None:
        self.ou.reset()
        self.held_age = 0

    def end_episode(self, episode_return: float) -> dict[str, float]:
        """Nothing to do: DrQ-v2 learns from the replay buffer at every step."""
        return {}

    # ------------------------------------------------------------------------------------------------ updates
    def update(self, batch: dict[str, np.ndarray], step: int) -> dict[str, float]:
        """One learner step at env step ``step``: critic every ``critic_every``, actor every ``actor_every``,
        soft target update every ``target_every`` steps."""
        c, metrics = self.config, {}
        if step % c.critic_every and step % c.actor_every and step % c.target_every:
            return metrics
        b = {k: self._tensor(v) for k, v in batch.items()}
        if step % c.critic_every == 0:
            metrics.update(self.update_critic(b, step))
        if step % c.actor_every == 0 and step >= c.actor_burnin_steps:
            metrics.update(self.update_actor(b, step))
        if step % c.target_every == 0:
            self.soft_update_target()
        return metrics

    def critic_target_value(self, b: dict[str, torch.Tensor], step: int) -> torch.Tensor:
        """``r_n + γ^n min(Q1', Q2')(s', a')`` with a' from the actor with clipped noise."""
        with torch.no_grad():
            a_next = self.actor.sample(b["next_obs"], self.config.std(step), self.config.std_clip,
                                       b.get("next_act_scale"))
            q1, q2 = self.critic_target(b["next_obs"], a_next)
            target = b["reward"][:, None] + b["discount"][:, None] * torch.min(q1, q2)
            if self.config.mc_target:
                target = torch.maximum(target, b["mc_return"][:, None])
            return target

    def update_critic(self, b: dict[str, torch.Tensor], step: int) -> dict[str, float]:
        target = self.critic_target_value(b, step)
        q1, q2 = self.critic(b["obs"], b["action"])
        loss = ((q1 - target) ** 2).mean() + ((q2 - target) ** 2).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        return {"critic_loss": loss.item(), "q": q1.mean().item()}

    def update_actor(self, b: dict[str, torch.Tensor], step: int) -> dict[str, float]:
        c = self.config
        a = self.actor.sample(b["obs"], c.std(step), c.std_clip, b.get("act_scale"))
        q = torch.min(*self.critic(b["obs"], a))
        metrics = {}
        if c.residual_penalty > 0 or c.self_imitation > 0:
            q_scale = q.abs().mean().detach().clamp(min=1e-6)
            n_dims = self.actor.mask.sum().clamp(min=1.0)
            mu = self.actor(b["obs"], b.get("act_scale"))
            loss = -q.mean() / q_scale
            if c.residual_penalty > 0:
                loss = loss + c.residual_penalty * (mu ** 2).sum(-1).mean() / n_dims
            if c.self_imitation > 0:
                with torch.no_grad():
                    value = torch.min(*self.critic(b["obs"], mu))[:, 0]
                    # -inf returns (truncated episodes) give a zero weight
                    weight = torch.nan_to_num((b["mc_return"] - value).clamp(min=0.0), posinf=0.0) / q_scale
                sil = (weight * ((mu - b["action"]) ** 2).sum(-1)).mean() / n_dims
                loss = loss + c.self_imitation * sil
                metrics = {"sil_loss": sil.item(), "sil_fraction": (weight > 0).float().mean().item()}
        else:
            loss = -q.mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return {"actor_loss": loss.item(), **metrics}

    @torch.no_grad()
    def soft_update_target(self) -> None:
        tau = self.config.tau
        for p, tp in zip(self.critic.parameters(), self.critic_target.parameters()):
            tp.data.lerp_(p.data, tau)

    # ----------------------------------------------------------------------------------------------- state
    def state_dict(self) -> dict:
        """A snapshot (deep copy) of everything needed to resume: networks, optimisers, RNG states."""
        return copy.deepcopy({
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(), "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(), "rng": self.rng.bit_generator.state,
            "ou": self.ou.x.copy(), "held_noise": self.held_noise.copy(), "held_age": self.held_age,
            "torch_rng": torch.get_rng_state(), "config": self.config.to_dict(),
        })

    def load_state_dict(self, s: dict) -> None:
        self.actor.load_state_dict(s["actor"])
        self.critic.load_state_dict(s["critic"])
        self.critic_target.load_state_dict(s["critic_target"])
        self.actor_opt.load_state_dict(s["actor_opt"])
        self.critic_opt.load_state_dict(s["critic_opt"])
        self.rng.bit_generator.state = s["rng"]
        self.ou.x = np.asarray(s["ou"]).copy()
        self.held_noise = np.asarray(s.get("held_noise", np.zeros(self.action_dim))).copy()
        self.held_age = int(s.get("held_age", 0))
        torch.set_rng_state(s["torch_rng"])
