"""Mint opening (paper §IV-A): open the hinged lid of a metal mint box with the fingertips while the box is held
down.

The box is a base with a lid on a stiff hinge along its far (+x) edge (dry friction: the lid stays where it is
left, and lifting it takes a torque). The lid's near lip overhangs the base by a centimetre: the thumb's tip lifts
it from below. Index and ring fingertip pinch the base's ±y faces meanwhile (the paper stabilises the box with
middle finger and thumb; on this hand's geometry the thumb is the only finger whose tip sweeps upwards under the
lip, so it opens and the two outer fingers hold): if the pinch is too weak for a light, slippery box, the thumb
lifts the whole box with the lid instead of opening it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._mujoco import mujoco
from .base import GRAVITY, ExpertPlan, Physics, PhysicsRange, Placement, PlacementRange, Task, TaskConfig
from .common import ring_offsets, touches_hand
from .geometry import wrist_pose_for_grasp
from .registry import register_task

#: Base half extents (m): depth along x (the pinch axis, the lid's hinge on the +x edge), length along y, height.
BASE_HALF = (0.02, 0.032, 0.015)
#: Lid: depth from the hinge to the lip (m; it overhangs the base's front by LIP), thickness.
LIP = 0.010
LID_DEPTH = 2 * BASE_HALF[0] + LIP
LID_THICKNESS = 0.006
LID_MASS = 0.03
#: N m; dry friction of the hinge: the lid stays open where it is left.
HINGE_FRICTION = 0.07
LID_RANGE = (0.0, 2.0)  # rad
#: N m s/rad; the hinge's viscous damping.
HINGE_DAMPING = 0.002
#: Damping of the box's free joint (N s/m, N m s/rad): air drag on its spin. A box flung by a random action spun up
#: in flight past 500 rad/s (about 1 rad per 2 ms step), where the integration of box and lid diverged.
FREE_DAMPING = 3e-4
#: Height of the floor below the table top (m): a box knocked off the table lands there.
FLOOR_Z = -0.7
OPEN_ANGLE = 0.5  # rad; success: the lid at least this far open

BOX_RGBA = "0.72 0.74 0.78 1"
LID_RGBA = "0.8 0.15 0.15 1"


class MintOpening(Task):
    def objects_xml(self) -> str:
        hx, hy, hz = BASE_HALF
        common = 'friction="1 0.01 0.001" condim="4" priority="1"'
        return (
            # The floor: a box knocked off the table by a random action used to fall for the rest of the episode and
            # reach speeds at which the lid's hinge made MuJoCo unstable (docs/tasks.md, "Soak").
            f'<geom name="mint_floor" type="plane" pos="0 0 {FLOOR_Z}" size="2 2 0.1" rgba="0.3 0.3 0.3 1"/>'
            f'<body name="mint_box"><joint name="mint_box" type="free" damping="{FREE_DAMPING}"/>'
            f'<geom name="mint_base" type="box" size="{hx} {hy} {hz}" pos="0 0 {hz}" mass="0.05" rgba="{BOX_RGBA}" {common}/>'
            f'<geom type="box" size="{hx - 0.004} {hy - 0.004} 0.0005" pos="0 0 {2 * hz}" contype="0" conaffinity="0" '
            f'mass="0" rgba="0.95 0.95 0.95 1"/>'
            f'<body name="mint_lid" pos="{hx} 0 {2 * hz}">'
            f'<joint name="mint_hinge" type="hinge" axis="0 1 0" range="{LID_RANGE[0]} {LID_RANGE[1]}" '
            f'frictionloss="{HINGE_FRICTION}" damping="{HINGE_DAMPING}" armature="0.0001" solreffriction="0.004 1" solimpfriction="0.99 0.999 0.001"/>'
            f'<geom name="mint_lid_geom" type="box" size="{LID_DEPTH / 2} {hy - 0.002} {LID_THICKNESS / 2}" '
            f'pos="{-LID_DEPTH / 2} 0 {LID_THICKNESS / 2}" mass="{LID_MASS}" rgba="{LID_RGBA}" {common}/>'
            f'</body></body>'
        )

    def _adr(self, model, joint: str) -> int:
        return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)])

    def place_objects(self, model, data, placement: Placement) -> None:
        a = self._adr(model, "mint_box")
        data.qpos[a : a + 3] = (placement.x, placement.y, 0.0)
        data.qpos[a + 3 : a + 7] = (np.cos(placement.yaw / 2), 0.0, 0.0, np.sin(placement.yaw / 2))
        data.qpos[self._adr(model, "mint_hinge")] = 0.0

    def lid_angle(self, model, data) -> float:
        """rad; 0 closed."""
        return float(data.qpos[self._adr(model, "mint_hinge")])

    def success(self, model, data) -> bool:
        """The lid open past :data:`OPEN_ANGLE`, the base flat (tipped < 11°) on the table, the hand off both."""
        box = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "mint_box")
        lid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "mint_lid")
        flat = data.xmat[box].reshape(3, 3)[2, 2] > 0.98
        on_table = abs(data.xpos[box][2]) < 0.004
        free = not (touches_hand(model, data, box) or touches_hand(model, data, lid))
        return bool(self.lid_angle(model, data) > OPEN_ANGLE and flat and on_table and free)

    def progress(self, model, data):
        """The lid's opening angle as a fraction of :data:`OPEN_ANGLE` (capped at 1)."""
        return lambda: float(np.clip(self.lid_angle(model, data) / OPEN_ANGLE, 0.0, 1.0))

    def expert(self, placement: Placement, physics: Physics | None = None) -> ExpertPlan:
        """Come down over the box with the thumb under the lid's lip (clear of the base), pinch the base's ±y faces
        between index and ring fingertip (abduction), flex the thumb (the lip rises, the lid turns open about its
        hinge), let go and retract out of the view.

        The squeeze is :func:`squeeze_for` the nominal physics with :data:`DEMO_MARGIN` (the demonstration's), or
        with ``physics`` the one for that box (privileged)."""
        sq = squeeze_for(self.config.nominal_physics, DEMO_MARGIN) if physics is None else squeeze_for(physics)
        return self._plan(placement, sq)

    def _plan(self, placement: Placement, sq: float) -> ExpertPlan:
        held = held_pose(sq)
        lifted, lifted2 = held.copy(), held.copy()
        lifted[12:16], lifted2[12:16] = _THUMB_LIFT, _THUMB_LIFT2
        g = (placement.x + THUMB_X, placement.y)
        keys = [
            (0.0, OPEN, None),
            (0.8, OPEN, (*g, GRASP_HEIGHT + 0.10)),
            (2.0, OPEN, (*g, GRASP_HEIGHT)),
            (2.6, BACKSTOP, (*g, GRASP_HEIGHT)),
            (3.4, held, (*g, GRASP_HEIGHT)),
            (4.4, held, (*g, GRASP_HEIGHT)),
            (5.4, lifted, (*g, GRASP_HEIGHT)),
            (6.6, lifted2, (*g, GRASP_HEIGHT)),
            (7.2, RELEASE, (*g, GRASP_HEIGHT)),
            (8.0, RELEASE, (g[0] + 0.03, g[1], GRASP_HEIGHT + 0.08)),
            (8.8, RELEASE, (g[0] + 0.03, g[1], RETRACT_HEIGHT)),
        ]
        return ExpertPlan.from_keyframes(keys, self.config.home_arm, GRASP_POINT)


