"""The settings of one online training run (saved as ``config.json`` in the run directory).

Defaults are stated once, here. Encoder paths are stored relative to the run directory, so that a run directory can
be moved with the encoders beside it.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Literal

from ..tasks import DEFAULT_TASK, ORIGINAL_OBJECT, TASK_NAMES, check_object
from .drqv2.config import DrQv2Config
from .features import OPTIONAL_INPUTS, POLICY_INPUTS
from .held_offset.config import HeldOffsetConfig
from .touch_offset.config import TouchOffsetConfig

REWARD_FEATURES = ("image", "tactile", "image+tactile")
ARM_OFFSET_WINDOWS = ("episode", "reach")
VARIATIONS = ("full", "physics")
#: method -> (policy inputs, reward features). ``tavi``: the paper's method (image + tactile + proprio + base
#: inputs, image OT reward); ``avi``: no tactile input to the policy (paper Table I); ``tactile_only``: tactile
#: features for both the policy and the reward; ``image_tactile_reward``: OT reward on image and tactile features
#: concatenated per step.
METHODS = {
    "tavi": (("image", "tactile", "proprio", "base"), "image"),
    "avi": (("image", "proprio", "base"), "image"),
    "tactile_only": (("tactile", "proprio", "base"), "tactile"),
    "image_tactile_reward": (("image", "tactile", "proprio", "base"), "image+tactile"),
}
#: The paper's offline baselines (tavi.baselines): fitted on the task's demonstrations, no online RL; ``tavi run
#: --method tdex|bet`` runs them, ``tavi train`` refuses them.
OFFLINE_METHODS = ("tdex", "bet")
LEARNER_NAMES = ("drqv2", "held_offset", "two_level", "touch_offset", "held_touch")
CONFIG_FILE = "config.json"
ROBOT_MODES = ("auto", "human")
#: Settings that say how a run is carried out, not what it trains: ``--resume`` may give them anew (a run trained
#: on a served robot can continue in process and the other way round), and a checkpoint is not bound to them.
RUN_ONLY = ("steps", "robot", "reset", "success", "robot_timeout", "save_episodes")
#: Settings of earlier versions that moved (a run saved with them is an error that says where they went).
RENAMED = {"agent": "drqv2", "finite_horizon": "drqv2.terminal_at_end (default true)"}


@dataclass
class TrainConfig:
    """The settings of one training run (``config.json``).

    Attributes:
        task: a registered task name.
        steps: env-step budget (whole episodes while the next fits).
        seed: the run's seed (>= 0).
        method: see :data:`METHODS`; sets ``policy_inputs`` and ``reward_features`` unless they are given.
        learner: ``drqv2`` (per-step residual, the paper's), ``held_offset`` (one arm offset per episode from the
            first image), ``two_level`` (held offset on the arm, DrQ-v2 on the fingers), ``touch_offset`` (one
            finger offset per episode from the pads) or ``held_touch`` (held offset on the arm, touch offset on the
            fingers).
        variation: the task's variation regime, ``full`` or ``physics`` (hidden physics only).
        object: the task's object the policy is trained (and evaluated) on (``original``, or one of the task's new
            objects, paper §IV-F: ``tavi.tasks.object_names``). Without ``demo``, the expert demonstration is
            still recorded on the ORIGINAL object, as the paper trains TAVI on a new object with the original
            demonstration.
        camera_shift: the camera moved for training and evaluation, not for the recorded demonstrations (paper
            Table IV): ``none``, ``2cm``, ``2-10cm`` (drawn per episode), ``12cm+rotation``, or
            ``RIGHT,UP,FORWARD[,YAW]`` (m in the camera's frame, deg) — :func:`tavi.tasks.camera.parse_camera_shift`.
            The simulation's only (refused with ``robot``).
        image_encoder, tactile_encoder: encoder files (relative paths: to the run directory once saved).
        policy_inputs: blocks of the policy input (None: the method's), a subset of image, tactile, proprio, base,
            start.
        reward_features: features the OT reward matches (None: the method's).
        episode_frames, expert_frames: the last N episode frames are matched against the last K expert frames.
        reward_reg: entropic regularisation of the OT plan (relative to the cost's maximum).
        reward_scale_episodes: the reward scale is set from the mean |return| of this many first episodes.
        image_size: observation image size (px).
        video_every: a training video every N episodes (0: none).
        residual_dims: action dims the residual may change (None: the task's offset mask).
        arm_offset_window: arm offsets on every step (``episode``) or through the demo's reach and grasp (``reach``).
        torch_threads: intra-op threads (0: torch's default).
        robot: None (the simulated robot in this process) or ``tcp://HOST:PORT``, a robot server
            (``tavi robot serve --sim`` or a rig's own, docs/robot.md).
        reset: ``auto`` (the robot resets the scene: simulation) or ``human`` (the operator is asked to).
        success: ``auto`` (the robot's success test: simulation) or ``human`` (the operator labels each episode).
        robot_timeout: seconds a served robot has to answer each request; past it the run stops, checkpointed
            after its last complete episode (continue with ``--resume``).
        save_episodes: save every training episode as a tavi-demo file ``episodes/NNNNNN.h5`` in the run.
        demo: the demonstration(s) (:mod:`tavi.data.training`: a tavi-demo file, a directory of them, a
            tavi-aligned file or a LeRobot v3 dataset directory); the first is the one the base policy replays, the
            OT reward matches and the normalisation statistics come from. None: the scripted expert's, recorded at
            the start of the run and saved as the run's ``demo.h5``. Relative paths: to the run directory once
            saved (:func:`tavi.data.training.config_path`).
    """

    task: str = DEFAULT_TASK
    steps: int = 10_000
    seed: int = 0
    method: Literal["tavi", "avi", "tactile_only", "image_tactile_reward", "tdex", "bet"] = "tavi"
    learner: Literal["drqv2", "held_offset", "two_level", "touch_offset", "held_touch"] = "held_touch"
    variation: Literal["full", "physics"] = "full"
    object: str = ORIGINAL_OBJECT
    camera_shift: str = "none"
    image_encoder: str | None = None
    tactile_encoder: str | None = None
    policy_inputs: tuple[str, ...] | None = None
    reward_features: Literal["image", "tactile", "image+tactile"] | None = None
    episode_frames: int | None = 10
    expert_frames: int | None = 1
    reward_reg: float = 0.05
    reward_scale_episodes: int = 5
    image_size: int = 84
    video_every: int = 25
    residual_dims: tuple[int, ...] | None = None
    arm_offset_window: Literal["episode", "reach"] = "reach"
    torch_threads: int = 1
    robot: str | None = None
    reset: Literal["auto", "human"] = "auto"
    success: Literal["auto", "human"] = "auto"
    robot_timeout: float = 10.0
    save_episodes: bool = True
    demo: str | None = None
    drqv2: DrQv2Config = field(default_factory=DrQv2Config)
    held_offset: HeldOffsetConfig = field(default_factory=HeldOffsetConfig)
    touch_offset: TouchOffsetConfig = field(default_factory=TouchOffsetConfig)

    def __post_init__(self):
        if self.task not in TASK_NAMES:
            raise ValueError(f"unknown task {self.task!r}; known tasks: {', '.join(TASK_NAMES)}")
        if self.method not in tuple(METHODS) + OFFLINE_METHODS:
            raise ValueError(f"method must be one of {tuple(METHODS) + OFFLINE_METHODS}, got {self.method!r}")
        if self.learner not in LEARNER_NAMES:
            raise ValueError(f"learner must be one of {LEARNER_NAMES}, got {self.learner!r}")
        if self.variation not in VARIATIONS:
            raise ValueError(f"variation must be one of {VARIATIONS}, got {self.variation!r}")
        check_object(self.task, self.object)
        from ..tasks.camera import parse_camera_shift

        if not parse_camera_shift(self.camera_shift).is_none and self.robot is not None:
            raise ValueError(f"camera_shift {self.camera_shift}: moves the simulated camera; the robot at "
                             f"{self.robot} has its own (give no robot, or move that camera)")
        if self.policy_inputs is not None:
            self.policy_inputs = tuple(self.policy_inputs)
        inputs, allowed = self.inputs, POLICY_INPUTS + OPTIONAL_INPUTS
        if not inputs or set(inputs) - set(allowed) or len(set(inputs)) != len(inputs):
            raise ValueError(f"policy inputs must be a non-empty subset of {allowed}, got {inputs}")
        if self.method == "avi" and "tactile" in inputs:
            raise ValueError("method avi has no tactile policy input; drop tactile from policy_inputs")
        if self.method == "avi" and self.learner == "held_offset":
            raise ValueError("method avi removes the tactile policy input, but the held_offset learner uses no policy "
                             "input (its offset depends on the first image only): it would act as method tavi; use "
                             "--learner drqv2 or two_level")
        if self.method == "tactile_only" and {"image", "start"} & set(inputs):
            raise ValueError("method tactile_only has no image policy input; drop image/start from policy_inputs")
        if self.reward not in REWARD_FEATURES:
            raise ValueError(f"reward_features must be one of {REWARD_FEATURES}, got {self.reward!r}")
        if self.method == "tactile_only" and self.reward != "tactile":
            raise ValueError("method tactile_only rewards tactile features only (reward_features tactile)")
        for name in ("steps", "image_size", "reward_scale_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("seed", "video_every", "torch_threads"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("episode_frames", "expert_frames"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1 (or None: all frames), got {getattr(self, name)}")
        if not self.reward_reg > 0:
            raise ValueError(f"reward_reg must be > 0, got {self.reward_reg}")
        if self.arm_offset_window not in ARM_OFFSET_WINDOWS:
            raise ValueError(f"arm_offset_window must be one of {ARM_OFFSET_WINDOWS}, got {self.arm_offset_window!r}")
        if self.residual_dims is not None:
            self.residual_dims = tuple(int(d) for d in self.residual_dims)
            if not self.residual_dims or any(not 0 <= d < 22 for d in self.residual_dims):
                raise ValueError(f"residual_dims must be action dims in [0, 22), got {self.residual_dims}")
        if self.robot is not None and not (isinstance(self.robot, str) and self.robot.startswith("tcp://")
                                           and len(self.robot) > len("tcp://")):
            raise ValueError(f"robot must be tcp://HOST:PORT (or None: the simulation in this process), "
                             f"got {self.robot!r}")
        for name in ("reset", "success"):
            if getattr(self, name) not in ROBOT_MODES:
                raise ValueError(f"{name} must be one of {ROBOT_MODES}, got {getattr(self, name)!r}")
        if not self.robot_timeout > 0:
            raise ValueError(f"robot_timeout must be > 0 s, got {self.robot_timeout}")
        if isinstance(self.drqv2, dict):
            self.drqv2 = DrQv2Config(**self.drqv2)
        if isinstance(self.held_offset, dict):
            self.held_offset = HeldOffsetConfig(**self.held_offset)
        if isinstance(self.touch_offset, dict):
            self.touch_offset = TouchOffsetConfig(**self.touch_offset)

    @property
    def inputs(self) -> tuple[str, ...]:
        """The policy inputs: ``policy_inputs``, or the method's."""
        default = METHODS.get(self.method, METHODS["tavi"])[0]  # offline methods: the observations TAVI sees
        return default if self.policy_inputs is None else tuple(self.policy_inputs)

    @property
    def reward(self) -> str:
        """The reward features: ``reward_features``, or the method's."""
        return METHODS.get(self.method, METHODS["tavi"])[1] if self.reward_features is None else self.reward_features

    @property
    def needs_image_encoder(self) -> bool:
        return "image" in self.reward.split("+") or bool({"image", "start"} & set(self.inputs))

    def check_files(self, base: str | os.PathLike | None = None) -> None:
        """An image encoder is given where the inputs or reward need one, and the encoder files exist (relative
        paths against ``base``)."""
        if self.needs_image_encoder and not self.image_encoder:
            raise ValueError("an image encoder (path) is required for image policy inputs or an image reward")
        for name in ("image_encoder", "tactile_encoder"):
            p = getattr(self, name)
            if p and not resolve(p, base).is_file():
                raise ValueError(f"{name}: encoder file not found: {resolve(p, base)}")
        if self.demo and not resolve(self.demo, base).exists():
            raise ValueError(f"demo: no such demonstration file or directory: {resolve(self.demo, base)}")

    def trained_settings(self) -> dict:
        """:meth:`to_dict` without the :data:`RUN_ONLY` settings: what a checkpoint and ``--resume`` must agree
        on."""
        return {k: v for k, v in self.to_dict().items() if k not in RUN_ONLY}

    def to_dict(self) -> dict:
        d = asdict(self)
        d["policy_inputs"] = list(self.inputs)
        d["reward_features"] = self.reward
        d["residual_dims"] = None if self.residual_dims is None else list(self.residual_dims)
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> "TrainConfig":
        """Settings from a dict (a saved ``config.json``): unknown or removed settings are errors naming
        ``source``."""
        if not isinstance(d, dict):
            raise ValueError(f"{source}: expected a JSON object of training settings")
        d = dict(d)
        for key, sub in (("drqv2", DrQv2Config), ("held_offset", HeldOffsetConfig),
                         ("touch_offset", TouchOffsetConfig)):
            part = d.get(key, {})
            if not isinstance(part, dict):
                raise ValueError(f"{source}: {key} must be an object of settings")
            unknown = set(part) - {f.name for f in fields(sub)}
            if unknown:
                raise ValueError(f"{source}: unknown or removed {key} settings {sorted(unknown)} (this version's "
                                 f"settings: {', '.join(f.name for f in fields(sub))})")
            try:
                d[key] = sub(**part)
            except (TypeError, ValueError) as e:
                raise ValueError(f"{source}: {e}") from None
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            hints = [f"{k} is now {RENAMED[k]}" for k in sorted(unknown) if k in RENAMED]
            raise ValueError(f"{source}: unknown or removed training settings {sorted(unknown)}"
                             + (f" ({'; '.join(hints)})" if hints else ""))
        try:
            return cls(**d)
        except TypeError as e:
            raise ValueError(f"{source}: {e}") from None


def resolve(path: str | os.PathLike, base: str | os.PathLike | None) -> Path:
    """``path`` as given if absolute (or no base), else relative to ``base``."""
    p = Path(path)
    return p if p.is_absolute() or base is None else Path(os.path.normpath(Path(base) / p))


def relative_to_run(path: str | None, run_dir: str | os.PathLike) -> str | None:
    """``path`` (relative to the working directory or absolute) relative to ``run_dir``."""
    if not path:
        return path
    return os.path.relpath(Path(path).resolve(), Path(run_dir).resolve())
