"""Plier picking (paper §IV-A): a pair of pliers lying open on the table must be picked up and put on a tray.

The pliers are two links on a hinge (its axis normal to the table while they lie flat), kept open by a spring, as
spring-loaded pliers are. The expert puts the thumb behind the far handle and pushes the near handle towards it
with the index finger: the pinch closes the pliers against their spring and lifts them. The pinch must cross both
handles on the line through the links' centre of mass, within a few millimetres of the thumb's stop: finger
placement must be precise (the demonstration replayed on pliers lying 2.5 cm away misses them).

The paper's task ends with the pliers held in the hand. Here the hand puts them down on a low tray beside the
table's work area and leaves the camera's view, so that the last frames (which the OT reward matches) show where
the pliers are — on the tray or still on the table — instead of a hand that hides them (the lesson of peg
insertion, whose failed pegs left the view in the hand).
"""

from __future__ import annotations

import numpy as np

from .._mujoco import mujoco
from .camera import CameraConfig
from .base import GRAVITY, ExpertPlan, Physics, PhysicsRange, Placement, PlacementRange, Task, TaskConfig
from .common import ring_offsets, touches_hand
from .geometry import wrist_pose_for_grasp
from .registry import register_task

#: Handle of one link (half extents, m): length along the pliers' axis (local y), width across (x), thickness (z).
HANDLE_HALF = (0.01, 0.045, 0.012)
#: Jaw of one link (half extents, m), beyond the hinge.
JAW_HALF = (0.006, 0.017, 0.009)
#: Distance (m) from the pliers' axis to each handle's centre line when open at rest, and the hinge position
#: (local y, m) relative to the handles' centres.
HANDLE_OFFSET = 0.018
HINGE_Y = 0.055
#: Hinge: rest opening (rad; the spring's reference), spring stiffness (N m/rad), damping (N m s/rad).
HINGE_REST = 0.0
#: The hinge angle (rad) at which the handles meet: the pliers are closed.
HINGE_CLOSED = -0.29
HINGE_STIFFNESS = 0.3
HINGE_DAMPING = 0.01
HINGE_ARMATURE = 0.0  # kg m^2 (0.001 made no difference to the random soak)
#: Damping of the pliers' free joint (N s/m, N m s/rad): air drag, negligible at the expert's speeds, but it stops a
#: link struck by a random action from spinning up to rates (> 100 rad/s) at which the 2 ms step of the two-link
#: chain diverges (seen in the random soak: 81 warnings in 100 000 steps without it and without the floor; with the
#: floor, 1 in 40 000 at 1e-4; none in 40 000 at 1e-3).
FREE_DAMPING = 1e-3
LINK_MASS = 0.04  # kg, each link (handle, neck and jaw)

# Scripted expert: a thumb-index pinch as in eraser turning (thumb behind the far handle, index closing the near one).
_REST = [0.0, 0.1, 0.1, 0.1]
_INDEX_OPEN = [0.0, 0.2, 0.6, 0.3]
#: The index finger where it touches the near handle of the closed pliers (its j1 measured at 0.74-0.78 rad).
_INDEX_TOUCH = [0.0, 0.75, 1.3, 0.97]
_THUMB_OPEN = [0.36, 1.16, 0.5, 0.5]
_THUMB_BACKSTOP = [0.6, 1.16, 0.8, 1.4]
_MIDDLE_REST = [0.0, 0.1, 0.1, 0.1]
#: Squeeze direction in joint space (16,): the index finger's MCP (dim 1) closes.
SQUEEZE_DIRECTION = np.zeros(16)
SQUEEZE_DIRECTION[1] = 1.0

OPEN = np.array(_INDEX_OPEN + _MIDDLE_REST + _REST + _THUMB_OPEN)
BACKSTOP = np.array(_INDEX_OPEN + _MIDDLE_REST + _REST + _THUMB_BACKSTOP)


def pinched_pose(squeeze: float) -> np.ndarray:
    """The pinch: the index finger ``squeeze`` rad past where it touches the near handle."""
    return np.array(_INDEX_TOUCH + _MIDDLE_REST + _REST + _THUMB_BACKSTOP) + squeeze * SQUEEZE_DIRECTION