# ---------------------------------------------------------------------------------------------- the expert
_STRAIGHT = [0.0, 0.0, 0.0, 0.0]
# Index and ring fingertips pinch the base's ±y faces (their abduction j0 squeezes); the thumb lifts the lip.
_INDEX_OPEN = [0.1, 1.4, 0.2, 0.3]
_INDEX_TOUCH = [-0.05, 1.4, 0.2, 0.3]
_RING_OPEN = [-0.1, 1.4, 0.2, 0.3]
_RING_TOUCH = [0.05, 1.4, 0.2, 0.3]
_MIDDLE = [0.0, 0.3, 0.3, 0.3]
_THUMB_OPEN = [1.396, 0.6, 0.3, 0.2]
_THUMB = [1.396, 0.6, 0.6, 0.2]  # under the lid's lip
_THUMB_LIFT = [1.396, 0.6, 1.0, 0.2]
_THUMB_LIFT2 = [1.396, 0.6, 1.0, 0.8]
OPEN = np.array(_INDEX_OPEN + _MIDDLE + _RING_OPEN + _THUMB_OPEN)
BACKSTOP = np.array(_INDEX_OPEN + _MIDDLE + _RING_OPEN + _THUMB)
RELEASE = np.array(_INDEX_OPEN + _MIDDLE + _RING_OPEN + _THUMB_LIFT2)
#: The squeeze direction (16,): index j0 (dim 0) towards −y, ring j0 (dim 8) towards +y.
SQUEEZE_DIRECTION = np.zeros(16)
SQUEEZE_DIRECTION[0], SQUEEZE_DIRECTION[8] = -1.0, 1.0
GRASP_POINT = np.array([0.116, 0.0, -0.023])  # palm frame: the thumb tip
GRASP_HEIGHT = 2 * BASE_HALF[2] - 0.009
THUMB_X = -(BASE_HALF[0] + 0.0155)  # the thumb tip's x from the box centre: under the lip, clear of the base
RETRACT_HEIGHT = 0.32
NOMINAL_SQUEEZE = 0.0


