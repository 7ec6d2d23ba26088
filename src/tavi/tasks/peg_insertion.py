"""Peg insertion (paper §V-A): pick up a peg and put it into a cup that stays at a fixed place."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .._mujoco import mujoco
from .base import (GRAVITY, ORIGINAL_OBJECT, ExpertPlan, Physics, PhysicsRange, Placement, PlacementRange, Task,
                   TaskConfig, TaskObject)
from .common import ring_offsets
from .geometry import wrist_pose_for_grasp
from .registry import register_task

# Scripted expert: hand poses (16 joints, paper order) and the grasp point between thumb and middle finger.
_REST = [0.0, 0.3, 0.3, 0.3]
_FINGERS_OPEN = [0.0, 0.4, 1.0, 0.3]
_FINGERS_CLOSED = [0.0, 1.0, 1.4, 1.0]
# The middle finger where it touches the peg, its MCP joint (j1) at 0.83 rad: the squeeze adds to j1.
_MIDDLE_TOUCH = [0.0, 0.83, 1.29, 0.97]
_THUMB_OPEN = [1.3, 0.53, 0.4, 0.3]
_THUMB_BACKSTOP = [1.4, 0.63, 0.42, 1.72]  # tip behind the peg: the peg is pushed against it, so it cannot topple
# The thumb where it touches the peg, its j1 at 0.78 rad: the squeeze subtracts from j1 (closing it on the peg).
_THUMB_TOUCH = [1.36, 0.78, 1.07, 1.23]
OPEN = np.array(_FINGERS_OPEN * 2 + _REST + _THUMB_OPEN)
BACKSTOP = np.array(_FINGERS_OPEN * 2 + _REST + _THUMB_BACKSTOP)
#: The squeeze direction in joint space (16,): middle MCP (dim 5) closes, thumb j1 (dim 13) closes. A squeeze
#: ``s`` (rad) puts both servos ``s`` past where they touch the peg: grip ≈ kp · s / lever per side.
SQUEEZE_DIRECTION = np.zeros(16)
SQUEEZE_DIRECTION[5], SQUEEZE_DIRECTION[13] = 1.0, -1.0


def pressed_pose(squeeze: float) -> np.ndarray:
    """Index and middle finger pushed onto the thumb backstop, the middle finger ``squeeze`` past the peg."""
    q = np.array(_FINGERS_CLOSED + _MIDDLE_TOUCH + _REST + _THUMB_BACKSTOP)
    q[5] += squeeze
    return q


def closed_pose(squeeze: float) -> np.ndarray:
    """The pinch: thumb and middle finger each ``squeeze`` rad past where they touch the peg."""
    return np.array(_FINGERS_CLOSED + _MIDDLE_TOUCH + _REST + _THUMB_TOUCH) + squeeze * SQUEEZE_DIRECTION


GRASP_POINT = np.array([0.07, 0.0, 0.0])  # palm frame: 7 cm palmar of the knuckles, where thumb and middle meet
GRASP_HEIGHT = 0.05
TEST_LIFT = 0.012  # the lift starts slowly: 1.2 cm in 0.6 s, time for a slipping grip to be felt and firmed
CARRY_HEIGHT = 0.17
RELEASE_HEIGHT = 0.10
RETRACT_HEIGHT = 0.32

PEG_RADIUS = 0.015
PEG_HALF_HEIGHT = 0.045
CUP_POS = (0.06, 0.12)
CUP_INNER_RADIUS = 0.032
CUP_WALL = 0.006
CUP_HEIGHT = 0.06
BROKEN_FRICTION = 0.05
BROKEN_RADIUS_FRACTION = 1 / 3
#: A crushed peg turns pale (stress-whitened plastic): a peg crushed as the hand sets it into the cup stays in the
#: cup, and there a dark sliver looked to the OT reward's image encoder much like the red peg's shadowed top, a
#: pale one does not (docs/experiments/2026-12-15-reward-ranking.md).
BROKEN_RGBA = (0.92, 0.9, 0.86, 1.0)
#: The control step at which the tactile law reads the pads: the closing pinch has the peg's weight on the fingers.
READ_STEP = 35
#: The tactile law's pinch (23,): the thumb's j1 (dim 13) closed by the full residual, 0.3 rad, on the steps of the
#: demonstration's hold (:data:`LAW_WINDOW`), so that the thumb presses the peg onto the middle fingertip, the two
#: pads opposite each other across the peg: this pinch holds a peg with less force than the plan's squeeze
#: (docs/touch.md, "Tactile law"). The middle finger's j1 (dim 5, :data:`LAW_DIRECTION`) sets how hard.
LAW_PINCH = np.zeros(23)
LAW_PINCH[13] = -0.3
LAW_DIRECTION = np.zeros(23)
LAW_DIRECTION[5] = 1.0
#: Steps [read, stop) of the tactile law's pinch: from the pads' reading to the end of the demonstration's hold
#: (its longest touching run, as :func:`tavi.learner.touch_offset.hold_window` finds it: steps 35-78).
LAW_WINDOW = (READ_STEP, 79)


class PegInsertion(Task):
    #: The joint-space direction (16,) in which the pinch squeezes the peg (privileged experts, touch checks).
    grip_direction = SQUEEZE_DIRECTION

    def objects_xml(self) -> str:
        walls = []
        n = 12
        r = CUP_INNER_RADIUS + CUP_WALL / 2
        half_chord = (CUP_INNER_RADIUS + CUP_WALL) * np.tan(np.pi / n) + 0.001
        for k in range(n):
            a = 2 * np.pi * k / n
            walls.append(
                f'<geom type="box" size="{CUP_WALL / 2:.4f} {half_chord:.4f} {CUP_HEIGHT / 2:.4f}" '
                f'pos="{r * np.cos(a):.5f} {r * np.sin(a):.5f} {CUP_HEIGHT / 2:.4f}" euler="0 0 {a:.5f}" '
                f'rgba="0.2 0.35 0.8 1"/>'
            )
        return (
            f'<body name="cup" pos="{CUP_POS[0]} {CUP_POS[1]} 0">'
            f'<geom type="cylinder" size="{CUP_INNER_RADIUS + CUP_WALL:.4f} 0.003" pos="0 0 0.003" rgba="0.2 0.35 0.8 1"/>'
            f'{"".join(walls)}</body>'
            f'<body name="peg" pos="0 0 {self.peg.half_height}"><freejoint name="peg"/>'
            f'<geom name="peg_geom" {self.peg.geom_attributes()} mass="0.05" '
            f'friction="1 0.01 0.001" condim="4" priority="1"/></body>'
        )

    @property
    def peg(self) -> "PegObject":
        """The peg this task instance holds (:data:`OBJECTS`; ``--object``)."""
        return self.object or OBJECTS[0]  # a config built without objects: the original

    #: The squeeze calibration grid of ``python -m tavi.bench.touch_needed --calibrate``: masses, frictions, squeezes.
    calibration_grid = ((0.03, 0.06, 0.12, 0.25), (0.75, 0.875, 1.0), tuple(np.round(np.arange(-0.1, 0.31, 0.025), 3)))

    #: The tactile law's pinch family (:class:`tavi.tasks.touch.TactilePinchLaw`): a held residual over the
    #: demonstration's hold, ``law_pinch + d · law_direction`` (23,), from step ``law_window[0]`` to
    #: ``law_window[1]`` (exclusive). See :data:`LAW_PINCH`.
    law_pinch, law_direction, law_window = LAW_PINCH, LAW_DIRECTION, LAW_WINDOW

    def tactile_law(self, env, base_actions: np.ndarray):
        """The scripted tactile feedback law of this task (:class:`tavi.tasks.touch.TactilePinchLaw`) on the open-loop
        replay of ``base_actions`` (T, 23): the pads at the closing pinch (step :data:`READ_STEP`) mapped linearly
        (:data:`LAW_WEIGHTS`, calibrated on training conditions of the physics regime) to the middle finger's j1
        offset of the thumb-led pinch (:data:`LAW_PINCH`), held to the end of the hold. ``env`` is not used (the map
        is the same in every regime)."""
        from .touch import TactilePinchLaw

        return TactilePinchLaw(base_actions, LAW_PINCH, LAW_DIRECTION, LAW_WEIGHTS, *LAW_WINDOW)

    def mark_broken(self, model) -> None:
        """A broken peg is crushed: pale (:data:`BROKEN_RGBA`), a third of its radius, its friction down to
        :data:`BROKEN_FRICTION`. It falls out of the pinch wherever it broke: on the table, or, crushed as the hand
        sets it down, into the cup."""
        geoms = np.flatnonzero(model.geom_bodyid == self.object_body_id(model))
        model.geom_rgba[geoms] = BROKEN_RGBA
        model.geom_friction[geoms, 0] = BROKEN_FRICTION
        model.geom_size[geoms, : 2 if self.peg.shape == "box" else 1] = self.peg.radius * BROKEN_RADIUS_FRACTION

    def _peg_qpos_adr(self, model) -> int:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "peg")
        return int(model.jnt_qposadr[jid])

    def place_objects(self, model, data, placement: Placement) -> None:
        a = self._peg_qpos_adr(model)
        data.qpos[a : a + 3] = (placement.x, placement.y, self.peg.half_height)
        data.qpos[a + 3 : a + 7] = (np.cos(placement.yaw / 2), 0.0, 0.0, np.sin(placement.yaw / 2))

    def success(self, model, data) -> bool:
        a = self._peg_qpos_adr(model)
        p = data.qpos[a : a + 3]
        inside = np.hypot(p[0] - CUP_POS[0], p[1] - CUP_POS[1]) < CUP_INNER_RADIUS
        return bool(inside and p[2] < CUP_HEIGHT + self.peg.half_height * 0.5)

    def progress(self, model, data):
        """1 − min(1, |p − g| / |p₀ − g|): p the peg centre, g its centre when standing in the cup, p₀ at reset."""
        bid = self.object_body_id(model)
        goal = np.array([CUP_POS[0], CUP_POS[1], self.peg.half_height + 0.006])
        d0 = max(float(np.linalg.norm(data.xpos[bid] - goal)), 1e-3)
        return lambda: float(1.0 - min(1.0, np.linalg.norm(data.xpos[bid] - goal) / d0))

    def grip_offsets(self, squeeze: float) -> np.ndarray:
        """(T, 16) hand-target offsets (rad), step by step, that turn the demonstration's carrying squeeze into
        ``squeeze`` (the plan at the nominal placement; T = episode length). Zero until the weighing lift."""
        a, b = self._plan(self.config.nominal, squeeze), self._plan(self.config.nominal, DEMO_SQUEEZE)
        ts = (np.arange(self.config.episode_length) + 1) / 10.0
        return np.array([a.action(t)[:16] - b.action(t)[:16] for t in ts])

    @staticmethod
    def squeeze_for_load(mass: float) -> float:
        """The squeeze (rad) for a peg of ``mass`` kg at the lowest friction of the range (what a policy that
        felt the weight but not the friction would use)."""
        return squeeze_for(PHYSICS.make(mass, PHYSICS.friction[0]))

    def expert(self, placement: Placement, physics: Physics | None = None) -> ExpertPlan:
        """Reach over the peg, put the thumb behind it, push it onto the thumb with index and middle finger,
        squeeze, lift (slowly at first), carry it over the cup, lower and let go.

        The hand presses the peg onto the thumb with the same light squeeze (:data:`CLOSE_SQUEEZE`) whatever the
        peg; the squeeze it carries with comes in with the closing pinch, as the peg's weight comes onto the fingers
        (the pads feel it by step 35, :data:`READ_STEP`): the demonstration's :data:`DEMO_SQUEEZE` without
        ``physics``, or with it :func:`squeeze_for` that peg (privileged)."""
        sq = DEMO_SQUEEZE if physics is None else squeeze_for(physics) + self.peg.carry_shift
        return self._plan(placement, sq)

    def _plan(self, placement: Placement, sq: float) -> ExpertPlan:
        shift = self.peg.squeeze_shift  # where this peg's surface is, from the original's, along the squeeze
        pressed, closed = pressed_pose(CLOSE_SQUEEZE + shift), closed_pose(sq + shift)
        release = RELEASE_HEIGHT + self.peg.release_raise
        p = (placement.x, placement.y)
        cup = CUP_POS
        keys = [
            (0.0, OPEN, None),
            (0.8, OPEN, (*p, GRASP_HEIGHT + 0.12)),
            (2.0, OPEN, (*p, GRASP_HEIGHT)),
            (2.6, BACKSTOP, (*p, GRASP_HEIGHT)),
            (3.4, pressed, (*p, GRASP_HEIGHT)),
            (4.2, closed, (*p, GRASP_HEIGHT)),  # a slow close: the thumb takes the weight, the squeeze comes in
            (4.8, closed, (*p, GRASP_HEIGHT + TEST_LIFT)),
            (5.6, closed, (*p, CARRY_HEIGHT)),
            (6.8, closed, (*cup, CARRY_HEIGHT)),
            (7.6, closed, (*cup, release)),
            (8.1, OPEN, (*cup, release)),
            (8.6, OPEN, (*cup, release + 0.05)),
            (9.2, OPEN, (*cup, RETRACT_HEIGHT)),  # hand out of the camera's view: the last frames show the result
        ]
        return ExpertPlan.from_keyframes(keys, self.config.home_arm, GRASP_POINT)


#: The least carrying squeeze (rad) that holds a peg, s = a + b · m g / μ (a fit to the calibration grid of the
#: expert's plan, docs/touch.md), and the privileged expert's margin above it.
_SQUEEZE_FIT = (-0.092, 0.099)
SQUEEZE_MARGIN = 0.02
#: The squeeze (rad past the touch) of the press onto the thumb, the same for every peg and plan.
CLOSE_SQUEEZE = -0.04
#: The demonstrator carries with a light squeeze, enough for the nominal (light, grippy) peg.
DEMO_SQUEEZE = -0.04


def squeeze_for(physics: Physics, margin: float = SQUEEZE_MARGIN) -> float:
    """The privileged expert's carrying squeeze (rad) for an object: ``margin`` above the least that holds it."""
    a, b = _SQUEEZE_FIT
    return float(a + b * physics.mass * GRAVITY / physics.friction + margin)


