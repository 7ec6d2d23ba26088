"""The robot interface: what the trainer and the evaluation talk to, whether the hand is simulated or real.

A :class:`Robot` observes (camera image, tactile pads, hand joints, arm pose, each with its own timestamp) and takes
commands (the 23-d absolute target of the paper's action space, executed over one control period). Three
implementations exist: :class:`SimRobot` (the MuJoCo simulation, :class:`~tavi.envs.TaviEnv`),
:class:`~tavi.envs.remote.RemoteRobot` (any robot served over ZeroMQ, e.g. a real rig's own server) and
:class:`~tavi.envs.safety.SafeRobot` (the safety layer, which wraps any of them).

:class:`RobotEnv` turns a robot and a task into the Gymnasium-style ``reset``/``step`` that the trainer and the
evaluation use (the same observation dict and ``info["success"]`` as :class:`~tavi.envs.TaviEnv`). Every robot goes
through the safety layer there. Scene resets and success labels come from the robot (simulation: automatic) or from
the operator on the terminal (``reset="human"``, ``success="human"``).
"""

from __future__ import annotations

import logging
import sys
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol, TextIO, runtime_checkable

import gymnasium as gym
import numpy as np

from ..io import InputError
from ..robot import allegro
from ..robot.tactile import TACTILE_SHAPE
from ..tasks import Condition, Physics, Placement, Task, make_task
from ..tasks.base import ACTION_DIM
from ..tasks.camera import parse_camera_shift
from .scene import CONTROL_HZ, CameraConfig

logger = logging.getLogger(__name__)


class RobotError(RuntimeError):
    """The robot (or its server) failed to do what was asked."""


class RobotTimeout(RobotError):
    """The robot did not answer within the timeout (a networked robot's server stopped or hung).

    A trainer catches it to checkpoint the last complete episode and stop cleanly."""


@dataclass(frozen=True)
class Observation:
    """One observation of the robot, each stream stamped with the robot's clock (s) at which it was measured.

    Attributes:
        image: (H, W, 3) uint8 RGB image of the fixed camera.
        tactile: (15, 4, 4, 3) float32 taxel forces in newtons (normal, shear x, shear y) per pad.
        hand_joints: (16,) float32 measured joint angles (rad), paper order.
        arm_pose: (7,) float32 palm position (m) and unit quaternion (w, x, y, z), world frame.
        image_time, tactile_time, hand_joints_time, arm_pose_time: timestamps (s) of the streams.
    """

    image: np.ndarray
    tactile: np.ndarray
    hand_joints: np.ndarray
    arm_pose: np.ndarray
    image_time: float = 0.0
    tactile_time: float = 0.0
    hand_joints_time: float = 0.0
    arm_pose_time: float = 0.0

    STREAMS = ("image", "tactile", "hand_joints", "arm_pose")

    def as_dict(self) -> dict[str, np.ndarray]:
        """The env's observation dict (``image``, ``tactile``, ``hand_joints``, ``arm_pose``)."""
        return {k: getattr(self, k) for k in self.STREAMS}

    def check(self, image_size: tuple[int, int]) -> None:
        """Raise :class:`RobotError` naming the stream unless every stream has its documented shape and dtype."""
        expected = {"image": ((*image_size, 3), np.uint8), "tactile": (TACTILE_SHAPE, np.float32),
                    "hand_joints": ((16,), np.float32), "arm_pose": ((7,), np.float32)}
        for k, (shape, dtype) in expected.items():
            v = getattr(self, k)
            if not isinstance(v, np.ndarray) or v.shape != tuple(shape) or v.dtype != dtype:
                got = f"{v.dtype} {v.shape}" if isinstance(v, np.ndarray) else type(v).__name__
                raise RobotError(f"observation {k}: expected {np.dtype(dtype)} {tuple(shape)}, got {got}")


