"""The Gymnasium environment: a task's scene with the tactile Allegro hand, stepped at 10 Hz.

Observation (a dict):

============== ====================== =====================================================================
key            shape / dtype          meaning
============== ====================== =====================================================================
``image``      (H, W, 3) uint8        RGB image of the fixed ``front`` camera
``tactile``    (15, 4, 4, 3) float32  taxel forces in newtons, pad frames (:mod:`tavi.robot.tactile`)
``hand_joints``(16,) float32          measured joint angles (rad), paper order
``arm_pose``   (7,) float32           palm position (m) and unit quaternion (w, x, y, z), world frame
============== ====================== =====================================================================

Action: 23 absolute targets in the paper's order: hand joints 0-15 (index, middle, ring, thumb; rad), then the
palm position (m) and orientation quaternion (w, x, y, z). Joint targets beyond the limits and positions outside
the workspace are clipped, the quaternion is normalised. A NaN, infinite or wrongly shaped action raises
``ValueError``. The wrist target moves linearly (position) and by normalised interpolation (orientation) from where
it is towards the new one over the 0.1 s control period, as an arm's Cartesian controller would, at most at the
speeds of the env's :class:`~tavi.robot.model.ArmConfig` (1 m/s, 2π rad/s): a farther palm command is reached over
several control periods (:attr:`TaviEnv.wrist_capped_steps` counts the periods in which the cap bound).

The environment gives no reward of its own (``reward`` is always 0): TAVI computes its reward from images, by
optimal transport against the expert demonstration. ``info["success"]`` tells whether the task is achieved.
Episodes are truncated after the task's ``episode_length`` steps and never terminate early.

Conditions and hidden physics. Each episode starts from a :class:`~tavi.tasks.Condition`: the object's placement
and its hidden physics (mass, friction, the normal force at which it breaks). ``reset(options={"condition": c})``
uses ``c``; ``reset(options={"placement": p})`` uses ``p`` with the task's nominal physics (the demonstration's);
with neither, the task samples a condition of its variation regime from the episode's seed. The hidden values are
not in the observation or the info: only the privileged attribute :attr:`TaviEnv.condition` holds them (for
experts and evaluation). If the hand presses the object harder than its ``break_force`` (total normal force of the
hand on the object, sampled every 20 ms and averaged over the 0.1 s control period: a sustained squeeze, not an
impact), the object breaks: it turns dark grey and the episode fails (``info["broken"]``).
"""

from __future__ import annotations

from typing import Any, Callable

import dataclasses
import math

import gymnasium as gym
import numpy as np

from .._mujoco import mujoco
from ..robot import allegro
from ..robot.model import ArmConfig
from ..robot.tactile import TACTILE_SHAPE, read_tactile, sensor_addresses
from ..tasks import DEFAULT_TASK, ORIGINAL_OBJECT, Condition, Placement, Task, make_task
from ..tasks.base import ACTION_DIM
from ..tasks.camera import CameraShift, parse_camera_shift
from ..tasks.common import hand_contact_force
from .scene import CONTROL_HZ, SUBSTEPS, CameraConfig, build_model

#: Workspace of the palm position target (m), world frame: rows x, y, z; columns low, high.
WORKSPACE = np.array([[-0.30, 0.40], [-0.35, 0.35], [0.02, 0.45]])
_CHUNKS = 5  # wrist target interpolation points per control period


def _action_bounds() -> tuple[np.ndarray, np.ndarray]:
    low = np.concatenate([allegro.JOINT_LOW, WORKSPACE[:, 0], -np.ones(4)]).astype(np.float32)
    high = np.concatenate([allegro.JOINT_HIGH, WORKSPACE[:, 1], np.ones(4)]).astype(np.float32)
    return low, high