#: The tactile law's map (4,) from the pads at step :data:`READ_STEP` (:func:`tavi.tasks.touch.pad_load`: 1, total
#: normal force N, total shear x, y N) to the middle j1 offset d (rad) of its pinch: least squares onto the centres of
#: the windows of d that hold the peg without crushing it, on 40 training conditions of the physics regime (seed
#: 1000, never the evaluation ones): ``python -m tavi.bench.touch_needed --calibrate-law`` (docs/touch.md).
LAW_WEIGHTS = (0.9785, -0.18831, 0.22150, 1.37883)


#: Hidden physics of the peg: 40-250 g (log-uniform), friction 0.75-1.0. The grip the pinch needs is
#: 5 N + 4.25 m g / μ (the least grip with which the expert's pinch holds the peg, from the calibration grid), and
#: the peg breaks above 1.2 × that: a squeeze firm enough for a heavy, slippery peg crushes a light, grippy one.
PHYSICS = PhysicsRange(mass=(0.04, 0.25), friction=(0.75, 1.0), grip_base=5.0, grip_slope=4.25, break_factor=1.2)


@dataclass(frozen=True)
class PegObject(TaskObject):
    """A peg (paper §IV-F's new objects): its shape, size and colour; the hidden physics of :class:`TaskObject`.

    Attributes:
        shape: ``cylinder`` (``radius`` its radius) or ``box`` (a square prism, ``radius`` its half side).
        radius: m. The cup's inner radius is :data:`CUP_INNER_RADIUS` (32 mm): every peg fits it, corners included.
        half_height: m.
        rgba: colour.
        squeeze_shift: rad along :data:`SQUEEZE_DIRECTION`: how much further (+) or less far the pinch's joints
            turn to touch this peg than the original. The scripted expert's poses add it, so that its squeeze means
            the same past-the-touch on every peg; the original demonstration has 0 and knows nothing of it.
        release_raise: m; the expert lets go of this peg this much higher above the cup (a peg held further from
            the palm would be pushed up into the pinch by the cup's floor).
        carry_shift: rad added to the privileged expert's carrying squeeze (:func:`squeeze_for`) for this peg: the
            least squeeze that holds it, from the original's (the thick peg: +0.03, measured at the nominal physics,
            docs/touch.md). The demonstration's squeeze does not get it.
    """

    shape: str = "cylinder"
    radius: float = PEG_RADIUS
    half_height: float = PEG_HALF_HEIGHT
    rgba: str = "0.85 0.2 0.15 1"
    squeeze_shift: float = 0.0
    release_raise: float = 0.0
    carry_shift: float = 0.0

    def __post_init__(self):
        if self.shape not in ("cylinder", "box"):
            raise ValueError(f"peg object {self.name}: shape must be cylinder or box, got {self.shape!r}")
        corner = self.radius * (np.sqrt(2) if self.shape == "box" else 1.0)
        if not 0 < corner < CUP_INNER_RADIUS:
            raise ValueError(f"peg object {self.name}: does not fit the cup ({corner} m >= {CUP_INNER_RADIUS} m)")

    def geom_attributes(self) -> str:
        size = (f"{self.radius} {self.radius} {self.half_height}" if self.shape == "box"
                else f"{self.radius} {self.half_height}")
        return f'type="{self.shape}" size="{size}" rgba="{self.rgba}"'


