"""What a task is: objects, placements, success test, scripted expert and the residual-RL settings.

A task knows nothing about how the hand is modelled; the environment composes robot and task. Everything that
differs between tasks lives in the task's :class:`TaskConfig` and its :class:`Task` subclass, never in
``if task == ...`` branches elsewhere.
"""

from __future__ import annotations

import abc
import hashlib
import inspect
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ..robot.allegro import JOINT_NAMES
from .camera import CameraConfig

ACTION_DIM = 23
#: Names of the 23 action dimensions, in the paper's order.
ACTION_NAMES: tuple[str, ...] = JOINT_NAMES + ("arm_x", "arm_y", "arm_z", "arm_qw", "arm_qx", "arm_qy", "arm_qz")
#: The variation regimes of every task: ``physics`` (hidden physics, small placement jitter; the paper-like regime)
#: and ``full`` (hidden physics and the task's full placement ranges).
VARIATIONS: tuple[str, ...] = ("physics", "full")
GRAVITY = 9.81
#: The name of every task's own object (the one its expert demonstration is recorded on).
ORIGINAL_OBJECT = "original"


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


@dataclass(frozen=True)
class Physics:
    """Hidden physical properties of the task's manipulated object for one episode: what the pads feel and the
    camera cannot see. All privileged: policies never get them.

    Attributes:
        mass: kg.
        friction: sliding friction coefficient of the object's surface (the object's geoms have a higher contact
            priority than the hand's, so this is the coefficient of every contact it makes).
        grip: N; the sustained total normal force of the hand at which the task's grasp just holds the object
            (``inf`` when the task defines none).
        break_force: N; the object breaks (the episode fails, the object turns dark) when the hand's total normal
            force on it, averaged over a control period, exceeds this. ``inf``: it never breaks.
    """

    mass: float
    friction: float
    grip: float = math.inf
    break_force: float = math.inf

    def __post_init__(self):
        for f in ("mass", "friction", "grip", "break_force"):
            object.__setattr__(self, f, float(getattr(self, f)))
        if not (self.mass > 0 and self.friction > 0 and self.grip > 0 and self.break_force > 0):
            raise ValueError(f"physics values must be positive, got {self}")


@dataclass(frozen=True)
class PhysicsRange:
    """Per-episode distribution of the hidden physics.

    ``mass`` is log-uniform in [lo, hi] (kg), ``friction`` uniform in [lo, hi]. The grip the task's grasp needs
    is ``grip_base + grip_slope · m g / μ`` (N; a fit measured for the task's grasp, see docs/touch.md), and the
    object breaks above ``break_factor`` × that grip: a grip firm enough for a heavy, slippery object crushes a
    light, grippy one, so no single grip suits every object.
    """

    mass: tuple[float, float]
    friction: tuple[float, float]
    grip_base: float = 0.0
    grip_slope: float = 1.0
    break_factor: float = math.inf

    def make(self, mass: float, friction: float) -> Physics:
        grip = self.grip_base + self.grip_slope * mass * GRAVITY / friction
        return Physics(mass, friction, grip, self.break_factor * grip)

    def sample(self, rng: np.random.Generator) -> Physics:
        m = float(np.exp(rng.uniform(np.log(self.mass[0]), np.log(self.mass[1]))))
        return self.make(m, float(rng.uniform(*self.friction)))

    def eval_grid(self) -> tuple[Physics, ...]:
        """Ten fixed values that cover the range: masses at the 5 %, 15 %, ..., 95 % quantiles of the
        log-uniform law, frictions at the same quantiles of theirs, paired in a fixed shuffled order."""
        q = (np.arange(10) + 0.5) / 10
        lm = np.log(self.mass[0]) + q * (np.log(self.mass[1]) - np.log(self.mass[0]))
        fr = self.friction[0] + q * (self.friction[1] - self.friction[0])
        order = (3, 7, 0, 9, 5, 1, 8, 4, 2, 6)  # friction index paired with mass index k
        return tuple(self.make(float(np.exp(lm[k])), float(fr[order[k]])) for k in range(10))


