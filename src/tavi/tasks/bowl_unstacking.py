"""Bowl unstacking (paper §IV-A): lift the top bowl off a stack of two and set it down on the table beside it.

The bowls are concave, so each is built from convex pieces: a square foot, a floor and a ring of tilted wall
slabs. The top bowl stands in the lower bowl on its foot, and the two cling: a light adhesion between the lower
bowl's floor and whatever rests on it (a MuJoCo ``adhesion`` actuator, a stand-in for the suction and friction of
nested real bowls) holds the top bowl down with :data:`CLING` newtons, so lifting it needs a pinch whose friction
carries its weight plus the cling. The pads feel that load as shear.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._mujoco import mujoco
from .base import (GRAVITY, ORIGINAL_OBJECT, ExpertPlan, Physics, PhysicsRange, Placement, PlacementRange, Task,
                   TaskConfig, TaskObject)
from .camera import CameraConfig
from .common import ring_offsets, touches_hand
from .geometry import mat_to_quat, rot_z, wrist_pose_for_grasp
from .registry import register_task

# ---------------------------------------------------------------------------------------------- the bowls
#: Outer radius (m) of the wall at its foot and at the rim, the flared wall's height, the rim collar's height (a
#: vertical band at the top, where the bowl is gripped) and the wall's thickness, slabs per ring.
R_FOOT = 0.025
R_RIM = 0.036
WALL_HEIGHT = 0.024
COLLAR_HEIGHT = 0.016
WALL_THICKNESS = 0.004
N_SLABS = 12
#: Foot (a square box, half side and height) and floor thickness (m). A bowl's frame is at the bottom of its foot.
FOOT_HALF = 0.016
FOOT_HEIGHT = 0.024
FLOOR_HALF = 0.017
FLOOR_THICKNESS = 0.006
#: Height of the top bowl's frame above the lower bowl's: it stands on its foot on the lower bowl's floor.
STACK_OFFSET = FOOT_HEIGHT + FLOOR_THICKNESS
RIM_HEIGHT = FOOT_HEIGHT + WALL_HEIGHT + COLLAR_HEIGHT  # rim above a bowl's frame
LOWER_MASS = 0.3
#: N; the adhesion that holds the top bowl on the lower bowl's floor (acts within 3 mm of contact).
CLING = 1.5
#: m; the adhesion acts on contacts within this distance of the floor. MuJoCo makes a contact active within its
#: margin (the geom's ``gap`` did not change that here), so the floor's collision box is this much thinner than
#: the floor and the top bowl rests at :data:`STACK_OFFSET`.
CLING_MARGIN = 0.002
_SLOPE = np.arctan2(R_RIM - R_FOOT, WALL_HEIGHT)  # the wall's angle from vertical (rad)

TOP_RGBA = "0.25 0.55 0.85 1"
LOWER_RGBA = "0.9 0.9 0.85 1"
#: A cracked bowl's friction: it can no longer be carried, and slips out of the pinch wherever it cracked.
BROKEN_FRICTION = 0.05


@dataclass(frozen=True)
class BowlObject(TaskObject):
    """A top bowl (paper §IV-F's new objects): its wall's shape and its colour; the hidden physics of
    :class:`TaskObject`. The lower bowl is always the original's; every top bowl stands on the same foot on its
    floor (so the cling is the same) and must clear the lower bowl's rim collar (inner radius
    ``R_RIM - WALL_THICKNESS``).

    Attributes:
        r_foot, r_rim: outer radius (m) of the wall at its foot and at the rim.
        wall_height: the flared wall's height (m); the rim collar above it is :data:`COLLAR_HEIGHT` high.
        rgba: colour.
        grasp_shift: (x, z) m: where this bowl's near collar is, from the original's (x, world frame; z its
            height). The scripted expert's pinch follows it; the original demonstration knows nothing of it.
        squeeze_shift: rad along :data:`SQUEEZE_DIRECTION` (the middle MCP): how much further (+) or less far the
            middle finger turns to touch this bowl's collar than the original's; the expert's pinch adds it.
    """

    r_foot: float = R_FOOT
    r_rim: float = R_RIM
    wall_height: float = WALL_HEIGHT
    rgba: str = TOP_RGBA
    grasp_shift: tuple[float, float] = (0.0, 0.0)
    squeeze_shift: float = 0.0

    @property
    def rim_height(self) -> float:
        """m; the rim above the bowl's frame (the bottom of its foot)."""
        return FOOT_HEIGHT + self.wall_height + COLLAR_HEIGHT


