"""Sponge flipping (paper §V-A): a sponge lying flat on the table must end balanced on its side.

Hidden physics (issue 13 §1; docs/touch.md, "Sponge flipping"): each episode's sponge has its own mass and friction,
invisible to the camera. The pinch must squeeze it firmly enough to hold it through the lift and the roll, and not
so hard that it is crushed; the load reaches the index fingertip pad during a slow test lift, before the squeeze
has to be right.
"""

from __future__ import annotations

import numpy as np

from .._mujoco import mujoco
from .base import GRAVITY, ExpertPlan, Physics, PhysicsRange, Placement, PlacementRange, Task, TaskConfig
from .common import ring_offsets, touches_hand
from .geometry import wrist_pose_for_grasp
from .registry import register_task

#: Sponge half extents (m): length along its x (the pinch axis), width along y (its height once on its side),
#: thickness along z.
SPONGE_HALF = (0.03, 0.0225, 0.0125)
SPONGE_MASS = 0.03

# Scripted expert: a thumb-index pinch along the sponge's length, then a roll of the wrist about that axis.
_REST = [0.0, 0.1, 0.1, 0.1]
_INDEX_OPEN = [0.0, 0.2, 0.6, 0.3]
_THUMB_OPEN = [0.36, 1.16, 0.5, 0.5]
_THUMB_BACKSTOP = [0.6, 1.16, 0.8, 1.4]
OPEN = np.array(_INDEX_OPEN + _REST * 2 + _THUMB_OPEN)
BACKSTOP = np.array(_INDEX_OPEN + _REST * 2 + _THUMB_BACKSTOP)
#: The index finger's flexion targets (j0..j3, rad) at squeeze 0; the squeeze ``s`` (rad) adds ``s`` to j1, j2
#: and j3 (:data:`SQUEEZE_DIRECTION`). The pinch holds the sponge between the index finger's distal link and the
#: thumb; its grip grows by about 0.7 N per 0.01 rad (docs/touch.md, calibration).
_INDEX_PINCH = [0.0, 0.80, 1.27, 0.86]
SQUEEZE_DIRECTION = np.zeros(16)
SQUEEZE_DIRECTION[1:4] = 1.0


def pinched_pose(squeeze: float) -> np.ndarray:
    """(16,) hand targets (rad) of the pinch with squeeze ``squeeze`` (rad on the index finger's j1-j3)."""
    return np.array(_INDEX_PINCH + _REST * 2 + _THUMB_BACKSTOP) + squeeze * SQUEEZE_DIRECTION


GRASP_POINT = np.array([0.07, 0.045, -0.011])  # palm frame: between the thumb and index fingertips
GRASP_HEIGHT = 0.016
#: The hand pinches this far (m) from the sponge's centre along the pinch axis, towards the thumb: the thumb comes
#: down beyond the sponge's end, never on it, and the index finger pushes the sponge onto the thumb. Nothing touches
#: the sponge before a pad does, so proprioception carries no cue of the hidden physics before touch (a test).
THUMB_GAP = 0.01
#: The slow test lift (m, over 0.8 s, then a 1 s hold): the weight reaches the pinch and the index pad, before
#: the sponge leaves the table for good.
TEST_LIFT = 0.012
LIFT_HEIGHT = 0.10
ROLL = -np.pi / 2  # index side down, so the palm stays clear of the table
PLACE_HEIGHT = SPONGE_HALF[1] + 0.0035
RETRACT_HEIGHT = 0.32
#: Control steps (10 Hz) of the test-lift window: the pinch pads carry the load from about step 42; the main lift
#: starts at step 54.
TEST_WINDOW = (42, 54)

#: The least squeeze (rad) that holds a sponge through lift, roll and placing: s = a + b · m g / μ (a least-squares
#: fit to the least squeezes measured at the physics regime's evaluation conditions, which agrees with the
#: calibration grid; docs/touch.md); the privileged expert adds SQUEEZE_MARGIN.
_SQUEEZE_FIT = (-0.170, 0.0222)
SQUEEZE_MARGIN = 0.015
#: The demonstrator squeezes just enough for the nominal sponge: a smaller margin than the privileged expert's.
DEMO_MARGIN = 0.004
#: Hidden physics: 30-800 g (a sponge soaked to a varying degree: log-uniform), friction 0.7-1.0. The pinch needs
#: about 0.5 N + 2 m g / μ of grip (measured), and the sponge is crushed (torn: it turns dark) above 1.5 × that.
PHYSICS = PhysicsRange(mass=(0.03, 0.8), friction=(0.7, 1.0), grip_base=0.5, grip_slope=2.0, break_factor=1.5)


