"""The safety layer every robot goes through (:class:`SafeRobot`, always on in :class:`~tavi.envs.robot.RobotEnv`).

On each command, in this order:

1. **refused**: a command that is not 23 numbers, or has a NaN, an infinite value or a value of magnitude above
   ``max_abs`` (a finite but huge number is a bug upstream, not a target), or a zero quaternion, raises
   :class:`UnsafeAction`; nothing is sent, the robot keeps its last target;
2. **joint limits**: hand targets are clipped to the joint ranges (``joint_low``, ``joint_high``, rad);
3. **workspace**: the palm position is clipped to the ``workspace`` box (m, world frame);
4. **rate**: relative to the previous target, each joint moves at most ``max_joint_step`` rad, the palm at most
   ``max_wrist_step`` m and turns at most ``max_wrist_turn`` rad per control period (0.1 s at 10 Hz).

On each observation: a taxel force above ``force_ceiling`` (N, magnitude of the 3-axis reading) or a non-finite
reading **stops** the episode: the hand is sent home and further commands raise :class:`SafetyStop` until the
next episode.

Every clip, refusal and stop is logged (logger ``tavi.envs.safety``; joint-limit and workspace clips at INFO, the
rest at WARNING) and counted in the episode's
:class:`SafetyRecord`, which the trainer can save with the episode (``info["safety"]``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ..robot import allegro
from ..robot.tactile import PAD_NAMES
from ..tasks.base import ACTION_DIM
from .robot import Observation, RobotError, RobotInfo

logger = logging.getLogger(__name__)

#: Counter names of a :class:`SafetyRecord`.
EVENT_KINDS = ("refused", "joint_limit", "workspace", "joint_rate", "wrist_rate", "wrist_turn", "force_stop",
               "bad_observation_stop")


#: Clips that the environment has always made (a target past a joint limit or out of the workspace), logged at INFO;
#: the others are logged at WARNING.
_ROUTINE = ("joint_limit", "workspace")


class UnsafeAction(ValueError):
    """A command the safety layer refuses to send (NaN, infinite, huge, wrong shape, zero quaternion)."""


class SafetyStop(RobotError):
    """A command after the safety layer stopped the episode (force ceiling, bad observation)."""


def _default_workspace() -> tuple[tuple[float, float], ...]:
    from .dexterous_env import WORKSPACE

    return tuple(map(tuple, _as_env_bound(WORKSPACE).tolist()))


def _as_env_bound(x) -> np.ndarray:
    """A bound as the simulated env's float32 action space holds it (float64 values of float32 numbers), so that a
    target the safety layer clips is not moved again, by a rounding, when the env clips it."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


@dataclass(frozen=True)
class SafetyLimits:
    """The limits (units: rad, m, N; rates per control period).

    The rate defaults leave the scripted experts (largest step: 0.24 rad, 0.03 m, 0.14 rad) and the residual's
    offsets untouched in normal use; they stop the jumps of a diverging policy or a bad command.
    """

    joint_low: tuple[float, ...] = tuple(_as_env_bound(allegro.JOINT_LOW).tolist())
    joint_high: tuple[float, ...] = tuple(_as_env_bound(allegro.JOINT_HIGH).tolist())
    workspace: tuple[tuple[float, float], ...] = field(default_factory=_default_workspace)
    max_joint_step: float = 0.5
    max_wrist_step: float = 0.1
    max_wrist_turn: float = 0.5
    force_ceiling: float = 30.0
    max_abs: float = 1e3

    def __post_init__(self):
        if len(self.joint_low) != 16 or len(self.joint_high) != 16:
            raise ValueError("SafetyLimits: joint_low and joint_high must have 16 values")
        if np.asarray(self.workspace).shape != (3, 2):
            raise ValueError("SafetyLimits: workspace must be 3 (low, high) pairs")
        for f in ("max_joint_step", "max_wrist_step", "max_wrist_turn", "force_ceiling", "max_abs"):
            if not getattr(self, f) > 0:
                raise ValueError(f"SafetyLimits: {f} must be positive, got {getattr(self, f)}")


