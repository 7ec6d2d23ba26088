"""Procedural MJCF of the tactile Allegro hand on a Cartesian wrist.

The hand is built from primitives (boxes and capsules) sized like the Allegro V3 collision model, with the real
link offsets, joint axes and joint limits (:mod:`tavi.robot.allegro`). Each of the 15 tactile pads
(:mod:`tavi.robot.tactile`) is a MuJoCo ``touch_grid`` sensor: a site below the pad surface whose -z axis looks
out of the pad, with a 4x4 angular window.

The wrist stands in for the arm's Cartesian end-effector controller: the hand root is a free body with gravity
compensation, welded to a mocap body ``wrist_target``. Writing the mocap pose commands the palm pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import allegro
from .tactile import PADS, SENSOR_PREFIX, PadSpec

#: Palm-down orientation of the hand root: palm (+x) facing down, fingers along world +x.
PALM_DOWN_QUAT = (0.7071068, 0.0, 0.7071068, 0.0)

LINK_HALF_X = 0.0098  # palmar-dorsal half thickness of a phalanx
LINK_HALF_Y = 0.01375  # lateral half width of a phalanx
TIP_RADIUS = 0.012
PAD_SITE_DEPTH = 0.015  # depth of a flat pad's sensor site below the pad face
TIP_TILT_DEG = 40.0
TIP_FOV_DEG = 70.0
FOV_MARGIN = 1.1  # touch_grid drops contacts exactly on the window rim

#: Collision boxes (half length along z) of each link; tips add a capsule.
_LINK_HALF_Z = {
    "finger": {"base": 0.0082, "proximal": 0.027, "medial": 0.0192, "distal": 0.007},
    "thumb": {"base": 0.0089, "proximal": 0.0089, "medial": 0.0257, "distal": 0.011},
}
_TIP_CAPSULE = {"finger": (0.014, 0.0227), "thumb": (0.022, 0.0383)}
_LINKS = ("base", "proximal", "medial", "distal")


@dataclass(frozen=True)
class HandConfig:
    """Physical parameters of the simulated hand."""

    actuator: allegro.ActuatorParams = field(default_factory=allegro.ActuatorParams)
    friction: float = 1.0
    density: float = 800.0
    weld_solref: tuple[float, float] = (0.01, 1.0)
    weld_solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    #: Joint-limit constraint: as stiff as the 2 ms step allows (time constant 2 dt, critically damped) and at full
    #: impedance from the first 0.001 rad of violation. With MuJoCo's defaults (0.02 s; 0.9-0.95) the limits are softer
    #: than the wrist weld and the table's contacts, so a hand pushed into the table or swung hard had its fingers
    #: bent far past their limits (docs/robot.md, "Joint limits").
    limit_solref: tuple[float, float] = (0.004, 1.0)
    limit_solimp: tuple[float, float, float] = (0.999, 0.9999, 0.001)


@dataclass(frozen=True)
class ArmConfig:
    """The simulated arm's Cartesian controller (the wrist), as :class:`~tavi.envs.TaviEnv` steps it.

    Within each control period the wrist target (the mocap body that the hand root is welded to) moves from where it
    is towards the commanded palm pose along the straight line (position) and the shortest rotation (orientation),
    at most ``max_wrist_speed`` (m/s) and ``max_wrist_turn_rate`` (rad/s): a command further away is reached over
    several periods, as a real arm's controller limits its tool-centre-point speed (an xArm's is at most 1 m/s).
    Both motions are scaled by one factor, so a capped step still moves along the commanded path. The defaults are
    well above the scripted experts' largest per-step motion (docs/robot.md, "Joint limits"), which the caps
    therefore never touch; they stop the 6-8 m/s palm jumps of random or diverging actions.
    """

    max_wrist_speed: float = 1.0
    max_wrist_turn_rate: float = 2 * math.pi

    def __post_init__(self):
        for name, unit in (("max_wrist_speed", "m/s"), ("max_wrist_turn_rate", "rad/s")):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"ArmConfig.{name} must be a positive finite number ({unit}), got {v!r}")


def _f(v) -> str:
    return " ".join(f"{x:.6g}" for x in np.atleast_1d(v))


def _pad_xml(pad: PadSpec, kind: str) -> tuple[str, str]:
    """Site and visual marker for one pad (inside its link body) and its sensor element."""
    sname = SENSOR_PREFIX + pad.name
    if pad.kind == "flat":
        h = PAD_SITE_DEPTH
        fov_x = math.degrees(math.atan(FOV_MARGIN * pad.half_length / h))
        fov_y = math.degrees(math.atan(FOV_MARGIN * pad.half_width / h))
        site = (
            f'<site name="{sname}" pos="{_f([LINK_HALF_X - h, 0, pad.center])}" xyaxes="0 0 1 0 1 0" '
            f'size="0.001" group="4"/>'
            f'<geom name="pad_{pad.name}" type="box" class="pad" '
            f'pos="{_f([LINK_HALF_X + 0.0006, 0, pad.center])}" size="{_f([0.0006, pad.half_width, pad.half_length])}"/>'
        )
    else:
        t = math.radians(TIP_TILT_DEG)
        fov_x = fov_y = TIP_FOV_DEG
        site = (
            f'<site name="{sname}" pos="{_f([0, 0, pad.center])}" '
            f'xyaxes="{_f([-math.sin(t), 0, math.cos(t), 0, 1, 0])}" size="0.001" group="4"/>'
        )
    sensor = (
        f'<plugin name="{sname}" plugin="mujoco.sensor.touch_grid" objtype="site" objname="{sname}">'
        f'<config key="nchannel" value="3"/><config key="size" value="4 4"/>'
        f'<config key="fov" value="{fov_x:.4f} {fov_y:.4f}"/><config key="gamma" value="0"/></plugin>'
    )
    return site, sensor


def _finger_xml(finger: str, sensors: list[str]) -> str:
    kind = "thumb" if finger == "thumb" else "finger"
    prefix = allegro.FINGER_PREFIX[finger]
    base_pos, base_quat = allegro.FINGER_BASE[finger]
    offsets = allegro.FINGER_OFFSETS[finger]
    axes = allegro.FINGER_AXES[finger]
    first = allegro.FINGERS.index(finger) * 4
    ranges = allegro.JOINT_RANGES[first : first + 4]
    pads = {p.link: [] for p in PADS}
    for p in PADS:
        if p.finger == finger:
            pads.setdefault(p.link, []).append(p)

    opening, closing = [], []
    pos, quat = base_pos, base_quat
    for j, link in enumerate(_LINKS):
        body = f"{prefix}_{link}"
        # gravcomp: the real hand's controller compensates gravity on its links.
        attrs = f'name="{body}" gravcomp="1" pos="{_f(pos)}"' + (f' quat="{_f(quat)}"' if quat is not None else "")
        hz = _LINK_HALF_Z[kind][link]
        parts = [
            f"<body {attrs}>",
            f'<joint name="{prefix}j{j}" axis="{_f(axes[j])}" range="{_f(ranges[j])}"/>',
            f'<geom name="{body}_geom" type="box" size="{_f([LINK_HALF_X, LINK_HALF_Y, hz])}" pos="0 0 {hz:.6g}"/>',
        ]
        if link == "distal":
            z0, z1 = _TIP_CAPSULE[kind]
            parts.append(
                f'<geom name="{prefix}_tip_geom" type="capsule" size="{TIP_RADIUS}" fromto="0 0 {z0} 0 0 {z1}" '
                f'class="tip"/>'
            )
            parts.append(f'<site name="{prefix}_tip" pos="{_f(offsets[3])}" size="0.002" group="4"/>')
        for pad in pads.get(link, []):
            site, sensor = _pad_xml(pad, kind)
            parts.append(site)
            sensors.append(sensor)
        opening.append("".join(parts))
        closing.append("</body>")
        pos, quat = offsets[j], None
    return "".join(opening) + "".join(reversed(closing))


@dataclass(frozen=True)
class HandMJCF:
    """Pieces of MJCF that a scene inserts into its sections."""

    default: str
    worldbody: str
    actuator: str
    sensor: str
    equality: str
    contact: str


def hand_mjcf(home_pos, home_quat=PALM_DOWN_QUAT, config: HandConfig | None = None) -> HandMJCF:
    """Build the hand, wrist, tactile sensors and actuators.

    Args:
        home_pos: initial palm (hand root) position in the world, metres.
        home_quat: initial palm orientation (w, x, y, z).
        config: physical parameters.
    """
    cfg = config or HandConfig()
    act = cfg.actuator
    sensors: list[str] = []
    fingers = "".join(_finger_xml(f, sensors) for f in allegro.FINGERS)
    default = (
        f'<default class="hand">'
        f'<joint armature="{act.armature}" damping="{act.damping}" limited="true" '
        f'solreflimit="{_f(cfg.limit_solref)}" solimplimit="{_f(cfg.limit_solimp)}"/>'
        f'<geom density="{cfg.density}" friction="{cfg.friction} 0.01 0.001" condim="4" rgba="0.15 0.15 0.17 1"/>'
        f'<position kp="{act.kp}" kv="{act.kv}" forcerange="{-act.force_limit} {act.force_limit}" forcelimited="true"/>'
        f'<default class="tip"><geom rgba="0.85 0.85 0.82 1"/></default>'
        f'<default class="pad"><geom contype="0" conaffinity="0" group="1" density="0" rgba="0.2 0.75 0.35 1"/>'
        f"</default></default>"
    )
    palm = (
        f'<body name="wrist_target" mocap="true" pos="{_f(home_pos)}" quat="{_f(home_quat)}"/>'
        f'<body name="hand_root" pos="{_f(home_pos)}" quat="{_f(home_quat)}" childclass="hand" gravcomp="1">'
        f'<freejoint name="hand_root"/>'
        f'<geom name="palm_geom" type="box" size="0.0204 0.0565 0.0475" pos="-0.0093 0 -0.0475"/>'
        f'<site name="palm_center" pos="0.0111 0 -0.0475" size="0.002" group="4"/>'
        f"{fingers}</body>"
    )
    actuators = "".join(
        f'<position name="act_{name}" joint="{name}" class="hand" ctrlrange="{_f(allegro.JOINT_RANGES[i])}"/>'
        for i, name in enumerate(allegro.JOINT_NAMES)
    )
    equality = (
        f'<weld name="wrist" body1="wrist_target" body2="hand_root" solref="{_f(cfg.weld_solref)}" '
        f'solimp="{_f(cfg.weld_solimp)}"/>'
    )
    # The thumb's proximal link sits inside the palm's collision box (as on the real hand's meshes, whose MuJoCo
    # model excludes the same pair); without this the two are pressed together permanently.
    contact = '<exclude body1="hand_root" body2="th_proximal"/>'
    return HandMJCF(default=default, worldbody=palm, actuator=actuators, sensor="".join(sensors), equality=equality,
                    contact=contact)