_LOWER = BowlObject("lower", rgba=LOWER_RGBA)


def _bowl_geoms(prefix: str, bowl: BowlObject, mass: float, priority: int, floor_body: str | None = None) -> str:
    """Geoms of one bowl (in its frame); with ``floor_body`` the floor is a welded child body of that name.
    ``priority``: contact priority (the higher one's friction is that of a contact)."""
    rgba, r_foot, r_rim, wall_height = bowl.rgba, bowl.r_foot, bowl.r_rim, bowl.wall_height
    slope = np.arctan2(r_rim - r_foot, wall_height)  # the wall's angle from vertical (rad)
    slab_len = wall_height / np.cos(slope)
    half_chord = r_rim * np.tan(np.pi / N_SLABS) + 0.001
    slab_mass = 0.3 * mass / N_SLABS
    common = f'friction="1 0.01 0.001" condim="4" priority="{priority}"'
    parts = [
        f'<geom name="{prefix}_foot" type="box" size="{FOOT_HALF} {FOOT_HALF} {FOOT_HEIGHT / 2}" '
        f'pos="0 0 {FOOT_HEIGHT / 2}" mass="{0.2 * mass:.5f}" rgba="{rgba}" {common}/>'
    ]
    for k in range(N_SLABS):
        a = 2 * np.pi * k / N_SLABS
        r_c = r_rim - WALL_THICKNESS / 2
        parts.append(
            f'<geom name="{prefix}_collar{k}" type="box" size="{WALL_THICKNESS / 2} {half_chord:.5f} {COLLAR_HEIGHT / 2}" '
            f'pos="{r_c * np.cos(a):.5f} {r_c * np.sin(a):.5f} {FOOT_HEIGHT + wall_height + COLLAR_HEIGHT / 2:.5f}" '
            f'euler="0 0 {a:.5f}" mass="{0.3 * mass / N_SLABS:.5f}" rgba="{rgba}" {common}/>'
        )
        r_mid = (r_foot + r_rim) / 2 - WALL_THICKNESS / 2 / np.cos(slope)
        R = rot_z(a) @ np.array([[np.cos(slope), 0, np.sin(slope)], [0, 1, 0], [-np.sin(slope), 0, np.cos(slope)]])
        q = mat_to_quat(R)
        pos = (r_mid * np.cos(a), r_mid * np.sin(a), FOOT_HEIGHT + wall_height / 2)
        parts.append(
            f'<geom name="{prefix}_wall{k}" type="box" size="{WALL_THICKNESS / 2} {half_chord:.5f} {slab_len / 2:.5f}" '
            f'pos="{pos[0]:.5f} {pos[1]:.5f} {pos[2]:.5f}" quat="{q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {q[3]:.6f}" '
            f'mass="{slab_mass:.5f}" rgba="{rgba}" {common}/>'
        )
    thick = FLOOR_THICKNESS - (CLING_MARGIN if floor_body else 0.0)
    floor = (
        f'<geom name="{prefix}_floor" type="box" size="{FLOOR_HALF} {FLOOR_HALF} {thick / 2:.5f}" '
        f'pos="0 0 {FOOT_HEIGHT + thick / 2:.5f}" mass="{0.2 * mass:.5f}" rgba="{rgba}" {common}'
    )
    disk = (f'<geom type="cylinder" size="{r_foot - 0.002} {FLOOR_THICKNESS / 2 - 0.0005}" '
            f'pos="0 0 {FOOT_HEIGHT + FLOOR_THICKNESS / 2}" contype="0" conaffinity="0" mass="0" rgba="{rgba}"/>')
    if floor_body is None:
        parts.append(floor + "/>")
        parts.append(disk)
    else:
        parts.append(f'<body name="{floor_body}">{floor} margin="{CLING_MARGIN}"/>{disk}</body>')
    return "".join(parts)