def squeeze_for(physics: Physics, margin: float = SQUEEZE_MARGIN) -> float:
    """The privileged expert's squeeze (rad) for a sponge: ``margin`` above the least that holds it."""
    a, b = _SQUEEZE_FIT
    return float(a + b * physics.mass * GRAVITY / physics.friction + margin)


class SpongeFlipping(Task):
    #: The joint-space direction (16,) in which the pinch squeezes the sponge (privileged experts, touch checks).
    grip_direction = SQUEEZE_DIRECTION
    # Settings of the touch checks (tavi.bench.touch_needed): squeezes (rad, added to the demonstration's) of the
    # constant-residual grid, the (step, joint) whose servo error carries the load (index j1 at the end of the
    # test lift), the steps of carrying (rolled, before placing) and the calibration grid.
    squeeze_levels = (0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.1, 0.12, 0.14, 0.16)
    load_joint = (54, 1)
    carry_steps = range(62, 70)
    calibration_grid = ((0.03, 0.08, 0.2, 0.5, 0.8), (0.7, 1.0), tuple(np.round(np.arange(-0.17, 0.04, 0.02), 3)))

    def tactile_law(self, env, base_actions: np.ndarray):
        """The scripted tactile feedback law of this task (:class:`tavi.tasks.touch.TactileLoadSqueeze`) on the
        open-loop replay of ``base_actions`` (T, 23), its pad scale calibrated on training conditions of ``env``
        (:func:`tavi.tasks.touch.fit_shear_load`)."""
        from .touch import TactileLoadSqueeze, fit_shear_load

        fit, _ = fit_shear_load(env)
        return TactileLoadSqueeze(base_actions, self, fit, window=TEST_WINDOW)

    def objects_xml(self) -> str:
        hx, hy, hz = SPONGE_HALF
        return (
            f'<body name="sponge" pos="0 0 {hz}"><freejoint name="sponge"/>'
            f'<geom name="sponge_geom" type="box" size="{hx} {hy} {hz}" mass="{SPONGE_MASS}" '
            f'rgba="0.95 0.8 0.15 1" friction="1 0.01 0.001" condim="4" priority="1"/></body>'
        )

    def _adr(self, model) -> int:
        return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "sponge")])

    def place_objects(self, model, data, placement: Placement) -> None:
        a = self._adr(model)
        data.qpos[a : a + 3] = (placement.x, placement.y, SPONGE_HALF[2])
        data.qpos[a + 3 : a + 7] = (np.cos(placement.yaw / 2), 0.0, 0.0, np.sin(placement.yaw / 2))

    def success(self, model, data) -> bool:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "sponge")
        thickness_axis = data.xmat[bid].reshape(3, 3)[:, 2]
        z = data.xpos[bid][2]
        on_side = abs(thickness_axis[2]) < 0.25 and abs(z - SPONGE_HALF[1]) < 0.006
        return bool(on_side and not touches_hand(model, data, bid))

    def progress(self, model, data):
        """1 − |z component of the sponge's thickness axis|: 0 lying flat, 1 standing on its side."""
        bid = self.object_body_id(model)
        return lambda: float(np.clip(1.0 - abs(data.xmat[bid].reshape(3, 3)[2, 2]), 0.0, 1.0))

    @property
    def demo_squeeze(self) -> float:
        """The demonstration's squeeze (rad): just enough for the nominal sponge."""
        return squeeze_for(self.config.nominal_physics, DEMO_MARGIN)

    def grip_offsets(self, squeeze: float) -> np.ndarray:
        """(T, 16) hand-target offsets (rad), step by step, that turn the demonstration's squeeze into ``squeeze``
        (T = episode length; the hand targets of the plan do not depend on the placement)."""
        a, b = self._plan(self.config.nominal, squeeze), self._plan(self.config.nominal, self.demo_squeeze)
        ts = (np.arange(self.config.episode_length) + 1) / 10.0
        return np.array([a.action(t)[:16] - b.action(t)[:16] for t in ts])

    @staticmethod
    def squeeze_for_load(mass: float) -> float:
        """The squeeze (rad) for a sponge of ``mass`` kg at the lowest friction of the range."""
        return squeeze_for(PHYSICS.make(mass, PHYSICS.friction[0]), DEMO_MARGIN)

    def expert(self, placement: Placement, physics: Physics | None = None) -> ExpertPlan:
        """Pinch the sponge end to end between thumb and index finger, lift it a little and wait (a test lift),
        lift it, roll the wrist a quarter turn about the pinch axis, set the sponge down on its side and let go.

        The squeeze is the demonstration's (:attr:`demo_squeeze`: just enough for the nominal sponge), or with
        ``physics`` :func:`squeeze_for` that sponge (privileged)."""
        return self._plan(placement, self.demo_squeeze if physics is None else squeeze_for(physics))

    def _plan(self, placement: Placement, squeeze: float) -> ExpertPlan:
        c = (placement.x, placement.y)
        yaw = placement.yaw
        pinched = pinched_pose(squeeze)
        c = (c[0] - THUMB_GAP * np.cos(yaw), c[1] - THUMB_GAP * np.sin(yaw))  # where the hand pinches
        keys = [
            (0.0, OPEN, None, 0.0),
            (0.8, OPEN, (*c, GRASP_HEIGHT + 0.12), 0.0),
            (1.4, BACKSTOP, (*c, GRASP_HEIGHT + 0.12), 0.0),
            (2.2, BACKSTOP, (*c, GRASP_HEIGHT), 0.0),  # the thumb comes down beyond the sponge's end
            (2.6, BACKSTOP, (*c, GRASP_HEIGHT), 0.0),
            (3.6, pinched, (*c, GRASP_HEIGHT), 0.0),
            (4.4, pinched, (*c, GRASP_HEIGHT + TEST_LIFT), 0.0),  # a slow test lift: the pads feel the weight
            (5.4, pinched, (*c, GRASP_HEIGHT + TEST_LIFT), 0.0),
            (6.0, pinched, (*c, LIFT_HEIGHT), 0.0),
            (6.8, pinched, (*c, LIFT_HEIGHT), ROLL),
            (7.4, pinched, (*c, PLACE_HEIGHT), ROLL),
            (7.8, BACKSTOP, (*c, PLACE_HEIGHT), ROLL),  # the index lets go; the thumb stays put, so it cannot flick
            (8.2, BACKSTOP, (*c, PLACE_HEIGHT + 0.05), ROLL),
            (8.8, OPEN, (*c, RETRACT_HEIGHT), ROLL),  # hand out of the camera's view: the last frames show the sponge
        ]
        return ExpertPlan.from_keyframes(keys, self.config.home_arm, GRASP_POINT, yaw)