@dataclass(frozen=True)
class Condition:
    """What an episode starts from: the object's placement and its hidden physics."""

    placement: Placement
    physics: Physics


@dataclass(frozen=True)
class TaskObject:
    """One object a task can be run with (paper §IV-F: the manipulated object swapped for a new one that differs in
    shape, colour and inertia). A task with variants lists them in ``TaskConfig.objects``, the original first
    (named :data:`ORIGINAL_OBJECT`), as a subclass of this with the task's own geometry fields.

    Attributes:
        name: the ``--object`` name.
        description: one line: what differs from the original.
        physics_range: the object's hidden-physics distribution (None: the task's ``physics_range``).
        nominal_physics: the object's physics when none is drawn (None: the task's ``nominal_physics``).
    """

    name: str
    description: str = ""
    physics_range: "PhysicsRange | None" = None
    nominal_physics: "Physics | None" = None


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
        object_body: name of the manipulated object's body (hidden physics, progress, success).
        nominal_physics: the object's physics in the expert demonstration.
        physics_range: per-episode distribution of the hidden physics (None: the nominal physics always).
        jitter_placements: the placement distribution of the ``physics`` regime (small jitter around nominal).
        jitter_eval_placements: the 10 evaluation placements of the ``physics`` regime.
        camera: the fixed camera's pose (its resolution is set by the environment).
        objects: the objects the task can be run with (:class:`TaskObject`, the original first); empty: the task
            has only its original object.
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
    object_body: str = ""
    nominal_physics: Physics | None = None
    physics_range: PhysicsRange | None = None
    jitter_placements: PlacementRange = PlacementRange(dx=(-0.004, 0.004), dy=(-0.004, 0.004))
    jitter_eval_placements: tuple[Placement, ...] = ()
    camera: CameraConfig = CameraConfig()
    objects: tuple[TaskObject, ...] = ()

    def __post_init__(self):
        if len(self.eval_placements) != 10:
            raise ValueError(f"task {self.name}: expected 10 evaluation placements, got {len(self.eval_placements)}")
        if len(self.home_joints) != 16 or len(self.home_arm) != 7:
            raise ValueError(f"task {self.name}: home pose must be 16 joints and a 7-d arm pose")
        if any(not 0 <= d < ACTION_DIM for d in self.residual_dims):
            raise ValueError(f"task {self.name}: residual_dims must be in [0, {ACTION_DIM})")
        if self.jitter_eval_placements and len(self.jitter_eval_placements) != 10:
            raise ValueError(f"task {self.name}: expected 10 jitter evaluation placements, "
                             f"got {len(self.jitter_eval_placements)}")
        names = [o.name for o in self.objects]
        if self.objects and (names[0] != ORIGINAL_OBJECT or len(set(names)) != len(names)):
            raise ValueError(f"task {self.name}: objects must have distinct names, {ORIGINAL_OBJECT!r} first; "
                             f"got {names}")

    @property
    def object_names(self) -> tuple[str, ...]:
        """The ``--object`` names of the task, the original first."""
        return tuple(o.name for o in self.objects) or (ORIGINAL_OBJECT,)

    def check_object(self, name: str) -> str:
        """``name`` if it is one of the task's objects, else a ValueError that lists them in one line."""
        if name in self.object_names:
            return name
        if not self.objects:
            raise ValueError(f"task {self.name} has no object variants: --object must be {ORIGINAL_OBJECT!r}, "
                             f"got {name!r}")
        raise ValueError(f"unknown object {name!r} for task {self.name}; its objects: {', '.join(self.object_names)}")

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
    """A task: objects in the scene, how they are placed, their hidden physics, when the episode is a success,
    and a scripted expert.

    Args:
        config: the task's settings.
        variation: ``"physics"`` or ``"full"`` (:data:`VARIATIONS`): which placement distribution and evaluation
            placements :meth:`sample_condition` and :meth:`eval_conditions` use. Both sample hidden physics.
        object: which of ``config.objects`` the scene holds (:data:`ORIGINAL_OBJECT` by default). Its
            ``physics_range`` / ``nominal_physics``, when given, replace the config's (so ``self.config`` is the
            task's configuration for that object); the task's geometry reads :attr:`object`.
    """

    config: TaskConfig

    def __init__(self, config: TaskConfig, variation: str = "full", object: str = ORIGINAL_OBJECT):
        if variation not in VARIATIONS:
            raise ValueError(f"variation must be one of {', '.join(VARIATIONS)}, got {variation!r}")
        config.check_object(object)
        self.object_name = object
        #: The object's :class:`TaskObject` (None for a task without variants).
        self.object: TaskObject | None = next((o for o in config.objects if o.name == object), None)
        o = self.object
        if o is not None and (o.physics_range is not None or o.nominal_physics is not None):
            config = replace(config, physics_range=o.physics_range or config.physics_range,
                             nominal_physics=o.nominal_physics or config.nominal_physics)
        self.config = config
        self.variation = variation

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
        """Whether the task is achieved in the current state (the environment also fails a broken object)."""

    @abc.abstractmethod
    def expert(self, placement: Placement, physics: Physics | None = None) -> "ExpertPlan":
        """The scripted expert's plan for an episode starting at ``placement`` (privileged knowledge). With
        ``physics`` (privileged too) the plan may adapt its grip to the object; without it, it grips for the
        nominal physics (the demonstration)."""

    def actuators_xml(self) -> str:
        """MJCF ``<actuator>`` content of the task's own actuators (e.g. an ``adhesion`` between stacked objects),
        placed after the hand's 16 servos; the environment drives only those, so a task sets its actuators'
        controls in :meth:`place_objects`. Default: none."""
        return ""

    # ------------------------------------------------------------------------------------------ progress
    def progress(self, model, data) -> Callable[[], float]:
        """Called right after a reset: returns a function of the current state giving the task's progress in
        [0, 1] (privileged state, for reward-quality reports). The default is 1 on success, else 0."""
        return lambda: float(self.success(model, data))

    # ------------------------------------------------------------------------------------------ conditions
    @property
    def nominal_physics(self) -> Physics | None:
        return self.config.nominal_physics

    def sample_placement(self, rng: np.random.Generator) -> Placement:
        rng_range = self.config.jitter_placements if self.variation == "physics" else self.config.train_placements
        return rng_range.sample(self.config.nominal, rng)

    def sample_physics(self, rng: np.random.Generator) -> Physics | None:
        r = self.config.physics_range
        return self.nominal_physics if r is None else r.sample(rng)

    def sample_condition(self, rng: np.random.Generator) -> Condition:
        """A training condition of this task's variation regime: placement, then hidden physics, from ``rng``."""
        p = self.sample_placement(rng)
        return Condition(p, self.sample_physics(rng))

    def eval_placements(self) -> tuple[Placement, ...]:
        """The regime's 10 evaluation placements: the config's ``eval_placements`` (``full``), its
        ``jitter_eval_placements`` (``physics``; by default two rings of 2 and 4 mm around the nominal)."""
        if self.variation == "full":
            return self.config.eval_placements
        if self.config.jitter_eval_placements:
            return self.config.jitter_eval_placements
        n = self.config.nominal
        out = []
        for k in range(10):
            r, a = (0.002, 0.004)[k % 2], 2 * np.pi * k / 10 + 0.3
            out.append(Placement(n.x + r * np.cos(a), n.y + r * np.sin(a), n.yaw))
        return tuple(out)

    def eval_conditions(self) -> tuple[Condition, ...]:
        """The regime's 10 fixed evaluation conditions: evaluation placement k with evaluation physics k
        (:meth:`PhysicsRange.eval_grid`)."""
        r = self.config.physics_range
        phys = r.eval_grid() if r is not None else (self.nominal_physics,) * 10
        return tuple(Condition(p, f) for p, f in zip(self.eval_placements(), phys))

    def jitter(self, placement: Placement, rng: np.random.Generator) -> Placement:
        j = np.asarray(self.config.placement_jitter, dtype=float)
        return Placement.from_array(placement.as_array() + rng.uniform(-j, j))

    # ------------------------------------------------------------------------------------------ hidden physics
    def object_body_id(self, model) -> int:
        from .._mujoco import mujoco

        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.config.object_body)

    def apply_physics(self, model, physics: Physics | None) -> None:
        """Write ``physics`` into ``model`` (object mass, inertia scaled with it, friction of its geoms). The
        environment restores the compiled model's values before every call."""
        if physics is None or not self.config.object_body:
            return
        bid = self.object_body_id(model)
        ratio = physics.mass / float(model.body_mass[bid])
        model.body_mass[bid] *= ratio
        model.body_inertia[bid] *= ratio
        geoms = np.flatnonzero(model.geom_bodyid == bid)
        model.geom_friction[geoms, 0] = physics.friction

    def mark_broken(self, model) -> None:
        """Make a broken object look broken (dark grey) in the camera image."""
        bid = self.object_body_id(model)
        model.geom_rgba[np.flatnonzero(model.geom_bodyid == bid)] = (0.15, 0.15, 0.15, 1.0)

    # ------------------------------------------------------------------------------------------ identity
    def fingerprint(self) -> str:
        """A short hash of what the task's demonstrations depend on: the task's module source, the shared task
        and scene code, the hand model, the configuration and the variation. Demo caches key on it."""
        root = Path(__file__).resolve().parents[1]
        h = hashlib.sha256()
        for f in (inspect.getsourcefile(type(self)), root / "tasks" / "base.py", root / "tasks" / "common.py",
                  root / "tasks" / "geometry.py", root / "envs" / "scene.py", root / "envs" / "dexterous_env.py",
                  root / "robot" / "model.py"):
            if f is not None and Path(f).is_file():
                h.update(Path(f).read_bytes())
        h.update(repr(self.config).encode())
        h.update(self.variation.encode())
        if self.object_name != ORIGINAL_OBJECT:
            h.update(self.object_name.encode())
        return h.hexdigest()[:12]


