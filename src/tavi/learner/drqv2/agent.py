"""DrQ-v2's learner (DDPG with clipped double Q, n-step returns, scheduled exploration noise) on feature vectors.

TAVI keeps its encoders frozen, so the learner works on cached feature vectors: no image augmentation and no
encoder in the update. The residual's offset mask is applied *inside* the actor, so the actions that the critic
learns on, and that the actor's loss differentiates through, are the executed ones. The agent owns its replay
buffer (:mod:`.replay`), filled one episode at a time when the episode's OT rewards are known.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import torch
from torch import nn

from ..._device import pick_device
from ..agent import EpisodeStart, RewardScale
from .config import DrQv2Config
from .replay import ReplayBuffer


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
    """The per-step learner (the paper's). Actions are in actor units, [-1, 1]^action_dim, zero on masked dims.

    Args:
        obs_dim: policy input length; action_dim: 23 in TAVI (any size for :mod:`tavi.learner.gym_train`).
        mask: (action_dim,) 0/1 dims the actor moves (default: all).
        capacity: replay buffer size (default ``config.buffer_size``).
        reward_scale: the run's OT reward scale, applied to sampled rewards (None: rewards as they are).
    """

    def __init__(self, obs_dim: int, action_dim: int, config: DrQv2Config = DrQv2Config(),
                 mask: np.ndarray | None = None, device: str | None = None, seed: int = 0,
                 capacity: int | None = None, with_buffer: bool = True, reward_scale: RewardScale | None = None):
        self.config = c = config
        self.device = pick_device(device)
        self.obs_dim, self.action_dim = obs_dim, action_dim
        torch.manual_seed(seed)
        m = torch.ones(action_dim) if mask is None else torch.as_tensor(np.asarray(mask, np.float32))
        if m.shape != (action_dim,):
            raise ValueError(f"mask must have shape ({action_dim},), got {tuple(m.shape)}")
        self.actor = Actor(obs_dim, action_dim, c.feature_dim, c.hidden_dim, m).to(self.device)
        self.critic = Critic(obs_dim, action_dim, c.feature_dim, c.hidden_dim).to(self.device)
        self.critic_target = copy.deepcopy(self.critic)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=c.lr)
        self.rng = np.random.default_rng(seed)
        self.replay_rng = np.random.default_rng(seed + 1)
        self.ou = OUNoise(action_dim, c.ou_sigma, c.ou_theta, c.ou_dt, self.rng)
        self.mask = m.numpy().astype(np.float64)
        self.buffer = ReplayBuffer(obs_dim, action_dim, capacity or c.buffer_size, c.nstep, c.discount) \
            if with_buffer else None
        self.reward_scale = reward_scale
        self._episode: dict[str, list] = {}

    @property
    def mask_np(self) -> np.ndarray:
        return self.mask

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
            return np.clip(self.ou(), -1.0, 1.0) * self.mask
        return self.actor.sample(o, self.config.std(step), None)[0].cpu().numpy().astype(np.float64)

    def episode_start(self, start: EpisodeStart | None = None, train: bool = True) -> None:
        self.ou.reset()
        self._episode = {"vec": [], "action": [], "scale": []}
        if start is not None:
            self._episode["vec"].append(np.asarray(start.vec, np.float32))

    def observe(self, vec: np.ndarray, executed: np.ndarray, next_vec: np.ndarray, scale: np.ndarray,
                next_scale: np.ndarray) -> None:
        """One executed step: the offset in actor units that was executed after clipping (the critic learns on
        it), the mask multipliers at this and the next observation."""
        ep = self._episode
        if not ep.get("vec"):
            ep["vec"] = [np.asarray(vec, np.float32)]
        if not ep["scale"]:
            ep["scale"].append(np.asarray(scale, np.float32))
        ep["action"].append(np.asarray(executed, np.float32) * (self.mask > 0))
        ep["vec"].append(np.asarray(next_vec, np.float32))
        ep["scale"].append(np.asarray(next_scale, np.float32))

    def end_episode(self, rewards: np.ndarray) -> dict[str, float]:
        """The episode's raw OT rewards (T,): the episode enters the replay buffer (raw rewards; scaled when
        sampled with the run's reward scale)."""
        ep = self._episode
        rewards = np.asarray(rewards, np.float64)
        if self.buffer is None:
            raise ValueError("this DrQ-v2 agent was loaded to act only: it has no replay buffer")
        if len(ep.get("action", [])) != len(rewards):
            raise ValueError(f"end_episode got {len(rewards)} rewards for {len(ep.get('action', []))} observed steps")
        self.buffer.add_episode(np.stack(ep["vec"]), np.stack(ep["action"]), rewards,
                                terminated=self.config.terminal_at_end, act_scale=np.stack(ep["scale"]))
        self._episode = {}
        return {}

    # ------------------------------------------------------------------------------------------------ updates
    def update(self, step: int) -> dict[str, float]:
        """A learner step at env step ``step`` once ``seed_steps`` steps were taken and the buffer holds a batch."""
        c = self.config
        if self.buffer is None or step < c.seed_steps or len(self.buffer) < c.batch_size:
            return {}
        if step % c.critic_every and step % c.actor_every and step % c.target_every:
            return {}
        return self.learn(self.buffer.sample(c.batch_size, self.replay_rng,
                                             1.0 if self.reward_scale is None else self.reward_scale.value), step)

    def learn(self, batch: dict[str, np.ndarray], step: int) -> dict[str, float]:
        """One learner step on ``batch`` at env step ``step``: critic every ``critic_every``, actor every
        ``actor_every``, soft target update every ``target_every`` steps."""
        c, metrics = self.config, {}
        if step % c.critic_every and step % c.actor_every and step % c.target_every:
            return metrics
        b = {k: self._tensor(v) for k, v in batch.items()}
        if step % c.critic_every == 0:
            metrics.update(self.update_critic(b, step))
        if step % c.actor_every == 0:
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
            return b["reward"][:, None] + b["discount"][:, None] * torch.min(q1, q2)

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
        loss = -torch.min(*self.critic(b["obs"], a)).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return {"actor_loss": loss.item()}

    @torch.no_grad()
    def soft_update_target(self) -> None:
        tau = self.config.tau
        for p, tp in zip(self.critic.parameters(), self.critic_target.parameters()):
            tp.data.lerp_(p.data, tau)

    # ----------------------------------------------------------------------------------------------- state
    def state_dict(self) -> dict:
        """A snapshot (deep copy) of everything needed to resume: networks, optimisers, buffer, RNG states."""
        return copy.deepcopy({
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(), "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(), "rng": self.rng.bit_generator.state,
            "replay_rng": self.replay_rng.bit_generator.state, "ou": self.ou.x.copy(),
            "torch_rng": torch.get_rng_state(),
            "buffer": None if self.buffer is None else self.buffer.state_dict(), "config": self.config.to_dict(),
        })

    def load_state_dict(self, s: dict) -> None:
        self.actor.load_state_dict(s["actor"])
        self.critic.load_state_dict(s["critic"])
        self.critic_target.load_state_dict(s["critic_target"])
        self.actor_opt.load_state_dict(s["actor_opt"])
        self.critic_opt.load_state_dict(s["critic_opt"])
        self.rng.bit_generator.state = s["rng"]
        self.replay_rng.bit_generator.state = s["replay_rng"]
        self.ou.x = np.asarray(s["ou"]).copy()
        if self.buffer is not None and s.get("buffer") is not None:
            self.buffer.load_state_dict(s["buffer"])
        torch.set_rng_state(s["torch_rng"])

    def policy_state(self) -> dict:
        """What acting needs: the actor's weights and shape, the mask."""
        return {"obs_dim": self.obs_dim, "action_dim": self.action_dim, "config": self.config.to_dict(),
                "mask": self.mask.tolist(), "actor": copy.deepcopy(self.actor.state_dict())}

    @classmethod
    def from_policy_state(cls, s: dict, device: str | None = None) -> "DrQv2Agent":
        agent = cls(int(s["obs_dim"]), int(s["action_dim"]), DrQv2Config(**s["config"]), mask=np.asarray(s["mask"]),
                    device=device, with_buffer=False)
        agent.actor.load_state_dict(s["actor"])
        return agent
