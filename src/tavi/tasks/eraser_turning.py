"""Eraser turning (paper §IV-A): a whiteboard eraser lying flat on its felt must end lying on its opposite face.

The expert turns it in two quarter turns: a thumb–index pinch end to end, a lift and a roll of the wrist past −90°
set the eraser down on its long side, leaning towards its handle; the middle finger, curled down, then pushes its
top edge over so that it falls onto its handle, felt up.

The thumb is the stop at one end of the eraser and the index finger presses the eraser onto it; the squeeze is the
index MCP's (dim 1). Of the paper's residual dims, the thumb's (13-15) change the pinch (closing thumb j1, dim 13,
by 0.15 rad holds a 150 g eraser at μ 0.6 that the demonstration's squeeze drops), the middle finger's last two
(6, 7) where its tip meets the standing eraser.
"""

from __future__ import annotations

import numpy as np

from .._mujoco import mujoco
from .base import GRAVITY, ExpertPlan, Physics, PhysicsRange, Placement, PlacementRange, Task, TaskConfig
from .common import ring_offsets, touches_hand
from .geometry import wrist_pose_for_grasp
from .registry import register_task

#: Eraser half extents (m): length along its x (the pinch axis), width along y (its height once on its long
#: side), thickness along z (felt and handle together).
ERASER_HALF = (0.028, 0.02, 0.012)
#: Half thickness of the felt layer (bottom, light grey); the rest is the blue handle block.
FELT_HALF = 0.004
ERASER_MASS = 0.06

# Scripted expert: the thumb is put behind one end of the eraser, the index finger pushes the eraser onto it and
# squeezes.
_REST = [0.0, 0.1, 0.1, 0.1]
#: The index finger where it presses the eraser onto the thumb (j1 a little past where it touches, 0.54 rad).
_INDEX_CLOSED = [0.0, 0.6, 1.3, 0.97]
_INDEX_OPEN = [0.0, 0.2, 0.6, 0.3]
_THUMB_OPEN = [0.36, 1.16, 0.5, 0.5]
#: The thumb behind the eraser's end.
_THUMB_BACKSTOP = [0.6, 1.16, 0.8, 1.4]
#: The middle finger curled down to push (j0..j3): its tip points at the table below the palm.
_MIDDLE_PUSH = [0.0, 1.45, 0.3, 0.2]
#: Squeeze direction in joint space (16,): the index finger's MCP (j1, dim 1) closes.
SQUEEZE_DIRECTION = np.zeros(16)
SQUEEZE_DIRECTION[1] = 1.0

OPEN = np.array(_INDEX_OPEN + _REST * 2 + _THUMB_OPEN)
BACKSTOP = np.array(_INDEX_OPEN + _REST * 2 + _THUMB_BACKSTOP)
PUSH = np.array(_INDEX_OPEN + _MIDDLE_PUSH + _REST + _THUMB_OPEN)


def pinched_pose(squeeze: float) -> np.ndarray:
    """The pinch: the index finger presses the eraser onto the thumb, its MCP ``squeeze`` rad further closed than
    :data:`_INDEX_CLOSED` (along :data:`SQUEEZE_DIRECTION`)."""
    return np.array(_INDEX_CLOSED + _REST * 2 + _THUMB_BACKSTOP) + squeeze * SQUEEZE_DIRECTION


GRASP_POINT = np.array([0.07, 0.045, -0.011])  # palm frame: between the thumb and index fingertips
MIDDLE_TIP = np.array([0.1162, 0.0, 0.0069])  # palm frame: the middle fingertip in the PUSH pose
#: The hand comes down APPROACH_BACK m back along the pinch axis (the thumb clear of the eraser's end), then moves
#: in to THUMB_GAP m short of the grasp point: the index finger pushes the eraser onto the thumb, so the first touch
#: is a pad's (no unfelt contact reveals the mass to the joints before a pad feels the eraser).
APPROACH_BACK = 0.015
THUMB_GAP = 0.008
GRASP_HEIGHT = 0.021
LIFT_HEIGHT = 0.09
ROLL = -np.pi / 2  # index side down, so the palm stays clear of the table
#: The roll at which the eraser is set down: past the quarter turn, so that it leans towards its handle.
PLACE_ROLL = ROLL - 0.5
PLACE_HEIGHT = ERASER_HALF[1] + 0.0035
PUSH_HEIGHT = 0.03  # the middle fingertip's height when it pushes the standing eraser's top edge
PUSH_FROM, PUSH_TO = -0.05, 0.05  # its y offsets (m) from the eraser's centre: start and end of the push
RETRACT_HEIGHT = 0.32


