"""What a task is: objects, placements, success test, scripted expert and the residual-RL settings.

A task knows nothing about how the hand is modelled; the environment composes robot and task. Everything that
differs between tasks lives in the task's :class:`TaskConfig` and its :class:`Task` subclass, never in
``if task == ...`` branches elsewhere.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from ..robot.allegro import JOINT_NAMES

ACTION_DIM = 23
#: Names of the 23 action dimensions, in the paper's order.
ACTION_NAMES: tuple[str, ...] = JOINT_NAMES + ("arm_x", "arm_y", "arm_z", "arm_qw", "arm_qx", "arm_qy", "arm_qz")


@dataclass(frozen=True)
class Placement:
    """Initial pose of the task's manipulated object on the table: position (m) and yaw (rad), world frame."""

    x: float
    y: float
    yaw: float = 0.0

    def __post_init__(self):
        for f in ("x", "y", "yaw"):
            object.__setattr__(self, f, float(getattr(self, f)))

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw])

    @classmethod
    def from_array(cls, a) -> "Placement":
        a = np.asarray(a, dtype=float).reshape(-1)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ValueError(f"placement must be 3 finite numbers (x, y, yaw), got {a!r}")
        return cls(float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class PlacementRange:
    """Training distribution of placements: uniform offsets from the nominal placement.

    ``min_offset`` excludes a disc around the nominal position, so that most placements differ from the
    demonstration's by more than the open-loop replay tolerates.
    """

    dx: tuple[float, float]
    dy: tuple[float, float]
    dyaw: tuple[float, float] = (0.0, 0.0)
    min_offset: float = 0.0

    def sample(self, nominal: Placement, rng: np.random.Generator) -> Placement:
        for _ in range(1000):
            dx, dy = rng.uniform(*self.dx), rng.uniform(*self.dy)
            if np.hypot(dx, dy) >= self.min_offset:
                break
        return Placement(nominal.x + dx, nominal.y + dy, nominal.yaw + rng.uniform(*self.dyaw))


def _mask(dims: tuple[int, ...]) -> tuple[bool, ...]:
    return tuple(i in dims for i in range(ACTION_DIM))


@dataclass(frozen=True)
class TaskConfig:
    """Per-task settings.

    Attributes:
        name: registry name (``sponge_flipping``...).
        episode_length: control steps per episode at 10 Hz.
        nominal: the placement at which the expert demonstration is recorded.
        train_placements: distribution of placements used for training and random evaluation.
        eval_placements: the 10 fixed evaluation placements.
        residual_dims: action dimensions the residual policy may change (the offset mask).
        hand_offset_scale: offset scale of the hand joint dims (rad per unit actor output).
        arm_offset_scale: offset scale of the arm position dims (m per unit actor output).
        arm_rotation_scale: offset scale of the arm rotation (rad per unit actor output).
        rotation_pivot: palm-frame point (m) that rotation offsets turn the hand about (None: the palm origin).
        home_joints: hand joint targets at reset (16, rad).
        home_arm: palm pose at reset (xyz m, quaternion w x y z).
        placement_jitter: half-range of the uniform noise (x m, y m, yaw rad) added to every placement at reset,
            drawn from the episode's seed: no real object is ever put down twice at exactly the same spot.
        object_height: height (m) above the table of the moved object's centre: the plane onto which the
            held-offset learner's ``table_change`` context back-projects where the first image changed.
    """

    name: str
    episode_length: int
    nominal: Placement
    train_placements: PlacementRange
    eval_placements: tuple[Placement, ...]
    residual_dims: tuple[int, ...]
    hand_offset_scale: float
    arm_offset_scale: float
    home_joints: tuple[float, ...]
    home_arm: tuple[float, ...]
    arm_rotation_scale: float = 0.0
    rotation_pivot: tuple[float, float, float] | None = None
    placement_jitter: tuple[float, float, float] = (0.003, 0.003, 0.03)
    object_height: float = 0.0
    description: str = ""

    def __post_init__(self):
        if len(self.eval_placements) != 10:
            raise ValueError(f"task {self.name}: expected 10 evaluation placements, got {len(self.eval_placements)}")
        if len(self.home_joints) != 16 or len(self.home_arm) != 7:
            raise ValueError(f"task {self.name}: home pose must be 16 joints and a 7-d arm pose")
        if any(not 0 <= d < ACTION_DIM for d in self.residual_dims):
            raise ValueError(f"task {self.name}: residual_dims must be in [0, {ACTION_DIM})")

    @property
    def offset_mask(self) -> np.ndarray:
        """(23,) float32 0/1 mask of the action dims the residual policy changes."""
        return np.asarray(_mask(self.residual_dims), dtype=np.float32)

    @property
    def offset_scale(self) -> np.ndarray:
        """(23,) float32 offset scale per action dim (hand: rad, arm xyz: m, quaternion dims: rad of rotation)."""
        s = np.full(ACTION_DIM, self.hand_offset_scale, dtype=np.float32)
        s[16:19] = self.arm_offset_scale
        s[19:] = self.arm_rotation_scale
        return s


@dataclass
class ObjectState:
    """Privileged state of the task objects, for experts and success tests (never given to policies)."""

    poses: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (7,) xyz + quat


class Task(abc.ABC):
    """A task: objects in the scene, how they are placed, when the episode is a success, and a scripted expert."""

    config: TaskConfig

    @property
    def name(self) -> str:
        return self.config.name

    @abc.abstractmethod
    def objects_xml(self) -> str:
        """MJCF ``<worldbody>`` content for the task's objects (free bodies named after the objects)."""

    @abc.abstractmethod
    def place_objects(self, model, data, placement: Placement) -> None:
        """Write the objects' initial poses for ``placement`` into ``data.qpos`` (velocities are zeroed by reset)."""

    @abc.abstractmethod
    def success(self, model, data) -> bool:
        """Whether the task is achieved in the current state."""

    @abc.abstractmethod
    def expert(self, placement: Placement) -> "ExpertPlan":
        """The scripted expert's plan for an episode starting at ``placement`` (privileged knowledge)."""

    def sample_placement(self, rng: np.random.Generator) -> Placement:
        return self.config.train_placements.sample(self.config.nominal, rng)

    def jitter(self, placement: Placement, rng: np.random.Generator) -> Placement:
        j = np.asarray(self.config.placement_jitter, dtype=float)
        return Placement.from_array(placement.as_array() + rng.uniform(-j, j))


@dataclass
class ExpertPlan:
    """A scripted expert as keyframes: at time ``times[k]`` (s) the targets are ``actions[k]`` (23-d).

    Targets between keyframes are interpolated linearly (the quaternion by normalised linear interpolation), which
    is what a teleoperator's smooth motion looks like at 10 Hz.
    """

    times: np.ndarray
    actions: np.ndarray

    def action(self, t: float) -> np.ndarray:
        times, acts = self.times, self.actions
        if t <= times[0]:
            a = acts[0].copy()
        elif t >= times[-1]:
            a = acts[-1].copy()
        else:
            k = int(np.searchsorted(times, t, side="right")) - 1
            w = (t - times[k]) / (times[k + 1] - times[k])
            a0, a1 = acts[k], acts[k + 1]
            q1 = a1[19:] if np.dot(a0[19:], a1[19:]) >= 0 else -a1[19:]
            a = (1 - w) * a0 + w * a1
            a[19:] = (1 - w) * a0[19:] + w * q1
        a[19:] /= np.linalg.norm(a[19:])
        return a