@dataclass
class SafetyRecord:
    """What the safety layer did in one episode: a count per kind (:data:`EVENT_KINDS`) and the events in order
    (``step`` is the episode's command index, 0-based)."""

    counts: dict[str, int] = field(default_factory=lambda: {k: 0 for k in EVENT_KINDS})
    events: list[dict] = field(default_factory=list)

    def add(self, step: int, kind: str, detail: str) -> None:
        self.counts[kind] += 1
        self.events.append({"step": step, "kind": kind, "detail": detail})
        level = logging.INFO if kind in _ROUTINE else logging.WARNING
        logger.log(level, "safety: step %d: %s: %s", step, kind, detail)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def to_dict(self) -> dict:
        return {"counts": dict(self.counts), "events": [dict(e) for e in self.events]}


def _quat_angle(q0: np.ndarray, q1: np.ndarray) -> float:
    return float(2 * np.arccos(min(1.0, abs(float(np.dot(q0, q1))))))


def _slerp(q0: np.ndarray, q1: np.ndarray, w: float) -> np.ndarray:
    if np.dot(q0, q1) < 0:
        q1 = -q1
    theta = np.arccos(min(1.0, float(np.dot(q0, q1))))
    if theta < 1e-9:
        return q1.copy()
    q = (np.sin((1 - w) * theta) * q0 + np.sin(w * theta) * q1) / np.sin(theta)
    return q / np.linalg.norm(q)


