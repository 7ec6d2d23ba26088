"""Policies that check whether a task needs touch (src/tavi/bench/touch_needed.py, docs/touch.md).

* :class:`PrivilegedExpertPolicy` — the scripted expert given the episode's hidden physics (``env.condition``).
* :class:`ConstantResidualPolicy` — open-loop replay plus one constant offset on the residual dims (no feedback).
* :class:`TactileGripReflex` — open-loop replay plus a squeeze that grows while the pads' normal force falls
  (a slip reflex). It reads ``obs["tactile"]`` only: no privileged state.
* :class:`ThumbLoadLaw` — open-loop replay; at one step of the closing it reads the servo error of a thumb joint
  (``obs["hand_joints"]`` against its own command: the load the thumb carries, a joint-torque sense), estimates
  the object's mass from it and re-plans the squeeze for the rest of the episode. Proprioception only.

All act in a :class:`~tavi.envs.TaviEnv` episode like :class:`tavi.evaluation.policies.Policy`.
"""

from __future__ import annotations

import numpy as np

from .base import Placement, Task


class PrivilegedExpertPolicy:
    """The task's scripted expert with the episode's hidden physics, read from ``env.condition`` at each reset
    (privileged: an upper bound, not a policy that could run on a robot)."""

    name = "privileged_expert"

    def __init__(self, env):
        self.env = env
        self._plan = None

    def reset(self, placement: Placement) -> None:
        self._plan = self.env.task.expert(placement, self.env.condition.physics)

    def act(self, obs: dict, step: int) -> np.ndarray:
        from ..envs.scene import CONTROL_HZ

        return self._plan.action((step + 1) / CONTROL_HZ)


class ConstantResidualPolicy:
    """Open-loop replay of ``base_actions`` (T, 23) plus ``offset`` (23,) at every step (a constant residual)."""

    name = "constant_residual"

    def __init__(self, base_actions: np.ndarray, offset: np.ndarray):
        self.base = np.asarray(base_actions, dtype=np.float64)
        self.offset = np.asarray(offset, dtype=np.float64).reshape(23)

    def reset(self, placement: Placement) -> None:
        pass

    def act(self, obs: dict, step: int) -> np.ndarray:
        return self.base[min(step, len(self.base) - 1)] + self.offset


class TactileGripReflex:
    """Open-loop replay plus a feedback squeeze: from step ``start`` to ``stop``, whenever the total normal force
    on the pads (N, from ``obs["tactile"]``) falls below ``threshold`` × its value one step before (the object
    slipping out), the squeeze grows by ``delta`` rad along ``direction`` (16,), up to ``max_squeeze``."""

    name = "tactile_grip_reflex"

    def __init__(self, base_actions: np.ndarray, direction: np.ndarray, delta: float = 0.04,
                 threshold: float = 0.85, start: int = 34, stop: int = 60, max_squeeze: float = 0.25):
        self.base = np.asarray(base_actions, dtype=np.float64)
        self.direction = np.asarray(direction, dtype=np.float64).reshape(16)
        self.delta, self.threshold, self.start, self.stop, self.max_squeeze = delta, threshold, start, stop, max_squeeze
        self.reset(None)

    def reset(self, placement: Placement | None) -> None:
        self.squeeze, self._prev = 0.0, None

    def act(self, obs: dict, step: int) -> np.ndarray:
        if self.start <= step < self.stop:
            normal = float(np.clip(obs["tactile"][..., 2], 0, None).sum())
            if self._prev is not None and self._prev > 0.5 and normal < self.threshold * self._prev:
                self.squeeze = min(self.max_squeeze, self.squeeze + self.delta)
            self._prev = normal
        a = self.base[min(step, len(self.base) - 1)].copy()
        a[:16] += self.squeeze * self.direction
        return a