def held_pose(squeeze: float = NOMINAL_SQUEEZE) -> np.ndarray:
    """Thumb under the lip; index and ring fingertips each ``squeeze`` rad (abduction) past where they touch the
    base's ±y faces."""
    return np.array(_INDEX_TOUCH + _MIDDLE + _RING_TOUCH + _THUMB) + squeeze * SQUEEZE_DIRECTION


#: The least squeeze (rad) that holds the box down while the lid opens, s = max(lo, a − b · m g μ): a light,
#: slippery box needs the firmest hold (a fit to the calibration grid of docs/tasks.md: 20-120 g, μ 0.5-1.0).
_SQUEEZE_FIT = (0.005, 0.08, -0.045)
SQUEEZE_MARGIN = 0.03
#: The demonstrator holds just firmly enough for the nominal box: a smaller margin than the privileged expert's.
DEMO_MARGIN = 0.01


def squeeze_for(physics: Physics, margin: float = SQUEEZE_MARGIN) -> float:
    """The privileged expert's squeeze (rad) for a box: ``margin`` above the least that holds it down."""
    a, b, lo = _SQUEEZE_FIT
    return float(max(lo, a - b * physics.mass * GRAVITY * physics.friction) + margin)


@dataclass(frozen=True)
class HoldPhysicsRange(PhysicsRange):
    """:class:`PhysicsRange` for an object that is held down rather than lifted: no grip formula (the hold the
    box needs grows as its weight and friction fall, :func:`squeeze_for`) and nothing breaks."""

    def make(self, mass: float, friction: float) -> Physics:
        return Physics(mass, friction)


#: Hidden physics of the box's base (the lid is 30 g always): 20-120 g (log-uniform), friction 0.5-1.0 (base and lid
#: geoms have the contact priority, but only the base's friction is set per episode). The
#: demonstration is a heavy, grippy box, which the lid's lift does not move; a light, slippery one comes up with
#: the lid unless the pinch holds it firmly.
PHYSICS = HoldPhysicsRange(mass=(0.02, 0.12), friction=(0.5, 1.0))
NOMINAL = Placement(0.06, -0.02, 0.0)
CONFIG = TaskConfig(
    name="mint_opening",
    description="Open the hinged lid of a mint box with the thumb while index and ring fingertips hold it down.",
    episode_length=95,
    nominal=NOMINAL,
    train_placements=PlacementRange(dx=(-0.04, 0.04), dy=(-0.04, 0.04), min_offset=0.015),
    eval_placements=tuple(Placement(NOMINAL.x + dx, NOMINAL.y + dy, 0.0) for dx, dy, _ in ring_offsets((0.025, 0.04))),
    # The paper lists no residual for this task. Chosen: the two joints that set the hold (index and ring
    # abduction j0, dims 0 and 8: their squeeze decides whether a light box comes up with the lid), the thumb's j2
    # (14: how far the lid is lifted) and the wrist's x, y (16, 17: the box moves by up to 4 cm). The hold's window
    # is a few hundredths of a radian wide, hence the finer hand scale.
    residual_dims=(0, 8, 14, 16, 17),
    hand_offset_scale=0.15,
    arm_offset_scale=0.04,
    object_height=2 * BASE_HALF[2],
    object_body="mint_box",
    nominal_physics=PHYSICS.make(0.12, 1.0),
    physics_range=PHYSICS,
    home_joints=tuple(OPEN),
    home_arm=tuple(wrist_pose_for_grasp((NOMINAL.x + THUMB_X, NOMINAL.y, GRASP_HEIGHT + 0.15), GRASP_POINT)),
)

#: The joint-space direction (16,) in which the hold squeezes the box (touch checks).
MintOpening.grip_direction = SQUEEZE_DIRECTION
register_task(CONFIG)(MintOpening)