@dataclass
class ExpertPlan:
    """A scripted expert as keyframes: at time ``times[k]`` (s) the targets are ``actions[k]`` (23-d).

    Targets between keyframes are interpolated linearly (the quaternion by normalised linear interpolation), which
    is what a teleoperator's smooth motion looks like at 10 Hz.
    """

    times: np.ndarray
    actions: np.ndarray

    @classmethod
    def from_keyframes(cls, keys, home_arm, grasp_point, yaw: float = 0.0) -> "ExpertPlan":
        """A plan from keyframes ``(time s, hand joints (16,), target (x, y, z) m or None[, roll rad[, grasp
        point]])``: the wrist pose puts the palm's grasp point (3,) (the keyframe's, else ``grasp_point``) at the
        target, palm down, turned by ``yaw`` and rolled by the keyframe's roll (default 0;
        :func:`~.geometry.wrist_pose_for_grasp`); with no target it is ``home_arm`` (7,)."""
        from .geometry import wrist_pose_for_grasp

        home = np.asarray(home_arm, dtype=float)
        times = np.array([k[0] for k in keys], dtype=float)
        rows = []
        for _, joints, target, *rest in keys:
            roll = rest[0] if rest else 0.0
            point = rest[1] if len(rest) > 1 else grasp_point
            rows.append(np.concatenate([joints, home if target is None
                                        else wrist_pose_for_grasp(target, point, yaw, roll)]))
        return cls(times, np.array(rows))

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