class ThumbLoadLaw:
    """Open-loop replay of ``base_actions``; at step ``read`` the thumb joint ``joint``'s servo error
    e = command − measured (rad) gives a mass estimate m = max(mass_floor, a + b·e) (``fit`` = (a, b), fitted on
    training conditions, docs/touch.md); from then on the hand targets get ``task.grip_offsets(squeeze)``, with
    ``squeeze = task.squeeze_for_load(m) + margin``."""

    name = "thumb_load_law"

    def __init__(self, base_actions: np.ndarray, task: Task, fit: tuple[float, float], read: int = 36,
                 joint: int = 14, margin: float = 0.02, mass_floor: float = 0.02):
        self.base = np.asarray(base_actions, dtype=np.float64)
        self.task, self.fit, self.read, self.joint, self.margin, self.mass_floor = task, fit, read, joint, margin, mass_floor
        self.reset(None)

    def reset(self, placement: Placement | None) -> None:
        self._offsets = None
        self.mass_estimate = None

    def act(self, obs: dict, step: int) -> np.ndarray:
        if step == self.read:
            e = float(self.base[step - 1][self.joint] - obs["hand_joints"][self.joint])
            self.mass_estimate = max(self.mass_floor, self.fit[0] + self.fit[1] * e)
            self._offsets = self.task.grip_offsets(self.task.squeeze_for_load(self.mass_estimate) + self.margin)
        a = self.base[min(step, len(self.base) - 1)].copy()
        if self._offsets is not None:
            a[:16] += self._offsets[min(step, len(self._offsets) - 1)]
        return a


def pad_load(tactile: np.ndarray) -> np.ndarray:
    """(4,) what a tactile law reads of a (15, 4, 4, 3) reading (N): 1, the pads' total normal force, and their
    shear summed along the pads' x (towards the fingertips) and y axes."""
    t = np.asarray(tactile, dtype=np.float64)
    sx, sy = t[..., :2].sum(axis=(0, 1, 2))
    return np.array([1.0, float(np.clip(t[..., 2], 0, None).sum()), float(sx), float(sy)])


class TactilePinchLaw:
    """Open-loop replay of ``base_actions`` (T, 23) plus a pinch held over the hold, set by touch: at step ``read``
    it reads the pads (:func:`pad_load` of ``obs["tactile"]``), sets d = ``weights`` · pad_load (rad; ``weights``
    calibrated on training conditions, ``python -m tavi.bench.touch_needed --calibrate-law``) and from then on, up to step ``stop`` (exclusive), adds
    ``pinch + d · direction`` (both (23,), rad) to the actions. This is a held residual chosen by touch, the kind of
    offset the touch-offset learner holds in its window. No privileged state."""

    name = "tactile_pinch_law"

    def __init__(self, base_actions: np.ndarray, pinch: np.ndarray, direction: np.ndarray, weights, read: int,
                 stop: int):
        self.base = np.asarray(base_actions, dtype=np.float64)
        self.pinch = np.asarray(pinch, dtype=np.float64).reshape(23)
        self.direction = np.asarray(direction, dtype=np.float64).reshape(23)
        self.weights, self.read, self.stop = np.asarray(weights, dtype=np.float64), int(read), int(stop)
        if not 0 < self.read < self.stop:
            raise ValueError(f"TactilePinchLaw: need 0 < read < stop, got read={read}, stop={stop}")
        self.reset(None)

    def reset(self, placement: Placement | None) -> None:
        self.d: float | None = None

    def act(self, obs: dict, step: int) -> np.ndarray:
        if step == self.read:
            self.d = float(self.weights @ pad_load(obs["tactile"]))
        a = self.base[min(step, len(self.base) - 1)].copy()
        if self.d is not None and step < self.stop:
            a += self.pinch + self.d * self.direction
        return a


def fit_replay_law(env, base_actions: np.ndarray, read: int, feature, target, n: int, seed: int):
    """Least-squares weights w of ``target(physics)`` on ``feature(obs, base_actions)`` (a vector with its constant
    term) read at step ``read`` of the open-loop replay of ``base_actions``, over ``n`` training conditions of
    ``env``'s regime drawn with ``seed`` (never the evaluation conditions); returns (w, rms error)."""
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for i in range(n):
        c = env.task.sample_condition(rng)
        obs, _ = env.reset(seed=seed + i, options={"condition": c})
        for t in range(read):
            obs, *_ = env.step(base_actions[t])
        xs.append(feature(obs))
        ys.append(target(c.physics))
    A = np.asarray(xs, dtype=np.float64)
    coef, *_ = np.linalg.lstsq(A, np.asarray(ys), rcond=None)
    return coef, float(np.sqrt(np.mean((A @ coef - ys) ** 2)))


def grip_direction(task: Task) -> np.ndarray | None:
    """The task's squeeze direction in joint space (16,), or None if it defines none."""
    d = getattr(task, "grip_direction", None)
    return None if d is None else np.asarray(d, dtype=np.float64)


# ---------------------------------------------------------------------------------------------------------------
# Sponge flipping: the pads as a scale, and a squeeze set from the weight they feel (with tasks/sponge_flipping.py;
# docs/touch.md, "Sponge flipping").
# ---------------------------------------------------------------------------------------------------------------