class SafeRobot:
    """Any :class:`~tavi.envs.robot.Robot` behind the safety limits; implements the same protocol.

    Attributes:
        record: this episode's :class:`SafetyRecord` (a new one at :meth:`start_episode`).
        stopped: None, or why the episode was stopped (``"force_stop"``, ``"bad_observation_stop"``).
    """

    def __init__(self, robot, limits: SafetyLimits | None = None):
        self.robot = robot
        self.limits = limits or SafetyLimits()
        self._low = np.asarray(self.limits.joint_low, dtype=float)
        self._high = np.asarray(self.limits.joint_high, dtype=float)
        self._ws = np.asarray(self.limits.workspace, dtype=float)
        self.record = SafetyRecord()
        self.stopped: str | None = None
        self._step = 0
        self._last: np.ndarray = np.asarray(robot.info.home_action, dtype=float)

    # ------------------------------------------------------------------------------------------- protocol
    @property
    def info(self) -> RobotInfo:
        return self.robot.info

    @property
    def target(self) -> np.ndarray:
        """The last target sent to the robot, (23,) float64."""
        return self._last.copy()

    def start_episode(self) -> None:
        """A new record; clears a stop."""
        self.record = SafetyRecord()
        self.stopped = None
        self._step = 0

    def sync_target(self, obs: Observation) -> None:
        """Take the measured state as the previous target (the rate limit's reference) after a reset or home."""
        self._last = np.concatenate([obs.hand_joints, obs.arm_pose]).astype(float)
        self._last[19:] /= np.linalg.norm(self._last[19:])

    def command(self, action) -> None:
        if self.stopped is not None:
            raise SafetyStop(f"the episode was stopped by the safety layer ({self.stopped}); reset first")
        safe = self.check(action)
        self.robot.command(safe)
        self._last = safe
        self._step += 1

    def observe(self) -> Observation:
        obs = self.robot.observe()
        if self.stopped is None:
            streams = ("tactile", "hand_joints", "arm_pose")
            bad = [k for k in streams if not np.all(np.isfinite(getattr(obs, k)))]
            if bad:
                self._stop("bad_observation_stop", f"non-finite {', '.join(bad)} reading")
                return self.robot.observe()
            force = np.linalg.norm(np.asarray(obs.tactile, dtype=float), axis=-1)  # (15, 4, 4) N
            if force.max() > self.limits.force_ceiling:
                pad = int(np.unravel_index(int(np.argmax(force)), force.shape)[0])
                self._stop("force_stop", f"tactile force {force.max():.1f} N on pad {PAD_NAMES[pad]} above the "
                                         f"ceiling {self.limits.force_ceiling:g} N: homing the hand")
                return self.robot.observe()
        return obs

    def home(self) -> None:
        self.robot.home()
        self.sync_target(self.robot.observe())

    def reset_scene(self, seed, placement, **kwargs):
        return self.robot.reset_scene(seed, placement, **kwargs)

    def success(self) -> bool:
        return self.robot.success()

    def close(self) -> None:
        self.robot.close()

    # ------------------------------------------------------------------------------------------- the checks
    def _stop(self, kind: str, detail: str) -> None:
        self.stopped = kind
        self.record.add(self._step, kind, detail)
        self.robot.home()
        self.sync_target(self.robot.observe())

    def _refuse(self, detail: str) -> UnsafeAction:
        self.record.add(self._step, "refused", detail)
        return UnsafeAction(f"safety: command refused: {detail}")

    def check(self, action) -> np.ndarray:
        """The target that will be sent for ``action`` (clipped, rate-limited), or :class:`UnsafeAction`."""
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise self._refuse(f"expected {ACTION_DIM} numbers, got {type(action).__name__}") from None
        if a.shape != (ACTION_DIM,):
            raise self._refuse(f"expected shape ({ACTION_DIM},), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise self._refuse(f"NaN or infinite values at dims {np.flatnonzero(~np.isfinite(a)).tolist()}")
        huge = np.abs(a) > self.limits.max_abs
        if huge.any():
            raise self._refuse(f"values above {self.limits.max_abs:g} in magnitude at dims "
                               f"{np.flatnonzero(huge).tolist()}")
        n = np.linalg.norm(a[19:])
        if n < 1e-6:
            raise self._refuse("quaternion (dims 19-22) has zero norm")
        out = a.copy()
        out[19:] /= n
        step, rec = self._step, self.record

        j = np.clip(out[:16], self._low, self._high)
        if np.any(j != out[:16]):
            dims = np.flatnonzero(j != out[:16]).tolist()
            rec.add(step, "joint_limit", f"hand joints {dims} clipped to their limits")
        p = np.clip(out[16:19], self._ws[:, 0], self._ws[:, 1])
        if np.any(p != out[16:19]):
            rec.add(step, "workspace", f"palm position {np.round(out[16:19], 3).tolist()} clipped to "
                                       f"{np.round(p, 3).tolist()} m")

        prev = self._last
        dj = j - prev[:16]
        over = np.abs(dj) > self.limits.max_joint_step
        if over.any():
            j = prev[:16] + np.clip(dj, -self.limits.max_joint_step, self.limits.max_joint_step)
            rec.add(step, "joint_rate", f"hand joints {np.flatnonzero(over).tolist()} moved more than "
                                        f"{self.limits.max_joint_step:g} rad in one step")
        dp = p - prev[16:19]
        dist = float(np.linalg.norm(dp))
        if dist > self.limits.max_wrist_step:
            p = prev[16:19] + dp * (self.limits.max_wrist_step / dist)
            rec.add(step, "wrist_rate", f"palm moved {dist:.3f} m in one step, limited to "
                                        f"{self.limits.max_wrist_step:g} m")
        q = out[19:]
        angle = _quat_angle(prev[19:], q)
        if angle > self.limits.max_wrist_turn:
            q = _slerp(prev[19:], q, self.limits.max_wrist_turn / angle)
            rec.add(step, "wrist_turn", f"palm turned {angle:.3f} rad in one step, limited to "
                                        f"{self.limits.max_wrist_turn:g} rad")
        return np.concatenate([j, p, q])