#: The pegs peg insertion can be run with (``--object``), the original (a red cylinder, 15 mm radius) first. The
#: cup stays the same; each new peg differs in shape, colour and inertia and still fits it (docs/tasks.md, "New
#: objects"): the pinch closes on each, so the original demonstration's motion has a chance on it.
OBJECTS: tuple[PegObject, ...] = (
    PegObject(ORIGINAL_OBJECT, "the task's own peg: a red cylinder, 15 mm radius, 9 cm tall, 40-250 g"),
    PegObject("square", "a green square prism, 24 mm across the flats (34 mm across the corners), 9 cm tall: 15 % "
              "less inertia about its axis at equal mass", shape="box", radius=0.012, rgba="0.2 0.65 0.3 1",
              release_raise=0.01),
    PegObject("thick", "a yellow cylinder of 17.5 mm radius (35 mm across), 9 cm tall: 36 % more inertia about its "
              "axis at equal mass", radius=0.0175, rgba="0.95 0.8 0.2 1", squeeze_shift=-0.03, release_raise=0.02,
              carry_shift=0.03),
    PegObject("heavy", "a grey steel-like cylinder of the original's size, 80-300 g and grippier (friction 0.85-1)",
              rgba="0.55 0.57 0.6 1",
              physics_range=replace(PHYSICS, mass=(0.08, 0.3), friction=(0.85, 1.0))),
)