class EraserTurning(Task):
    #: The joint-space direction (16,) in which the pinch squeezes the eraser.
    grip_direction = SQUEEZE_DIRECTION

    def objects_xml(self) -> str:
        hx, hy, hz = ERASER_HALF
        handle_half = hz - FELT_HALF
        return (
            f'<body name="eraser" pos="0 0 {hz}"><freejoint name="eraser"/>'
            f'<geom name="eraser_handle" type="box" size="{hx} {hy} {handle_half}" pos="0 0 {FELT_HALF}" '
            f'mass="{ERASER_MASS * 0.8}" rgba="0.15 0.35 0.85 1" friction="1 0.01 0.001" condim="4" priority="1"/>'
            f'<geom name="eraser_felt" type="box" size="{hx} {hy} {FELT_HALF}" pos="0 0 {FELT_HALF - hz}" '
            f'mass="{ERASER_MASS * 0.2}" rgba="0.93 0.93 0.9 1" friction="1 0.01 0.001" condim="4" priority="1"/>'
            f'</body>'
        )

    def _adr(self, model) -> int:
        return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "eraser")])

    def place_objects(self, model, data, placement: Placement) -> None:
        a = self._adr(model)
        data.qpos[a : a + 3] = (placement.x, placement.y, ERASER_HALF[2])
        data.qpos[a + 3 : a + 7] = (np.cos(placement.yaw / 2), 0.0, 0.0, np.sin(placement.yaw / 2))

    def success(self, model, data) -> bool:
        """Turned: the eraser's felt-to-handle axis points down (within ~25° of straight down), the eraser rests on
        the table (centre within 5 mm of its half thickness) and the hand does not touch it."""
        bid = self.object_body_id(model)
        up = data.xmat[bid].reshape(3, 3)[2, 2]
        z = data.xpos[bid][2]
        turned = up < -0.9 and abs(z - ERASER_HALF[2]) < 0.005
        return bool(turned and not touches_hand(model, data, bid))

    def progress(self, model, data):
        """(1 − z of the felt-to-handle axis) / 2: 0 lying on its felt, 0.5 on its side, 1 turned over."""
        bid = self.object_body_id(model)
        return lambda: float(np.clip((1.0 - data.xmat[bid].reshape(3, 3)[2, 2]) / 2, 0.0, 1.0))

    def expert(self, placement: Placement, physics: Physics | None = None) -> ExpertPlan:
        """Pinch the eraser end to end, lift it, roll the wrist a quarter turn about the pinch axis, set it down on
        its long side and let go; then curl the middle finger down and push the eraser's top edge over.

        The squeeze is :func:`squeeze_for` the nominal physics with :data:`DEMO_MARGIN` (the demonstration's), or
        with ``physics`` the one for that eraser (privileged)."""
        sq = squeeze_for(self.config.nominal_physics, DEMO_MARGIN) if physics is None else squeeze_for(physics)
        return self._plan(placement, sq)

    def _plan(self, placement: Placement, squeeze: float) -> ExpertPlan:
        c = (placement.x, placement.y)
        yaw = placement.yaw
        # Where the hand comes down: APPROACH_BACK m back along the pinch axis (the thumb's side).
        back = (placement.x - APPROACH_BACK * np.cos(yaw), placement.y - APPROACH_BACK * np.sin(yaw))
        # ... and where the thumb waits, a few mm clear, for the index finger to push the object onto it.
        wait = (placement.x - THUMB_GAP * np.cos(yaw), placement.y - THUMB_GAP * np.sin(yaw))
        pinched = pinched_pose(squeeze)
        # The push runs across the eraser's thickness axis once it stands: world +y turned by the yaw.
        across = np.array([-np.sin(yaw), np.cos(yaw)])
        p0 = np.asarray(c) + PUSH_FROM * across
        p1 = np.asarray(c) + PUSH_TO * across
        keys = [
            (0.0, OPEN, None, 0.0),
            (0.8, OPEN, (*c, GRASP_HEIGHT + 0.12), 0.0),
            (1.3, BACKSTOP, (*back, GRASP_HEIGHT + 0.12), 0.0),
            (2.2, BACKSTOP, (*back, GRASP_HEIGHT), 0.0),  # the thumb comes down clear of the eraser's end
            (2.6, BACKSTOP, (*wait, GRASP_HEIGHT), 0.0),
            (3.3, pinched, (*wait, GRASP_HEIGHT), 0.0),
            (3.6, pinched, (*c, GRASP_HEIGHT), 0.0),
            (4.4, pinched, (*c, LIFT_HEIGHT), 0.0),
            (5.3, pinched, (*c, LIFT_HEIGHT), ROLL),
            (6.0, pinched, (*c, PLACE_HEIGHT), PLACE_ROLL),
            (6.5, OPEN, (*c, PLACE_HEIGHT), PLACE_ROLL),
            (6.9, OPEN, (*c, PLACE_HEIGHT + 0.06), PLACE_ROLL),
            (7.6, PUSH, (*p0, PUSH_HEIGHT + 0.06), 0.0, MIDDLE_TIP),
            (8.1, PUSH, (*p0, PUSH_HEIGHT), 0.0, MIDDLE_TIP),
            (8.9, PUSH, (*p1, PUSH_HEIGHT), 0.0, MIDDLE_TIP),
            (9.2, PUSH, (*p1, PUSH_HEIGHT + 0.06), 0.0, MIDDLE_TIP),
            # The hand leaves the view: the last frames show the eraser.
            (9.9, OPEN, (*p1, RETRACT_HEIGHT), 0.0, MIDDLE_TIP),
        ]
        return ExpertPlan.from_keyframes(keys, self.config.home_arm, GRASP_POINT, yaw)