def pad_shear(tactile: np.ndarray) -> float:
    """Total shear force (N) on the pads: ``Σ_pads |(Σ_taxels x, Σ_taxels y)|`` of a tactile reading (15, 4, 4, 3)
    (pad frames). While a pinch holds an object up, this is the part of its weight the pads carry."""
    f = np.asarray(tactile, dtype=np.float64).reshape(tactile.shape[0], -1, 3).sum(axis=1)
    return float(np.hypot(f[:, 0], f[:, 1]).sum())


class TactileLoadSqueeze:
    """Open-loop replay of ``base_actions`` (T, 23) plus a squeeze set by touch alone, during the task's test lift
    (steps ``window``): each step the pads' shear (:func:`pad_shear` of ``obs["tactile"]``, the smallest of the
    last ``hold`` readings, so that a transient does not count) gives a load estimate m = ``fit[0]`` · shear ^
    ``fit[1]`` (kg; :func:`fit_shear_load`), and the squeeze moves towards the largest ``task.squeeze_for_load(m)``
    (rad, for the lowest friction of the range) seen so far, by at most ``rate`` rad per step (a reflex's
    bandwidth; a jump would hit the object); the hand targets get ``task.grip_offsets(squeeze)`` (T, 16). A sponge held up reads its weight; one that slips reads
    the friction force of the grip, which grows as the squeeze does, so the squeeze ratchets up until the sponge
    is held. No privileged state."""

    name = "tactile_load_squeeze"

    def __init__(self, base_actions: np.ndarray, task: Task, fit: tuple[float, float],
                 window: tuple[int, int] = (42, 54), margin: float = 0.0, hold: int = 3, rate: float = 0.02):
        self.base = np.asarray(base_actions, dtype=np.float64)
        self.task, self.fit, self.window, self.margin, self.hold, self.rate = task, fit, window, margin, hold, rate
        self._cache: dict[float, np.ndarray] = {}
        self.reset(None)

    def reset(self, placement: Placement | None) -> None:
        self.squeeze: float | None = None
        self.mass_estimate = 0.0
        self._target: float | None = None
        self._recent: list[float] = []

    def _offsets(self, squeeze: float) -> np.ndarray:
        key = round(squeeze, 4)
        if key not in self._cache:
            self._cache[key] = self.task.grip_offsets(key)
        return self._cache[key]

    def act(self, obs: dict, step: int) -> np.ndarray:
        if self.window[0] <= step < self.window[1]:
            self._recent = (self._recent + [pad_shear(obs["tactile"])])[-self.hold:]
            felt = min(self._recent) if len(self._recent) == self.hold else 0.0
            if felt > 0:
                m = float(self.fit[0] * felt ** self.fit[1])
                s = self.task.squeeze_for_load(m) + self.margin
                if self._target is None or s > self._target:
                    self._target, self.mass_estimate = s, m
        if self._target is not None:
            start = self.task.demo_squeeze if self.squeeze is None else self.squeeze
            self.squeeze = float(min(self._target, start + self.rate)) if self._target > start else start
        a = self.base[min(step, len(self.base) - 1)].copy()
        if self.squeeze is not None and self.squeeze > self.task.demo_squeeze:
            a[:16] += self._offsets(self.squeeze)[min(step, self.task.config.episode_length - 1)]
        return a


def fit_shear_load(env, n: int = 24, seed: int = 1000, window: tuple[int, int] = (46, 53)) -> tuple[tuple[float, float], float]:
    """Calibrate the pads as a scale: under the privileged expert (which holds every sponge) on ``n`` training
    conditions of the env's regime (seed ``seed``, never the evaluation conditions), a least-squares fit of
    log m = log a + b · log(mean pad shear over ``window``). Returns ((a, b), rms relative error of m)."""
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for i in range(n):
        c = env.task.sample_condition(rng)
        policy = PrivilegedExpertPolicy(env)
        obs, info = env.reset(seed=seed + i, options={"condition": c})
        policy.reset(info["placement"])
        shears = []
        for t in range(window[1]):
            obs, *_ = env.step(policy.act(obs, t))
            if t >= window[0]:
                shears.append(pad_shear(obs["tactile"]))
        if np.mean(shears) > 0:
            xs.append(np.log(np.mean(shears)))
            ys.append(np.log(c.physics.mass))
    A = np.c_[np.ones(len(xs)), xs]
    coef, *_ = np.linalg.lstsq(A, np.asarray(ys), rcond=None)
    rel = float(np.sqrt(np.mean((np.exp(A @ coef - ys) - 1) ** 2)))
    return (float(np.exp(coef[0])), float(coef[1])), rel