NOMINAL = Placement(0.06, -0.08)
CONFIG = TaskConfig(
    name="peg_insertion",
    description="Pick up a peg and put it into a cup that stays at a fixed place.",
    episode_length=95,
    nominal=NOMINAL,
    train_placements=PlacementRange(dx=(-0.05, 0.05), dy=(-0.05, 0.05), min_offset=0.02),
    eval_placements=tuple(Placement(NOMINAL.x + dx, NOMINAL.y + dy, 0.0) for dx, dy, _ in ring_offsets((0.03, 0.045))),
    # The paper learns the base joints of all fingers: here each finger's MCP flexion (j1) and the thumb's j1,
    # the joints that squeeze the peg (SQUEEZE_DIRECTION). Placements move the peg by up to 5 cm, which finger
    # joints alone cannot reach, so the residual also moves the wrist in the table plane. 0.3 rad at kp 3 spans
    # a light touch to the torque limit.
    residual_dims=(1, 5, 9, 13, 16, 17),
    hand_offset_scale=0.3,
    arm_offset_scale=0.05,
    object_height=PEG_HALF_HEIGHT,
    object_body="peg",
    nominal_physics=PHYSICS.make(0.03, 1.0),  # the demonstration: a light, grippy peg
    physics_range=PHYSICS,
    jitter_eval_placements=tuple(
        Placement(NOMINAL.x + dx, NOMINAL.y + dy, 0.0) for dx, dy, _ in ring_offsets((0.002, 0.004))
    ),
    home_joints=tuple(OPEN),
    home_arm=tuple(wrist_pose_for_grasp((NOMINAL.x, NOMINAL.y, GRASP_HEIGHT + 0.15), GRASP_POINT)),
    objects=OBJECTS,
)

register_task(CONFIG)(PegInsertion)