GRASP_POINT = np.array([0.07, 0.045, -0.011])  # palm frame: between the thumb and index fingertips
#: The hand comes down APPROACH_BACK m back along the pinch axis (the thumb clear of the far handle), then moves in
#: to THUMB_GAP m short of the grasp point: the index finger pushes the pliers onto the thumb, so the first touch
#: is the index pad's (no unfelt contact reveals the mass to the joints before a pad feels the pliers).
APPROACH_BACK = 0.015
THUMB_GAP = 0.008
GRASP_HEIGHT = 0.021
LIFT_HEIGHT = 0.09
TEST_LIFT = 0.012
#: The tray (fixed, world frame): centre (x, y) and half extents (m); its top is at 2 TRAY_HALF[2].
TRAY_POS = (0.18, 0.0)
TRAY_HALF = (0.03, 0.06, 0.005)
CARRY_HEIGHT = 0.1
RETRACT_HEIGHT = 0.32


class PlierPicking(Task):
    grip_direction = SQUEEZE_DIRECTION

    def objects_xml(self) -> str:
        hx, hy, hz = HANDLE_HALF
        jx, jy, jz = JAW_HALF
        m_handle, m_jaw = LINK_MASS * 0.7 - 0.001, LINK_MASS * 0.3 - 0.001

        def link(side: int, name: str, y0: float) -> str:
            # A link, its hinge at local y = y0: the handle along -y, the jaw along +y.
            return (
                f'<geom name="{name}_handle" type="box" size="{hx} {hy} {hz}" '
                f'pos="{side * HANDLE_OFFSET} {y0 - HINGE_Y:.4f} 0" '
                f'mass="{m_handle}" rgba="0.85 0.15 0.1 1" friction="1 0.01 0.001" condim="4" priority="1"/>'
                f'<geom name="{name}_neck" type="box" size="{0.005} {0.012} {jz}" '
                f'pos="{side * HANDLE_OFFSET / 2} {y0 - HINGE_Y + hy - 0.002:.4f} 0" euler="0 0 {side * 0.45}" '
                f'mass="0.002" rgba="0.6 0.6 0.65 1" friction="1 0.01 0.001" condim="4" priority="1"/>'
                f'<geom name="{name}_jaw" type="box" size="{jx} {jy} {jz}" pos="{side * jx} {y0 + jy:.4f} 0" '
                f'mass="{m_jaw}" rgba="0.6 0.6 0.65 1" friction="1 0.01 0.001" condim="4" priority="1"/>'
            )

        # The pliers' body frame is at the pinch line on their axis (the placement); the hinge lies -PINCH_Y
        # further along +y.
        h = -PINCH_Y
        return (
            f'<body name="tray" pos="{TRAY_POS[0]} {TRAY_POS[1]} {TRAY_HALF[2]}">'
            f'<geom name="tray" type="box" size="{TRAY_HALF[0]} {TRAY_HALF[1]} {TRAY_HALF[2]}" '
            f'rgba="0.2 0.55 0.3 1" friction="1 0.01 0.001"/></body>'
            # The floor, 0.7 m below the table top: pliers knocked off the table land there instead of falling for
            # the rest of the episode (a two-link body falling for seconds gains speeds that make MuJoCo unstable).
            f'<geom name="floor" type="plane" pos="0 0 -0.7" size="2 2 0.1" rgba="0.3 0.3 0.3 1"/>'
            f'<body name="plier" pos="0 0 {hz}"><joint name="plier" type="free" damping="{FREE_DAMPING}"/>'
            f'{link(-1, "plier_a", h)}'
            f'<geom name="plier_pivot" type="cylinder" size="0.008 {hz + 0.001}" pos="0 {h} 0" mass="0.0001" '
            f'rgba="0.5 0.5 0.55 1" contype="0" conaffinity="0"/>'
            f'<body name="plier_b" pos="0 {h} 0">'
            f'<joint name="plier_hinge" type="hinge" axis="0 0 1" range="{HINGE_CLOSED} 0.35" '
            f'stiffness="{HINGE_STIFFNESS}" '
            f'springref="{HINGE_REST}" damping="{HINGE_DAMPING}" armature="{HINGE_ARMATURE}"/>'
            f'{link(1, "plier_b", 0.0)}</body></body>'
        )

    # ------------------------------------------------------------------------------------------ placement
    def _adr(self, model) -> int:
        return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "plier")])

    def place_objects(self, model, data, placement: Placement) -> None:
        """The placement is where the pinch line crosses the pliers' axis (near their centre of mass)."""
        a = self._adr(model)
        data.qpos[a : a + 3] = (placement.x, placement.y, HANDLE_HALF[2])
        data.qpos[a + 3 : a + 7] = (np.cos(placement.yaw / 2), 0.0, 0.0, np.sin(placement.yaw / 2))

    def _bodies(self, model) -> tuple[int, int]:
        return (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "plier"),
                mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "plier_b"))

    def apply_physics(self, model, physics: Physics | None) -> None:
        """Both links: each link's mass to ``physics.mass`` (the pliers weigh twice that; inertias scaled with
        the masses), every plier geom's friction to ``physics.friction``."""
        if physics is None:
            return
        for b in self._bodies(model):
            ratio = physics.mass / float(model.body_mass[b])
            model.body_mass[b] *= ratio
            model.body_inertia[b] *= ratio
            model.geom_friction[np.flatnonzero(model.geom_bodyid == b), 0] = physics.friction

    def mark_broken(self, model) -> None:
        for b in self._bodies(model):
            model.geom_rgba[np.flatnonzero(model.geom_bodyid == b)] = (0.15, 0.15, 0.15, 1.0)

    def success(self, model, data) -> bool:
        """On the tray: both links' centres over the tray's top (within its footprint) and lying on it (centre
        heights within 5 mm of resting flat there), and the hand touches neither link."""
        top = 2 * TRAY_HALF[2]
        for b in self._bodies(model):
            x, y, z = data.xipos[b]
            if abs(x - TRAY_POS[0]) > TRAY_HALF[0] or abs(y - TRAY_POS[1]) > TRAY_HALF[1]:
                return False
            if abs(z - (top + HANDLE_HALF[2])) > 0.005 or touches_hand(model, data, b):
                return False
        return True

    def progress(self, model, data):
        """1 − the pliers' distance to the tray (their lower link's centre to its resting place on the tray) over
        that distance at reset, clipped to [0, 1]."""
        ids = self._bodies(model)
        goal = np.array([TRAY_POS[0], TRAY_POS[1], 2 * TRAY_HALF[2] + HANDLE_HALF[2]])

        def lower():
            return min((data.xipos[b] for b in ids), key=lambda p: p[2])

        d0 = max(float(np.linalg.norm(lower() - goal)), 1e-3)
        return lambda: float(np.clip(1.0 - np.linalg.norm(lower() - goal) / d0, 0.0, 1.0))

    # ------------------------------------------------------------------------------------------ expert
    def expert(self, placement: Placement, physics: Physics | None = None) -> ExpertPlan:
        """Put the thumb behind the far handle, close the pliers with the index finger against it, squeeze, lift
        (slowly at first), carry them over the tray (easing in and out: a sudden start along the pinch axis shakes
        a light pinch open), set them down there, let go and leave the camera's view.

        The squeeze is :data:`DEMO_SQUEEZE` (the demonstration's), or with ``physics`` :func:`squeeze_for` those
        pliers (privileged)."""
        sq = DEMO_SQUEEZE if physics is None else squeeze_for(physics)
        return self._plan(placement, sq)

    def _plan(self, placement: Placement, squeeze: float) -> ExpertPlan:
        c = (placement.x, placement.y)
        yaw = placement.yaw
        # Where the hand comes down: APPROACH_BACK m back along the pinch axis (the thumb's side).
        back = (placement.x - APPROACH_BACK * np.cos(yaw), placement.y - APPROACH_BACK * np.sin(yaw))
        # ... and where the thumb waits, a few mm clear, for the index finger to push the object onto it.
        wait = (placement.x - THUMB_GAP * np.cos(yaw), placement.y - THUMB_GAP * np.sin(yaw))
        pinched = pinched_pose(squeeze)
        place = 2 * TRAY_HALF[2] + GRASP_HEIGHT + 0.003  # the grasp height over the tray's top
        keys = [
            (0.0, OPEN, None),
            (0.8, OPEN, (*c, GRASP_HEIGHT + 0.12)),
            (1.3, BACKSTOP, (*back, GRASP_HEIGHT + 0.12)),
            (2.2, BACKSTOP, (*back, GRASP_HEIGHT)),  # the thumb comes down clear of the far handle
            (2.6, BACKSTOP, (*wait, GRASP_HEIGHT)),
            (3.3, pinched, (*wait, GRASP_HEIGHT)),
            (3.6, pinched, (*c, GRASP_HEIGHT)),
            (3.8, pinched, (*c, GRASP_HEIGHT + TEST_LIFT)),
            (4.8, pinched, (*c, LIFT_HEIGHT)),
            # The carry to the tray, its position along the way a smoothstep of time (keyframes every 0.4 s).
            *[(4.8 + 0.4 * (k + 1), pinched, (*(np.asarray(c) + _smoothstep((k + 1) / 4) * (np.asarray(TRAY_POS) - c)),
                                              LIFT_HEIGHT + _smoothstep((k + 1) / 4) * (CARRY_HEIGHT - LIFT_HEIGHT)))
              for k in range(4)],
            (7.1, pinched, (*TRAY_POS, place)),
            (7.6, OPEN, (*TRAY_POS, place)),
            (8.0, OPEN, (*TRAY_POS, place + 0.05)),
            (8.8, OPEN, (*TRAY_POS, RETRACT_HEIGHT)),  # the hand leaves the view: the last frames show the pliers
        ]
        return ExpertPlan.from_keyframes(keys, self.config.home_arm, GRASP_POINT, yaw)