def validate_action(action, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Check and clip a 23-d action; returns float64 targets with a unit quaternion."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"action must be 23 numbers, got {type(action).__name__}: {e}") from None
    if a.shape != (ACTION_DIM,):
        raise ValueError(f"action must have shape ({ACTION_DIM},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.flatnonzero(~np.isfinite(a)).tolist()
        raise ValueError(f"action has NaN or infinite values at dims {bad}")
    out = a.copy()
    out[:19] = np.clip(a[:19], low[:19], high[:19])
    # Normalise the quaternion by its largest component first: the squares of a finite but huge quaternion (1e200)
    # overflow to inf, its "unit" version became 0, the wrist target NaN, and MuJoCo silently reset the simulation.
    q = out[19:]
    with np.errstate(over="ignore"):
        n = np.linalg.norm(q)
    if n < 1e-6:
        raise ValueError("action quaternion (dims 19-22) has zero norm")
    if not np.isfinite(n):
        q = q / np.max(np.abs(q))
        n = np.linalg.norm(q)
    out[19:] = q / n
    return out


def capped_wrist_target(p0: np.ndarray, q0: np.ndarray, p1: np.ndarray, q1: np.ndarray, max_step: float,
                        max_turn: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Where the wrist gets in one control period when it may move at most ``max_step`` (m) and turn at most
    ``max_turn`` (rad), from pose ``(p0, q0)`` towards ``(p1, q1)`` (positions (3,) m, unit quaternions (4,) w, x, y,
    z). Returns None when the command is within both caps (the wrist reaches it), else the pose a fraction
    ``f = min(max_step / distance, max_turn / angle)`` of the way, by position and by rotation alike."""
    dist = float(np.linalg.norm(p1 - p0))
    rotvec = np.zeros(3)
    mujoco.mju_subQuat(rotvec, np.ascontiguousarray(q1, dtype=np.float64), np.ascontiguousarray(q0, dtype=np.float64))
    angle = float(np.linalg.norm(rotvec))  # q0 * exp(rotvec) = q1, the short way
    if dist <= max_step and angle <= max_turn:
        return None
    f = min(max_step / dist if dist > max_step else 1.0, max_turn / angle if angle > max_turn else 1.0)
    q = np.array(q0, dtype=np.float64)
    mujoco.mju_quatIntegrate(q, rotvec, f)
    return p0 + f * (p1 - p0), q


class TaviEnv(gym.Env):
    """Simulated tactile Allegro hand on a Cartesian wrist, doing one of the paper's tasks.

    Args:
        task: task name or a :class:`~tavi.tasks.Task`.
        variation: variation regime (``"physics"`` or ``"full"``) when ``task`` is a name.
        object: one of the task's objects (``tavi.tasks.object_names``) when ``task`` is a name; default the
            original (``gym.make("tavi/PegInsertion-v0", object="square")``).
        image_size: side of the square observation image (pixels).
        render_image: if False the ``image`` observation is all zeros (faster, for scripted evaluation).
        render_mode: ``"rgb_array"`` to make :meth:`render` return frames of ``render_size`` pixels.
        render_size: side of the frames returned by :meth:`render` (videos).
        camera_shift: a move of the camera away from the task's pose (:class:`~tavi.tasks.camera.CameraShift` or
            its text, e.g. ``"2cm"``; paper Table IV), set at every reset; :attr:`camera` stays the task's
            calibration, :attr:`view_camera` is where the camera is this episode.
        camera_seed: seeds a per-episode shift's draws: each reset's draw depends only on it, the reset's seed
            and the requested placement (so a resumed run, or an evaluation, sees the same moves again).
        arm: the wrist's speed caps (:class:`~tavi.robot.model.ArmConfig`); default ``ArmConfig()``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        task: str | Task = DEFAULT_TASK,
        image_size: int = 84,
        variation: str = "full",
        render_image: bool = True,
        render_mode: str | None = None,
        render_size: int = 256,
        object: str | None = None,
        camera_shift: "CameraShift | str | None" = None,
        camera_seed: int = 0,
        arm: ArmConfig | None = None,
    ):
        if arm is not None and not isinstance(arm, ArmConfig):
            raise ValueError(f"arm must be a tavi.robot.ArmConfig, got {type(arm).__name__}")
        #: The wrist's speed caps.
        self.arm: ArmConfig = arm or ArmConfig()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not isinstance(image_size, int) or not 16 <= image_size <= 1024:
            raise ValueError(f"image_size must be an integer in [16, 1024], got {image_size!r}")
        if object is not None and not isinstance(task, str):
            raise ValueError("object: give it with a task name (a Task instance already holds its object)")
        self.task: Task = make_task(task, variation=variation, object=object or ORIGINAL_OBJECT) \
            if isinstance(task, str) else task
        self.config = self.task.config
        self.image_size = image_size
        self.render_image = render_image
        self.render_mode = render_mode
        self.render_size = render_size
        size = max(image_size, render_size)
        cam: CameraConfig = dataclasses.replace(self.config.camera, width=size, height=size)
        self.camera = cam  # the camera's calibration (a real robot's env supplies its own)
        self.camera_shift = parse_camera_shift(camera_shift or "none")
        self.camera_seed = int(camera_seed)
        #: Where the camera is this episode (the calibration moved by :attr:`camera_shift`).
        self.view_camera = cam
        self.model = build_model(self.task, cam)
        self._camera_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "front")
        self.data = mujoco.MjData(self.model)
        self._tactile_adr = sensor_addresses(self.model)
        first = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, allegro.JOINT_NAMES[0])
        self._hand_qadr = int(self.model.jnt_qposadr[first])
        self._hand_vadr = int(self.model.jnt_dofadr[first])
        self._root = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "hand_root")
        # The compiled model's values that hidden physics and breaking change, restored at every reset.
        self._model0 = {k: getattr(self.model, k).copy()
                        for k in ("body_mass", "body_inertia", "geom_friction", "geom_rgba", "geom_size",
                                 "geom_contype", "geom_conaffinity")}
        self._object = self.task.object_body_id(self.model) if self.config.object_body else -1
        self._renderer: mujoco.Renderer | None = None
        self._video_renderer: mujoco.Renderer | None = None
        self._low, self._high = _action_bounds()
        self.action_space = gym.spaces.Box(self._low, self._high, dtype=np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "image": gym.spaces.Box(0, 255, (image_size, image_size, 3), dtype=np.uint8),
                "tactile": gym.spaces.Box(-np.inf, np.inf, TACTILE_SHAPE, dtype=np.float32),
                "hand_joints": gym.spaces.Box(-np.pi, np.pi, (16,), dtype=np.float32),
                "arm_pose": gym.spaces.Box(-np.inf, np.inf, (7,), dtype=np.float32),
            }
        )
        self._substep_hook: Callable[["TaviEnv"], None] | None = None
        self.placement: Placement = self.config.nominal
        self.requested_placement: Placement = self.config.nominal
        #: Privileged: the episode's condition (placement requested and hidden physics). Not for policies.
        self.condition: Condition = Condition(self.config.nominal, self.task.nominal_physics)
        self.broken = False
        #: Privileged: the hand's total normal force on the object (N), averaged over the last control period.
        self.grip_force = 0.0
        self._break_force = math.inf
        self._step = 0
        self._target = np.zeros(ACTION_DIM)
        #: Control periods of this episode in which the wrist cap bound (the wrist target fell short of the command).
        self.wrist_capped_steps = 0

    # ----------------------------------------------------------------------------------------------- reset/step
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if options.get("condition") is not None:
            cond = options["condition"]
            if not isinstance(cond, Condition):
                raise ValueError(f"reset option 'condition' must be a tavi.tasks.Condition, got {type(cond).__name__}")
        elif options.get("placement") is not None:
            p = options["placement"]
            cond = Condition(p if isinstance(p, Placement) else Placement.from_array(p), self.task.nominal_physics)
        else:
            cond = self.task.sample_condition(self.np_random)
        self.condition = cond
        requested = cond.placement
        self.requested_placement = requested
        self.placement = self.task.jitter(requested, self.np_random)
        m, d = self.model, self.data
        for k, v in self._model0.items():
            getattr(m, k)[:] = v
        self.task.apply_physics(m, cond.physics)
        mujoco.mj_setConst(m, d)  # derived constants (inverse weights, subtree masses) follow the new masses
        self.broken = False
        self.grip_force = 0.0
        self._break_force = cond.physics.break_force if cond.physics is not None else math.inf
        mujoco.mj_resetData(m, d)
        home_arm = np.asarray(self.config.home_arm, dtype=float)
        home_arm[3:] /= np.linalg.norm(home_arm[3:])
        d.mocap_pos[0], d.mocap_quat[0] = home_arm[:3], home_arm[3:]
        d.qpos[:3], d.qpos[3:7] = home_arm[:3], home_arm[3:]
        d.qpos[self._hand_qadr : self._hand_qadr + 16] = self.config.home_joints
        d.ctrl[:16] = self.config.home_joints
        self.task.place_objects(m, d, self.placement)
        if not self.camera_shift.is_none:
            self._move_camera(seed, requested)
        mujoco.mj_forward(m, d)
        self._target = np.concatenate([self.config.home_joints, home_arm])
        self._step = 0
        self.wrist_capped_steps = 0
        return self._observation(), self._info()

    def _move_camera(self, seed: int | None, requested: Placement) -> None:
        """Put the camera where :attr:`camera_shift` moves it for this episode."""
        if seed is None:
            rng = self.np_random
        else:  # a function of the camera seed, the episode seed and the requested placement only
            bits = np.asarray([requested.x, requested.y, requested.yaw], np.float64).view(np.uint64).tolist()
            rng = np.random.default_rng([self.camera_seed, int(seed), *bits])
        self.view_camera = self.camera_shift.apply(self.camera, rng)
        self.model.cam_pos[self._camera_id] = self.view_camera.pos
        self.model.cam_quat[self._camera_id] = self.view_camera.quat()

    def step(self, action):
        target = validate_action(action, self._low, self._high)
        m, d = self.model, self.data
        d.ctrl[:16] = target[:16]
        p0, q0 = d.mocap_pos[0].copy(), d.mocap_quat[0].copy()
        p1 = target[16:19]
        q1 = target[19:] if np.dot(q0, target[19:]) >= 0 else -target[19:]
        capped = capped_wrist_target(p0, q0, p1, q1, self.arm.max_wrist_speed / CONTROL_HZ,
                                     self.arm.max_wrist_turn_rate / CONTROL_HZ)
        if capped is not None:
            p1, q1 = capped
            self.wrist_capped_steps += 1
        per_chunk = SUBSTEPS // _CHUNKS
        sensor_bit = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        hook = self._substep_hook
        grip = 0.0
        for c in range(_CHUNKS):
            w = (c + 1) / _CHUNKS
            d.mocap_pos[0] = (1 - w) * p0 + w * p1
            q = (1 - w) * q0 + w * q1
            d.mocap_quat[0] = q / np.linalg.norm(q)
            if hook is not None:  # one substep at a time, sensors on: same physics, observable in between
                for _ in range(per_chunk):
                    mujoco.mj_step(m, d)
                    hook(self)
            else:
                # Tactile sensors only matter at the end of the control period: skip them on the inner substeps.
                m.opt.disableflags |= sensor_bit
                mujoco.mj_step(m, d, nstep=per_chunk if c < _CHUNKS - 1 else per_chunk - 1)
                m.opt.disableflags &= ~sensor_bit
                if c == _CHUNKS - 1:
                    mujoco.mj_step(m, d)
            grip += self._grip_now()
        self.grip_force = grip / _CHUNKS
        if not self.broken and self.grip_force > self._break_force:
            self.broken = True
            self.task.mark_broken(m)
        self._target = target
        self._step += 1
        truncated = self._step >= self.config.episode_length
        return self._observation(), 0.0, False, truncated, self._info()

    def _grip_now(self) -> float:
        if self._object < 0:
            return 0.0
        return hand_contact_force(self.model, self.data, self._object)[0]

    # ----------------------------------------------------------------------------------------------- observation
    def _observation(self) -> dict[str, np.ndarray]:
        if self.render_image:
            image = self.camera_image()
        else:
            image = np.zeros((self.image_size, self.image_size, 3), dtype=np.uint8)
        return {
            "image": image,
            "tactile": self.read_tactile(),
            "hand_joints": self.read_hand_joints(),
            "arm_pose": self.read_arm_pose(),
        }

    def _info(self) -> dict[str, Any]:
        return {
            "success": bool(not self.broken and self.task.success(self.model, self.data)),
            "broken": self.broken,
            "placement": self.placement,
            "requested_placement": self.requested_placement,
            "step": self._step,
            "time": self._step / CONTROL_HZ,
        }

    def _render_camera(self, size: int, video: bool) -> np.ndarray:
        attr = "_video_renderer" if video else "_renderer"
        r = getattr(self, attr)
        if r is None:
            r = mujoco.Renderer(self.model, size, size)
            setattr(self, attr, r)
        r.update_scene(self.data, "front")
        return r.render()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self._render_camera(self.render_size, video=True)

    def set_substep_hook(self, hook: Callable[["TaviEnv"], None] | None) -> None:
        """Call ``hook(env)`` after every physics substep (2 ms) of :meth:`step`, e.g. to record sensor streams at
        their own rates. The physics are the same with or without a hook; stepping is slower with one."""
        self._substep_hook = hook

    def read_tactile(self) -> np.ndarray:
        """The current tactile reading, (15, 4, 4, 3) float32 newtons."""
        return read_tactile(self.model, self.data, self._tactile_adr)

    def read_hand_joints(self) -> np.ndarray:
        return self.data.qpos[self._hand_qadr : self._hand_qadr + 16].astype(np.float32)

    def read_arm_pose(self) -> np.ndarray:
        return np.concatenate([self.data.xpos[self._root], self.data.xquat[self._root]]).astype(np.float32)

    def camera_image(self) -> np.ndarray:
        """Render the ``front`` camera now at the observation resolution."""
        return self._render_camera(self.image_size, video=False)

    @property
    def target(self) -> np.ndarray:
        """The last executed (clipped, normalised) action."""
        return self._target.copy()

    def close(self):
        for attr in ("_renderer", "_video_renderer"):
            r = getattr(self, attr)
            if r is not None:
                r.close()
                setattr(self, attr, None)