@dataclass(frozen=True)
class RobotInfo:
    """What a robot is: its name, camera, control rate, command bounds and what it can do by itself.

    Attributes:
        name: free text (``sim:peg_insertion``, a rig's name).
        image_size: (height, width) of :attr:`Observation.image`, pixels.
        control_hz: command rate (Hz); one :meth:`Robot.command` executes over ``1 / control_hz`` s.
        action_low, action_high: (23,) bounds of the command (rad, m, quaternion components).
        home_action: (23,) the target :meth:`Robot.home` goes to.
        can_reset_scene: :meth:`Robot.reset_scene` works (simulation); otherwise an operator resets the scene.
        can_detect_success: :meth:`Robot.success` answers (simulation); otherwise an operator labels success.
        camera: the camera's calibration (:class:`~tavi.envs.scene.CameraConfig` fields), if known.
    """

    name: str
    image_size: tuple[int, int]
    control_hz: float
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    home_action: tuple[float, ...]
    can_reset_scene: bool = False
    can_detect_success: bool = False
    camera: dict | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "RobotInfo":
        try:
            info = cls(**{**d, "image_size": tuple(d["image_size"]), "action_low": tuple(d["action_low"]),
                          "action_high": tuple(d["action_high"]), "home_action": tuple(d["home_action"])})
        except (KeyError, TypeError) as e:
            raise RobotError(f"robot info: {e}") from None
        for f in ("action_low", "action_high", "home_action"):
            if len(getattr(info, f)) != ACTION_DIM:
                raise RobotError(f"robot info {f}: expected {ACTION_DIM} numbers, got {len(getattr(info, f))}")
        return info


@runtime_checkable
class Robot(Protocol):
    """The hand, its arm and its sensors.

    ``command`` takes the paper's 23-d absolute target (hand joints 0-15 rad, palm position m, palm quaternion
    w x y z) and returns when its control period is over. ``reset_scene`` and ``success`` work only where
    :attr:`RobotInfo.can_reset_scene` / :attr:`RobotInfo.can_detect_success` say so (elsewhere they raise
    :class:`RobotError`). Every method may raise :class:`RobotTimeout`.
    """

    @property
    def info(self) -> RobotInfo: ...

    def observe(self) -> Observation: ...

    def command(self, action: np.ndarray) -> None: ...

    def home(self) -> None: ...

    def reset_scene(self, seed: int | None, placement: Placement | None) -> tuple[Placement, Placement]:
        """Reset the scene with the object at ``placement`` (None: drawn from the task's training distribution
        with ``seed``); returns (actual placement, requested placement). A simulated robot also takes a keyword
        ``physics`` (:class:`~tavi.tasks.Physics`, the episode's hidden physics; without it the task's nominal
        physics, or drawn with ``seed`` when ``placement`` is None too)."""
        ...

    def success(self) -> bool: ...

    def close(self) -> None: ...


# ------------------------------------------------------------------------------------------------------ simulation
class SimRobot:
    """The simulated hand (:class:`~tavi.envs.TaviEnv`) behind the :class:`Robot` protocol.

    Timestamps are the simulation time (s since the last scene reset). ``home()`` moves the targets to the task's
    home pose over ``home_steps`` control periods, as a rig's homing motion would. ``variation`` is the task's
    variation regime when ``task`` is a name (it decides the conditions drawn when a reset names none).
    """

    def __init__(self, task: str | Task, image_size: int = 84, render_image: bool = True,
                 render_size: int = 256, home_steps: int = 10, variation: str = "full", camera_shift=None,
                 camera_seed: int = 0):
        from .dexterous_env import TaviEnv

        self.env = TaviEnv(task, image_size=image_size, render_image=render_image, render_mode="rgb_array",
                           render_size=render_size, variation=variation, camera_shift=camera_shift,
                           camera_seed=camera_seed)
        self.home_steps = home_steps
        cfg = self.env.config
        home = np.concatenate([cfg.home_joints, cfg.home_arm]).astype(float)
        home[19:] /= np.linalg.norm(home[19:])
        cam = self.env.camera
        self._info = RobotInfo(
            name=f"sim:{cfg.name}", image_size=(image_size, image_size), control_hz=float(CONTROL_HZ),
            action_low=tuple(map(float, self.env.action_space.low)),
            action_high=tuple(map(float, self.env.action_space.high)),
            home_action=tuple(map(float, home)), can_reset_scene=True, can_detect_success=True,
            camera={"width": image_size, "height": image_size, "pos": list(cam.pos), "target": list(cam.target),
                    "fovy": cam.fovy},
        )
        self._obs: dict | None = None  # the scene is reset at first use, in the thread that uses the robot

    @property
    def info(self) -> RobotInfo:
        return self._info

    @property
    def task(self) -> Task:
        return self.env.task

    def _current(self) -> dict:
        if self._obs is None:  # rendering needs an EGL context, current in one thread only: made on first use
            self._obs, _ = self.env.reset(seed=0)
        return self._obs

    def observe(self) -> Observation:
        o = self._current()
        t = float(self.env.data.time)
        return Observation(o["image"], o["tactile"], o["hand_joints"], o["arm_pose"], t, t, t, t)

    def command(self, action) -> None:
        self._current()
        self._obs, *_ = self.env.step(action)

    def home(self) -> None:
        self._current()
        start, home = self.env.target, np.asarray(self._info.home_action)
        q1 = home[19:] if np.dot(start[19:], home[19:]) >= 0 else -home[19:]
        for k in range(1, self.home_steps + 1):
            w = k / self.home_steps
            a = (1 - w) * start + w * home
            a[19:] = (1 - w) * start[19:] + w * q1
            self.command(a)

    def reset_scene(self, seed: int | None, placement: Placement | None,
                    physics: Physics | None = None) -> tuple[Placement, Placement]:
        if physics is not None:
            if placement is None:
                raise ValueError("reset_scene: physics given without a placement")
            options = {"condition": Condition(placement, physics)}
        else:
            options = {"placement": placement}
        self._obs, info = self.env.reset(seed=seed, options=options)
        return info["placement"], info["requested_placement"]

    @property
    def condition(self) -> Condition:
        """Privileged: the episode's condition (requested placement, hidden physics), as ``TaviEnv.condition``."""
        return self.env.condition

    def success(self) -> bool:
        """The task's success test, False once the object broke (as ``TaviEnv``'s ``info["success"]``)."""
        return bool(not self.env.broken and self.env.task.success(self.env.model, self.env.data))

    def broken(self) -> bool:
        """Whether the object broke this episode (hidden physics: squeezed above its break force)."""
        return bool(self.env.broken)

    def video_frame(self) -> np.ndarray:
        """A frame of the camera at the video resolution (``render_size``)."""
        return self.env.render()

    def close(self) -> None:
        self.env.close()