NOMINAL = Placement(0.06, 0.0, 0.0)
_EVAL_OFFSETS = ring_offsets((0.025, 0.04), yaw=0.12)
CONFIG = TaskConfig(
    name="sponge_flipping",
    description="A sponge lying flat on the table must end balanced on its side.",
    episode_length=95,
    nominal=NOMINAL,
    train_placements=PlacementRange(dx=(-0.04, 0.04), dy=(-0.04, 0.04), dyaw=(-0.17, 0.17), min_offset=0.015),
    eval_placements=tuple(Placement(NOMINAL.x + dx, NOMINAL.y + dy, NOMINAL.yaw + dyaw) for dx, dy, dyaw in _EVAL_OFFSETS),
    # The paper learns the base joints of thumb, index and middle finger; the sponge's placement here moves by
    # up to 4 cm, so the residual also moves the wrist in the table plane.
    residual_dims=(1, 5, 13, 16, 17),
    hand_offset_scale=0.3,
    arm_offset_scale=0.04,
    object_height=SPONGE_HALF[2],
    object_body="sponge",
    nominal_physics=PHYSICS.make(SPONGE_MASS, 1.0),  # the demonstration: a light, grippy (dry) sponge
    physics_range=PHYSICS,
    jitter_eval_placements=tuple(
        Placement(NOMINAL.x + dx, NOMINAL.y + dy, NOMINAL.yaw) for dx, dy, _ in ring_offsets((0.002, 0.004))
    ),
    # Only used when an ablation adds the wrist's rotation dims (19-21): turn about the pinch point.
    arm_rotation_scale=0.5,
    rotation_pivot=tuple(GRASP_POINT),
    home_joints=tuple(OPEN),
    home_arm=tuple(wrist_pose_for_grasp((NOMINAL.x, NOMINAL.y, GRASP_HEIGHT + 0.15), GRASP_POINT)),
)

register_task(CONFIG)(SpongeFlipping)
