"""Replay buffer of whole episodes with n-step returns, on feature vectors (frozen encoders: no images)."""

from __future__ import annotations

import numpy as np


_FIELDS = ("obs", "next_obs", "action", "act_scale", "next_act_scale", "reward", "terminal", "last")


class ReplayBuffer:
    """A ring buffer of transitions, filled one episode at a time (TAVI relabels rewards at episode end).

    Each transition stores ``obs``, the executed ``action`` (actor units), ``reward``, ``next_obs``, whether the
    episode *terminated* at that step (no bootstrapping) and whether it is the episode's last step. n-step
    samples never cross an episode end nor the oldest/newest seam of the ring.
    """

    def __init__(self, obs_dim: int, action_dim: int, capacity: int, nstep: int, discount: float):
        if capacity < 1 or nstep < 1:
            raise ValueError(f"capacity and nstep must be >= 1, got {capacity} and {nstep}")
        self.capacity, self.nstep, self.discount = capacity, nstep, discount
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, action_dim), np.float32)
        # per-step multipliers of the actor's mask (a time-varying offset mask), at obs and at next_obs
        self.act_scale = np.ones((capacity, action_dim), np.float32)
        self.next_act_scale = np.ones((capacity, action_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.terminal = np.zeros(capacity, bool)
        self.last = np.zeros(capacity, bool)
        self.ptr, self.size = 0, 0

    def __len__(self) -> int:
        return self.size

    def add_episode(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, terminated: bool,
                    act_scale: np.ndarray | None = None) -> None:
        """Add an episode: ``obs`` (T+1, obs_dim), ``actions`` (T, action_dim), ``rewards`` (T,), and optionally the
        mask multipliers ``act_scale`` (T+1, action_dim) in force at each observation (default: ones)."""
        obs, actions, rewards = np.asarray(obs), np.asarray(actions), np.asarray(rewards)
        T = len(actions)
        if obs.shape[0] != T + 1 or rewards.shape != (T,) or T == 0:
            raise ValueError(f"episode needs T+1 observations, T actions and T rewards, T > 0; got "
                             f"{obs.shape[0]}, {T}, {rewards.shape}")
        if obs.shape[1] != self.obs.shape[1] or actions.shape[1] != self.action.shape[1]:
            raise ValueError(f"episode dims obs {obs.shape[1]}, action {actions.shape[1]} do not match the "
                             f"buffer's {self.obs.shape[1]}, {self.action.shape[1]}")
        idx = (self.ptr + np.arange(T)) % self.capacity
        self.obs[idx], self.next_obs[idx] = obs[:-1], obs[1:]
        if act_scale is None:
            act_scale = np.ones((T + 1, actions.shape[1]), np.float32)
        act_scale = np.asarray(act_scale)
        if act_scale.shape != (T + 1, actions.shape[1]):
            raise ValueError(f"act_scale must have shape {(T + 1, actions.shape[1])}, got {act_scale.shape}")
        self.act_scale[idx], self.next_act_scale[idx] = act_scale[:-1], act_scale[1:]
        self.action[idx], self.reward[idx] = actions, rewards
        self.terminal[idx], self.last[idx] = False, False
        self.terminal[idx[-1]] = terminated
        self.last[idx[-1]] = True
        self.ptr = int((self.ptr + T) % self.capacity)
        self.size = min(self.size + T, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator, reward_scale: float = 1.0) -> dict[str, np.ndarray]:
        """n-step batch: obs, action, reward (discounted n-step sum, times ``reward_scale``), discount (γ^n, 0
        after termination), next_obs (the observation n steps later, or at the episode end)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        start = (self.ptr - self.size) % self.capacity
        i = (start + rng.integers(0, self.size, batch_size)) % self.capacity
        ret = np.zeros(batch_size, np.float64)
        disc = np.ones(batch_size, np.float64)
        alive = np.ones(batch_size, bool)
        end = i.copy()
        for k in range(self.nstep):
            j = (i + k) % self.capacity
            if k > 0:  # stop at the ring seam (newest -> oldest)
                alive &= j != self.ptr
            ret += np.where(alive, disc * self.reward[j], 0.0)
            end = np.where(alive, j, end)
            disc = np.where(alive, disc * self.discount, disc)
            disc = np.where(alive & self.terminal[j], 0.0, disc)
            alive &= ~self.last[j]
        return {
            "obs": self.obs[i],
            "action": self.action[i],
            "reward": (ret * reward_scale).astype(np.float32),
            "discount": disc.astype(np.float32),
            "next_obs": self.next_obs[end],
            "act_scale": self.act_scale[i],
            "next_act_scale": self.next_act_scale[end],
        }

    def state_dict(self) -> dict:
        return {k: getattr(self, k) for k in _FIELDS} | {
            "ptr": self.ptr, "size": self.size}

    def load_state_dict(self, s: dict) -> None:
        for k in _FIELDS:
            if k not in s:
                raise ValueError(f"replay buffer state has no field {k!r}")
            if getattr(self, k).shape != s[k].shape:
                raise ValueError(f"replay buffer field {k!r} has shape {s[k].shape}, expected {getattr(self, k).shape}")
            setattr(self, k, s[k].copy())
        self.ptr, self.size = int(s["ptr"]), int(s["size"])