# ------------------------------------------------------------------------------------------------- the Gym-style env
@dataclass
class Operator:
    """The person at the robot: prompts on ``output``, answers read from ``input`` (injectable for tests)."""

    input: TextIO = field(default_factory=lambda: sys.stdin)
    output: TextIO = field(default_factory=lambda: sys.stderr)

    def _ask(self, prompt: str) -> str:
        self.output.write(prompt)
        self.output.flush()
        line = self.input.readline()
        if line == "":
            raise RobotError("operator input ended (no answer to the prompt)")
        return line.strip()

    def reset_scene(self, task: str, placement: Placement, episode: int) -> None:
        self._ask(f"[episode {episode}] reset the {task} scene: object at x={placement.x:.3f} m, "
                  f"y={placement.y:.3f} m, yaw={np.degrees(placement.yaw):.0f} deg; press Enter when done: ")

    def label_success(self, episode: int) -> bool:
        while True:
            a = self._ask(f"[episode {episode}] success? [y/n]: ").lower()
            if a in ("y", "yes"):
                return True
            if a in ("n", "no"):
                return False
            self.output.write("please answer y or n\n")


class RobotEnv(gym.Env):
    """A task on any :class:`Robot`, with the interface of :class:`~tavi.envs.TaviEnv`.

    Observations are the dict of :meth:`Observation.as_dict`; ``reward`` is 0 (TAVI's reward is computed from the
    images); episodes are truncated after the task's ``episode_length`` steps, or early when the safety layer stops
    the robot (``info["safety_stop"]`` names why). ``info`` holds ``success``, ``placement``,
    ``requested_placement``, ``step``, ``time``, ``safety`` (this episode's :class:`~tavi.envs.safety.SafetyRecord`
    as a dict) and ``broken`` (whether the object broke; asked of a robot that can tell, at the last step only).

    ``reset(seed=, options=)`` takes ``{"condition": c}`` (placement and hidden physics, sent to a robot that can
    reset its scene; a human reset sets the placement only), ``{"placement": p}`` (the task's nominal physics) or
    neither (the robot draws a condition with ``seed``; a human reset draws the placement). :attr:`condition` is
    the episode's condition as far as it is known (``physics`` None where it is not: a real scene, or a remote
    robot that drew it).

    Args:
        robot: the robot; it is wrapped in a :class:`~tavi.envs.safety.SafeRobot` with ``limits`` (always on).
        task: task name or :class:`~tavi.tasks.Task` (episode length, placements, success test).
        reset: ``"auto"`` (the robot resets the scene, simulation) or ``"human"`` (the hand goes home and the
            operator is asked to put the object at the episode's placement).
        success: ``"auto"`` (the robot's success test at every step) or ``"human"`` (the operator answers y/n at
            the end of each episode; before the last step ``info["success"]`` is False).
        operator: where prompts go and answers come from (default: the terminal).
        limits: the safety limits (default :class:`~tavi.envs.safety.SafetyLimits`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(self, robot: Robot, task: str | Task, reset: str = "auto", success: str = "auto",
                 operator: Operator | None = None, limits=None):
        from .safety import SafeRobot, SafetyLimits

        if reset not in ("auto", "human"):
            raise InputError(f"reset must be 'auto' or 'human', got {reset!r}")
        if success not in ("auto", "human"):
            raise InputError(f"success must be 'auto' or 'human', got {success!r}")
        self.robot = robot if isinstance(robot, SafeRobot) else SafeRobot(robot, limits or SafetyLimits())
        info = self.robot.info
        if reset == "auto" and not info.can_reset_scene:
            raise InputError(f"robot {info.name} cannot reset the scene by itself: use reset='human'")
        if success == "auto" and not info.can_detect_success:
            raise InputError(f"robot {info.name} cannot detect success by itself: use success='human'")
        self.task: Task = make_task(task) if isinstance(task, str) else task
        self.config = self.task.config
        self.reset_mode, self.success_mode = reset, success
        self.operator = operator or Operator()
        self.render_mode = "rgb_array"
        h, w = info.image_size
        if h != w:
            raise InputError(f"robot {info.name}: image must be square, got {h}x{w}")
        self.image_size = h
        self.camera: CameraConfig | None = None
        if info.camera:
            try:
                self.camera = CameraConfig(**{**info.camera, "pos": tuple(info.camera["pos"]),
                                              "target": tuple(info.camera["target"])})
            except (KeyError, TypeError) as e:
                raise InputError(f"robot {info.name}: camera calibration: expected width, height, pos, target, "
                                 f"fovy ({e})") from None
        low = np.asarray(info.action_low, dtype=np.float32)
        high = np.asarray(info.action_high, dtype=np.float32)
        self.action_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.observation_space = gym.spaces.Dict({
            "image": gym.spaces.Box(0, 255, (h, w, 3), dtype=np.uint8),
            "tactile": gym.spaces.Box(-np.inf, np.inf, TACTILE_SHAPE, dtype=np.float32),
            "hand_joints": gym.spaces.Box(-np.pi, np.pi, (allegro.NUM_HAND_JOINTS,), dtype=np.float32),
            "arm_pose": gym.spaces.Box(-np.inf, np.inf, (7,), dtype=np.float32),
        })
        self.placement: Placement = self.config.nominal
        self.requested_placement: Placement = self.config.nominal
        #: The episode's condition (privileged, for experts and evaluation); physics None where unknown.
        self.condition: Condition = Condition(self.config.nominal, self.task.nominal_physics)
        self.episode = -1
        self._step = 0
        self._obs: Observation | None = None
        self._success = False
        self._broken = False

    @property
    def safety(self):
        """This episode's :class:`~tavi.envs.safety.SafetyRecord`."""
        return self.robot.record

    @property
    def target(self) -> np.ndarray:
        """The last executed target (after the safety layer), (23,) float64."""
        return self.robot.target

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        cond, p = options.get("condition"), options.get("placement")
        physics = None
        if cond is not None:
            if not isinstance(cond, Condition):
                raise ValueError(f"reset option 'condition' must be a tavi.tasks.Condition, got {type(cond).__name__}")
            requested, physics = cond.placement, cond.physics
        else:
            requested = None if p is None else (p if isinstance(p, Placement) else Placement.from_array(p))
        self.episode += 1
        self.robot.start_episode()
        if self.reset_mode == "auto":
            if physics is not None:
                self.placement, self.requested_placement = self.robot.reset_scene(seed, requested, physics=physics)
            else:
                self.placement, self.requested_placement = self.robot.reset_scene(seed, requested)
            known = getattr(self.robot.robot, "condition", None)  # a simulation in this process tells it
            if isinstance(known, Condition):
                self.condition = known
            elif cond is not None:
                self.condition = cond
            else:
                self.condition = Condition(self.requested_placement,
                                           self.task.nominal_physics if requested is not None else None)
        else:
            self.robot.home()
            if requested is None:
                requested = self.task.sample_placement(self.np_random)
            self.operator.reset_scene(self.config.name, requested, self.episode)
            logger.info("episode %d: the operator reset the scene for placement %s", self.episode, requested)
            self.placement = self.requested_placement = requested
            self.condition = Condition(requested, None)  # the real object's physics is not known
        self._broken = False
        self._step = 0
        self._obs = self.robot.observe()
        self.robot.sync_target(self._obs)  # the rate limit starts from the state the episode starts in
        self._obs.check(self.robot.info.image_size)
        self._success = self.robot.success() if self.success_mode == "auto" else False
        return self._obs.as_dict(), self._info()

    def step(self, action):
        if self._obs is None:
            raise RobotError("step() before reset()")
        self.robot.command(action)
        self._step += 1
        self._obs = self.robot.observe()
        self._obs.check(self.robot.info.image_size)
        truncated = self._step >= self.config.episode_length or self.robot.stopped is not None
        if self.success_mode == "auto":
            self._success = self.robot.success()
            broken = getattr(self.robot.robot, "broken", None)
            if truncated and broken is not None:
                self._broken = bool(broken())
        elif truncated:
            self._success = self.operator.label_success(self.episode)
            logger.info("episode %d: the operator labelled it a %s", self.episode,
                        "success" if self._success else "failure")
        info = self._info()
        if self.robot.stopped is not None:
            info["safety_stop"] = self.robot.stopped
        return self._obs.as_dict(), 0.0, False, truncated, info

    def _info(self) -> dict[str, Any]:
        return {"success": bool(self._success), "placement": self.placement,
                "requested_placement": self.requested_placement, "step": self._step,
                "time": self._step / self.robot.info.control_hz, "safety": self.robot.record.to_dict(),
                "broken": self._broken}

    def render(self):
        frame = getattr(self.robot.robot, "video_frame", None)
        image = frame() if frame is not None else None
        if image is None and self._obs is not None:
            image = self._obs.image
        return image

    def close(self):
        self.robot.close()