#: The least squeeze (rad) that holds an eraser, s = a + b · m g / μ (a fit to the expert's plan; docs/tasks.md),
#: and the privileged expert's margin above it.
_SQUEEZE_FIT = (-0.06, 0.03)
SQUEEZE_MARGIN = 0.04
#: The demonstrator squeezes just enough for the nominal eraser.
DEMO_MARGIN = 0.0


def squeeze_for(physics: Physics, margin: float = SQUEEZE_MARGIN) -> float:
    """The privileged expert's squeeze (rad) for an eraser: ``margin`` above the least that holds it."""
    a, b = _SQUEEZE_FIT
    return float(a + b * physics.mass * GRAVITY / physics.friction + margin)


#: Hidden physics of the eraser: 50-350 g (log-uniform), friction 0.35-0.9. The pinch holds it with a carry grip of
#: about 0.45 N + 1.3 · m g / μ (measured at the least squeeze that succeeds, docs/tasks.md); nothing breaks.
PHYSICS = PhysicsRange(mass=(0.05, 0.35), friction=(0.35, 0.9), grip_base=0.45, grip_slope=1.3)
NOMINAL = Placement(0.06, 0.0, 0.0)
CONFIG = TaskConfig(
    name="eraser_turning",
    description="A whiteboard eraser lying flat on its felt must be picked up and turned over onto its other face.",
    episode_length=100,
    nominal=NOMINAL,
    train_placements=PlacementRange(dx=(-0.04, 0.04), dy=(-0.04, 0.04), dyaw=(-0.17, 0.17), min_offset=0.015),
    eval_placements=tuple(Placement(NOMINAL.x + dx, NOMINAL.y + dy, NOMINAL.yaw + dyaw)
                          for dx, dy, dyaw in ring_offsets((0.025, 0.04), yaw=0.12)),
    # The paper's dims: the last two joints of the middle finger (6, 7) and the top three of the thumb (13-15).
    # Placements move the eraser by up to 4 cm, which finger joints cannot reach, so the residual also moves the
    # wrist in the table plane (as for the other tasks).
    residual_dims=(6, 7, 13, 14, 15, 16, 17),
    hand_offset_scale=0.3,
    arm_offset_scale=0.04,
    object_height=ERASER_HALF[2],
    object_body="eraser",
    nominal_physics=PHYSICS.make(0.05, 0.9),  # the demonstration: a light, grippy eraser
    physics_range=PHYSICS,
    jitter_eval_placements=tuple(
        Placement(NOMINAL.x + dx, NOMINAL.y + dy, 0.0) for dx, dy, _ in ring_offsets((0.002, 0.004))
    ),
    home_joints=tuple(OPEN),
    home_arm=tuple(wrist_pose_for_grasp((NOMINAL.x, NOMINAL.y, GRASP_HEIGHT + 0.15), GRASP_POINT)),
)

register_task(CONFIG)(EraserTurning)
