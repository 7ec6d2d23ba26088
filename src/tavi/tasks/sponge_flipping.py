"""Sponge flipping (paper §V-A): a sponge lying flat on the table must end balanced on its side."""

from __future__ import annotations

import numpy as np

from .._mujoco import mujoco
from .base import ExpertPlan, Physics, Placement, PlacementRange, Task, TaskConfig
from .common import ring_offsets, touches_hand
from .geometry import wrist_pose_for_grasp
from .registry import register_task

#: Sponge half extents (m): length along its x (the pinch axis), width along y (its height once on its side),
#: thickness along z.
SPONGE_HALF = (0.03, 0.0225, 0.0125)
SPONGE_MASS = 0.02

# Scripted expert: a thumb-index pinch along the sponge's length, then a roll of the wrist about that axis.
_REST = [0.0, 0.1, 0.1, 0.1]
_INDEX_OPEN = [0.0, 0.2, 0.6, 0.3]
_INDEX_CLOSED = [0.0, 0.95, 1.44, 1.0]
_THUMB_OPEN = [0.36, 1.16, 0.5, 0.5]
_THUMB_BACKSTOP = [0.6, 1.16, 0.8, 1.4]
OPEN = np.array(_INDEX_OPEN + _REST * 2 + _THUMB_OPEN)
BACKSTOP = np.array(_INDEX_OPEN + _REST * 2 + _THUMB_BACKSTOP)
PINCHED = np.array(_INDEX_CLOSED + _REST * 2 + _THUMB_BACKSTOP)
GRASP_POINT = np.array([0.07, 0.045, -0.011])  # palm frame: between the thumb and index fingertips
GRASP_HEIGHT = 0.016
LIFT_HEIGHT = 0.10
ROLL = -np.pi / 2  # index side down, so the palm stays clear of the table
PLACE_HEIGHT = SPONGE_HALF[1] + 0.0035
RETRACT_HEIGHT = 0.32


class SpongeFlipping(Task):
    def objects_xml(self) -> str:
        hx, hy, hz = SPONGE_HALF
        return (
            f'<body name="sponge" pos="0 0 {hz}"><freejoint name="sponge"/>'
            f'<geom name="sponge_geom" type="box" size="{hx} {hy} {hz}" mass="{SPONGE_MASS}" '
            f'rgba="0.95 0.8 0.15 1" friction="1 0.01 0.001" condim="4"/></body>'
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

    def expert(self, placement: Placement, physics: Physics | None = None) -> ExpertPlan:
        """Pinch the sponge end to end between thumb and index finger, lift it, roll the wrist a quarter turn
        about the pinch axis, set the sponge down on its side and let go."""
        c = (placement.x, placement.y)
        yaw = placement.yaw
        home = np.asarray(self.config.home_arm)
        keys = [
            (0.0, OPEN, None, 0.0),
            (0.8, OPEN, (*c, GRASP_HEIGHT + 0.12), 0.0),
            (1.4, BACKSTOP, (*c, GRASP_HEIGHT + 0.12), 0.0),
            (2.4, BACKSTOP, (*c, GRASP_HEIGHT), 0.0),
            (3.6, PINCHED, (*c, GRASP_HEIGHT), 0.0),
            (4.4, PINCHED, (*c, LIFT_HEIGHT), 0.0),
            (5.6, PINCHED, (*c, LIFT_HEIGHT), ROLL),
            (6.4, PINCHED, (*c, PLACE_HEIGHT), ROLL),
            (7.0, OPEN, (*c, PLACE_HEIGHT), ROLL),
            (7.8, OPEN, (*c, PLACE_HEIGHT + 0.05), ROLL),
            (8.6, OPEN, (*c, RETRACT_HEIGHT), ROLL),  # hand out of the camera's view: the last frames show the sponge
        ]
        times = np.array([k[0] for k in keys])
        actions = np.array(
            [
                np.concatenate([j, home if p is None else wrist_pose_for_grasp(p, GRASP_POINT, yaw, roll)])
                for _, j, p, roll in keys
            ]
        )
        return ExpertPlan(times, actions)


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
    residual_dims=(0, 4, 12, 16, 17),
    hand_offset_scale=0.3,
    arm_offset_scale=0.04,
    object_height=SPONGE_HALF[2],
    object_body="sponge",
    # Only used when an ablation adds the wrist's rotation dims (19-21): turn about the pinch point.
    arm_rotation_scale=0.5,
    rotation_pivot=tuple(GRASP_POINT),
    home_joints=tuple(OPEN),
    home_arm=tuple(wrist_pose_for_grasp((NOMINAL.x, NOMINAL.y, GRASP_HEIGHT + 0.15), GRASP_POINT)),
)

register_task(CONFIG)(SpongeFlipping)