def make_robot(spec: str, task: str | Task, image_size: int = 84, timeout: float = 10.0) -> Robot:
    """A robot from a command-line spec: ``sim`` (the simulated ``task``) or ``tcp://HOST:PORT`` (a server)."""
    if spec == "sim":
        return SimRobot(task, image_size=image_size)
    if spec.startswith("tcp://"):
        from .remote import RemoteRobot

        return RemoteRobot(spec, timeout=timeout)
    raise InputError(f"--robot: expected 'sim' or tcp://HOST:PORT, got {spec!r}")


def make_env(task: str | Task, *, variation: str = "full", image_size: int = 84, robot: str | None = None,
             reset: str = "auto", success: str = "auto", render_image: bool = True, timeout: float = 10.0,
             operator: Operator | None = None, limits=None, camera_shift=None, camera_seed: int = 0) -> RobotEnv:
    """The env every trainer and evaluation acts in: ``task`` on a robot, through the safety layer.

    Args:
        task: task name (in the ``variation`` regime) or a :class:`~tavi.tasks.Task`.
        image_size: side of the observation image (px); a served robot must serve this size.
        robot: None or ``"sim"``: the simulated robot in this process (:class:`SimRobot`); ``tcp://HOST:PORT``: a
            robot server (:class:`~tavi.envs.remote.RemoteRobot`, e.g. ``tavi robot serve --sim`` or a rig's own).
        reset, success: ``"auto"`` (the robot does it: simulation) or ``"human"`` (the operator, on the terminal).
        render_image: False: a simulated robot in this process skips rendering (all-zero images), for policies
            that need none.
        timeout: seconds a served robot has to answer each request (past it: :class:`RobotTimeout`).
        operator, limits: see :class:`RobotEnv`.
        camera_shift, camera_seed: the simulated camera moved away from the task's pose (:class:`TaviEnv`; paper
            Table IV); a served robot's camera is its own, so a shift with ``robot`` is refused.

    A served simulation of another task, or with another image size, is refused (:class:`~tavi.io.InputError`).
    """
    task_obj = make_task(task, variation=variation) if isinstance(task, str) else task
    name = task_obj.config.name
    shift = parse_camera_shift(camera_shift or "none")
    if robot is None or robot == "sim":
        r = SimRobot(task_obj, image_size=image_size, render_image=render_image, camera_shift=shift,
                     camera_seed=camera_seed)
    elif not shift.is_none:
        raise InputError(f"--camera-shift {shift.name}: moves the simulated camera; the robot at {robot} has its own "
                         "(move it there)")
    elif isinstance(robot, str) and robot.startswith("tcp://"):
        from .remote import RemoteRobot

        r = RemoteRobot(robot, timeout=timeout)
        info = r.info
        problem = None
        if info.name.startswith("sim:") and info.name != f"sim:{name}":
            problem = f"serves {info.name}, not the task {name}"
        elif render_image and tuple(info.image_size) != (image_size, image_size):
            h, w = info.image_size
            problem = f"serves {h}x{w} images, the run needs {image_size}x{image_size}"
        if problem:
            r.close()
            raise InputError(f"--robot {robot}: the robot {problem}")
    else:
        raise InputError(f"--robot: expected tcp://HOST:PORT (or nothing: the simulation in this process), "
                         f"got {robot!r}")
    try:
        return RobotEnv(r, task_obj, reset=reset, success=success, operator=operator, limits=limits)
    except BaseException:
        r.close()
        raise