def _smoothstep(u: float) -> float:
    return float(3 * u**2 - 2 * u**3)


#: Local y (m, from the hinge) of the pinch line: the links' centre of mass.
PINCH_Y = -0.033
#: The least squeeze (rad) that lifts the pliers, s = a + b · m g / μ (a fit to the expert's plan; docs/tasks.md),
#: and the privileged expert's margin above it.
_SQUEEZE_FIT = (-0.17, 0.065)
SQUEEZE_MARGIN = 0.05
#: The demonstrator squeezes just enough for the nominal pliers: 0.015 rad above the least squeeze measured for
#: them (−0.175 rad; the linear fit is conservative at light loads).
DEMO_SQUEEZE = -0.16


def squeeze_for(physics: Physics, margin: float = SQUEEZE_MARGIN) -> float:
    """The privileged expert's squeeze (rad) for a pair of pliers: ``margin`` above the least that lifts them
    (``physics.mass`` is one link's: the pliers weigh twice that)."""
    a, b = _SQUEEZE_FIT
    return float(a + b * 2 * physics.mass * GRAVITY / physics.friction + margin)


#: Hidden physics: each link 25-125 g (log-uniform; the pliers weigh 50-250 g), friction 0.5-0.9. The pinch carries
#: them with a grip of about 0.1 N + 1.35 · m g / μ (m one link's; measured at the least squeeze that succeeds,
#: docs/tasks.md); nothing breaks.
PHYSICS = PhysicsRange(mass=(0.025, 0.125), friction=(0.5, 0.9), grip_base=0.1, grip_slope=1.35)
NOMINAL = Placement(0.06, 0.0, 0.0)
CONFIG = TaskConfig(
    name="plier_picking",
    description="A pair of spring-loaded pliers lying open on the table must be picked up and put on a tray.",
    episode_length=90,
    nominal=NOMINAL,
    train_placements=PlacementRange(dx=(-0.04, 0.04), dy=(-0.04, 0.04), dyaw=(-0.17, 0.17), min_offset=0.015),
    eval_placements=tuple(Placement(NOMINAL.x + dx, NOMINAL.y + dy, NOMINAL.yaw + dyaw)
                          for dx, dy, dyaw in ring_offsets((0.025, 0.04), yaw=0.12)),
    # The paper's dims: the last index joint (3), the base and tip joints of the middle finger (4, 7) and the two
    # thumb base joints (12, 13); plus the wrist in the table plane for the full regime's placements.
    residual_dims=(3, 4, 7, 12, 13, 16, 17),
    hand_offset_scale=0.3,
    arm_offset_scale=0.04,
    object_height=HANDLE_HALF[2],
    object_body="plier",
    nominal_physics=PHYSICS.make(0.025, 0.9),  # the demonstration: light pliers with grippy handles
    physics_range=PHYSICS,
    jitter_eval_placements=tuple(
        Placement(NOMINAL.x + dx, NOMINAL.y + dy, 0.0) for dx, dy, _ in ring_offsets((0.002, 0.004))
    ),
    home_joints=tuple(OPEN),
    home_arm=tuple(wrist_pose_for_grasp((NOMINAL.x, NOMINAL.y, GRASP_HEIGHT + 0.15), GRASP_POINT)),
    # The default camera turned 4 cm further along +x, so that the tray is in the view with the pliers.
    camera=CameraConfig(pos=(0.30, -0.26, 0.27), target=(0.10, 0.02, 0.0)),
)

register_task(CONFIG)(PlierPicking)