def _is_shard(model, geom: int) -> bool:
    """Whether a top-bowl geom is part of its wall or rim collar (what a cracked bowl loses)."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(geom)) or ""
    return name.startswith(("bowl_wall", "bowl_collar"))


# ---------------------------------------------------------------------------------------------- the expert
# A two-finger pinch of the top bowl's near (−x) wall: the middle fingertip inside, the thumb tip outside, above
# the lower bowl's rim; index and ring finger stay straight, clear above the rim.
_STRAIGHT = [0.0, 0.0, 0.0, 0.0]
_MIDDLE_OPEN = [0.0, 0.9, 0.2, 0.3]
_MIDDLE_TOUCH = [0.0, 1.12, 0.2, 0.3]
_THUMB_OPEN = [1.396, 1.0, 0.3, 0.2]  # back and low: clear of the rim while the hand comes down
_THUMB = [1.396, 1.0, 0.6, 0.2]  # against the collar: the backstop the middle finger presses the bowl onto
OPEN = np.array(_STRAIGHT + _MIDDLE_OPEN + _STRAIGHT + _THUMB_OPEN)
BACKSTOP = np.array(_STRAIGHT + _MIDDLE_OPEN + _STRAIGHT + _THUMB)
#: The squeeze direction in joint space (16,): the middle MCP (dim 5) presses the bowl onto the thumb.
SQUEEZE_DIRECTION = np.zeros(16)
SQUEEZE_DIRECTION[5] = 1.0
GRASP_POINT = np.array([0.112, 0.0, 0.008])  # palm frame: midway between the middle and thumb tips
GRASP_HEIGHT = STACK_OFFSET + RIM_HEIGHT - 0.008  # world z of the pinch on the top bowl's collar
TEST_LIFT = 0.012
CARRY_HEIGHT = 0.16
PLACE_SHIFT = (0.0, 0.125)  # where the bowl is set down, from the stack (m)
RETRACT_HEIGHT = 0.34
NOMINAL_SQUEEZE = 0.0


def closed_pose(squeeze: float = NOMINAL_SQUEEZE) -> np.ndarray:
    """The pinch across the collar: the middle finger ``squeeze`` rad past where it touches the bowl."""
    return np.array(_STRAIGHT + _MIDDLE_TOUCH + _STRAIGHT + _THUMB) + squeeze * SQUEEZE_DIRECTION


class BowlUnstacking(Task):
    grip_direction = SQUEEZE_DIRECTION

    def objects_xml(self) -> str:
        return (
            f'<body name="lower_bowl"><freejoint name="lower_bowl"/>'
            f'{_bowl_geoms("lower", _LOWER, LOWER_MASS, 1, floor_body="lower_floor")}</body>'
            f'<body name="bowl"><freejoint name="bowl"/>'
            f'{_bowl_geoms("bowl", self.bowl, 0.1, 2)}</body>'
        )

    @property
    def bowl(self) -> BowlObject:
        """The top bowl this task instance holds (:data:`OBJECTS`; ``--object``)."""
        return self.object or OBJECTS[0]  # a config built without objects: the original

    def actuators_xml(self) -> str:
        return f'<adhesion name="cling" body="lower_floor" ctrlrange="0 1" gain="{CLING}"/>'

    def mark_broken(self, model) -> None:
        """A cracked bowl falls apart: its wall and rim collar are gone (neither drawn nor colliding), and what is
        left, its foot and floor, turns dark grey with its friction down to :data:`BROKEN_FRICTION`. It slips out
        of the pinch wherever it cracked (a pinch can hold a bowl by its collar, not only by friction), so the final frames
        never show an upright bowl beside the stack for a cracked one, whatever its colour."""
        super().mark_broken(model)
        geoms = np.flatnonzero(model.geom_bodyid == self.object_body_id(model))
        model.geom_friction[geoms, 0] = BROKEN_FRICTION
        shards = [g for g in geoms if _is_shard(model, g)]
        model.geom_rgba[shards, 3] = 0.0
        model.geom_contype[shards] = 0
        model.geom_conaffinity[shards] = 0

    def _adr(self, model, joint: str) -> int:
        return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)])

    def place_objects(self, model, data, placement: Placement) -> None:
        q = (np.cos(placement.yaw / 2), 0.0, 0.0, np.sin(placement.yaw / 2))
        for joint, z in (("lower_bowl", 0.0), ("bowl", STACK_OFFSET)):
            a = self._adr(model, joint)
            data.qpos[a : a + 3] = (placement.x, placement.y, z)
            data.qpos[a + 3 : a + 7] = q
        data.ctrl[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "cling")] = 1.0

    def success(self, model, data) -> bool:
        top = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "bowl")
        low = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "lower_bowl")
        p, pl = data.xpos[top], data.xpos[low]
        upright = data.xmat[top].reshape(3, 3)[2, 2] > 0.9
        on_table = abs(p[2]) < 0.005
        apart = np.hypot(p[0] - pl[0], p[1] - pl[1]) > R_RIM + self.bowl.r_rim
        return bool(upright and on_table and apart and not touches_hand(model, data, top))

    def expert(self, placement: Placement, physics: Physics | None = None) -> ExpertPlan:
        """Reach over the top bowl's near rim, put the thumb outside its wall and the middle finger inside, squeeze,
        lift (slowly at first: the cling lets go), carry it beside the stack, set it down, let go and retract.

        The squeeze is :func:`squeeze_for` the nominal physics with :data:`DEMO_MARGIN` (the demonstration's), or
        with ``physics`` the one for that bowl (privileged)."""
        sq = squeeze_for(self.config.nominal_physics, DEMO_MARGIN) if physics is None else squeeze_for(physics)
        return self._plan(placement, sq)

    def _plan(self, placement: Placement, sq: float) -> ExpertPlan:
        closed = closed_pose(sq + self.bowl.squeeze_shift)
        dx, dz = self.bowl.grasp_shift  # the original bowl's (0, 0): its demonstration is unchanged
        g = (placement.x + dx, placement.y)
        t = (g[0] + PLACE_SHIFT[0], g[1] + PLACE_SHIFT[1])
        grasp_z = GRASP_HEIGHT + dz
        place_z = grasp_z - STACK_OFFSET + 0.003
        keys = [
            (0.0, OPEN, None),
            (0.8, OPEN, (*g, grasp_z + 0.10)),
            (2.0, OPEN, (*g, grasp_z)),
            (2.6, BACKSTOP, (*g, grasp_z)),
            (3.6, closed, (*g, grasp_z)),
            (4.4, closed, (*g, grasp_z + TEST_LIFT)),
            (5.2, closed, (*g, CARRY_HEIGHT)),
            (6.4, closed, (*t, CARRY_HEIGHT)),
            (7.2, closed, (*t, place_z)),
            (7.8, OPEN, (*t, place_z)),
            (8.6, OPEN, (*t, RETRACT_HEIGHT)),
        ]
        return ExpertPlan.from_keyframes(keys, self.config.home_arm, GRASP_POINT)


#: The least squeeze (rad) that lifts the top bowl, s = a + b · (m g + cling) / μ (a fit to the calibration grid
#: of docs/tasks.md: 60-300 g, μ 0.6-1.0), and the privileged expert's margin above it.
_SQUEEZE_FIT = (-0.08, 0.045)
SQUEEZE_MARGIN = 0.03
#: The demonstrator squeezes just enough for the nominal bowl: a smaller margin than the privileged expert's.
DEMO_MARGIN = 0.01


def load(physics: Physics) -> float:
    """N; what the pinch's friction must carry, divided by the friction coefficient: (m g + cling) / μ."""
    return (physics.mass * GRAVITY + CLING) / physics.friction


def squeeze_for(physics: Physics, margin: float = SQUEEZE_MARGIN) -> float:
    """The privileged expert's squeeze (rad) for a bowl: ``margin`` above the least that lifts it."""
    a, b = _SQUEEZE_FIT
    return float(a + b * load(physics) + margin)


@dataclass(frozen=True)
class ClingPhysicsRange(PhysicsRange):
    """:class:`PhysicsRange` whose grip counts the cling: ``grip = grip_base + grip_slope · (m g + cling) / μ``."""

    cling: float = CLING

    def make(self, mass: float, friction: float) -> Physics:
        grip = self.grip_base + self.grip_slope * (mass * GRAVITY + self.cling) / friction
        return Physics(mass, friction, grip, self.break_factor * grip)


#: The top bowls bowl unstacking can be run with (``--object``), the original (blue) first. Each new one differs
#: in shape, colour and inertia, stands on the same foot in the same lower bowl (so it clings the same) and clears
#: its rim (docs/tasks.md, "New objects").
OBJECTS: tuple[BowlObject, ...] = (
    BowlObject(ORIGINAL_OBJECT, "the task's own top bowl: blue, rim radius 36 mm, 6.4 cm tall, 60-300 g"),
    BowlObject("wide", "a red bowl whose wall flares to a rim radius of 39 mm (3 mm more; still clear of the lower "
               "bowl's collar): the middle finger meets its collar earlier", r_rim=0.039, rgba="0.85 0.25 0.2 1",
               squeeze_shift=-0.05),
    BowlObject("deep", "a green bowl whose wall is 6 mm taller (rim 7 cm above its foot), same radii",
               wall_height=0.030, rgba="0.25 0.7 0.35 1", grasp_shift=(0.0, 0.006)),
    BowlObject("glazed", "a cream ceramic-like bowl of the original's shape, heavier (100-350 g) and more slippery "
               "(friction 0.55-0.85)", rgba="0.93 0.87 0.7 1",
               physics_range=ClingPhysicsRange(mass=(0.1, 0.35), friction=(0.55, 0.85), grip_base=0.0,
                                               grip_slope=1.0, break_factor=1.9)),
)

NOMINAL = Placement(0.06, -0.03, 0.0)
#: Hidden physics of the top bowl: 60-300 g (log-uniform), friction 0.6-1.0 (its geoms have the contact priority,
#: so this is also the bowl-on-bowl friction); the pinch needs about (m g + cling) / μ of grip (calibration), and
#: the bowl cracks above 1.9 × that.
PHYSICS = ClingPhysicsRange(mass=(0.06, 0.3), friction=(0.6, 1.0), grip_base=0.0, grip_slope=1.0, break_factor=1.9)
CONFIG = TaskConfig(
    name="bowl_unstacking",
    description="Lift the top bowl off a stack of two bowls and set it down on the table beside the stack.",
    episode_length=95,
    nominal=NOMINAL,
    train_placements=PlacementRange(dx=(-0.04, 0.04), dy=(-0.04, 0.04), min_offset=0.015),
    eval_placements=tuple(Placement(NOMINAL.x + dx, NOMINAL.y + dy, 0.0) for dx, dy, _ in ring_offsets((0.025, 0.04))),
    # The paper learns the arm's side-to-side offset and the thumb base joint: here the wrist's y (17) and x (16:
    # the stack moves by up to 4 cm in both), the thumb's j1 (13, the base flexion, as peg insertion reads "base
    # joints") and the middle finger's MCP (5), the joint that squeezes this pinch (the thumb is its backstop;
    # the thumb's j0 sits at its limit in this pose, so it can hardly add grip).
    residual_dims=(5, 13, 16, 17),
    hand_offset_scale=0.3,
    arm_offset_scale=0.04,
    object_height=RIM_HEIGHT + STACK_OFFSET,
    object_body="bowl",
    nominal_physics=PHYSICS.make(0.06, 1.0),
    physics_range=PHYSICS,
    # Framed on the stack and the place beside it: both stay in view over the placement range; the hand starts at
    # the top edge of the view and leaves it at the end.
    camera=CameraConfig(pos=(0.30, -0.22, 0.30), target=(0.05, 0.04, 0.02), fovy=40.0),
    home_joints=tuple(OPEN),
    home_arm=tuple(wrist_pose_for_grasp((NOMINAL.x, NOMINAL.y, GRASP_HEIGHT + 0.15), GRASP_POINT)),
    objects=OBJECTS,
)

register_task(CONFIG)(BowlUnstacking)
