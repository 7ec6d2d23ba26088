"""Peg insertion (paper §V-A): pick up a peg and put it into a cup that stays at a fixed place."""

from __future__ import annotations

import numpy as np

from .._mujoco import mujoco
from .base import ExpertPlan, Physics, Placement, PlacementRange, Task, TaskConfig
from .common import ring_offsets
from .geometry import wrist_pose_for_grasp
from .registry import register_task

# Scripted expert: hand poses (16 joints, paper order) and the grasp point between thumb and middle finger.
_REST = [0.0, 0.3, 0.3, 0.3]
_FINGERS_OPEN = [0.0, 0.4, 1.0, 0.3]
_FINGERS_CLOSED = [0.0, 1.0, 1.4, 1.0]
_THUMB_OPEN = [1.3, 0.53, 0.4, 0.3]
_THUMB_BACKSTOP = [1.4, 0.63, 0.42, 1.72]  # tip behind the peg: the peg is pushed against it, so it cannot topple
_THUMB_CLOSED = [1.3, 0.53, 1.1, 1.2]
OPEN = np.array(_FINGERS_OPEN * 2 + _REST + _THUMB_OPEN)
BACKSTOP = np.array(_FINGERS_OPEN * 2 + _REST + _THUMB_BACKSTOP)
PRESSED = np.array(_FINGERS_CLOSED * 2 + _REST + _THUMB_BACKSTOP)
CLOSED = np.array(_FINGERS_CLOSED * 2 + _REST + _THUMB_CLOSED)
GRASP_POINT = np.array([0.07, 0.0, 0.0])  # palm frame: 7 cm palmar of the knuckles, where thumb and middle meet
GRASP_HEIGHT = 0.05
CARRY_HEIGHT = 0.17
RELEASE_HEIGHT = 0.10
RETRACT_HEIGHT = 0.32

PEG_RADIUS = 0.015
PEG_HALF_HEIGHT = 0.045
CUP_POS = (0.06, 0.12)
CUP_INNER_RADIUS = 0.032
CUP_WALL = 0.006
CUP_HEIGHT = 0.06


class PegInsertion(Task):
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
            f'<body name="peg" pos="0 0 {PEG_HALF_HEIGHT}"><freejoint name="peg"/>'
            f'<geom name="peg_geom" type="cylinder" size="{PEG_RADIUS} {PEG_HALF_HEIGHT}" mass="0.05" '
            f'rgba="0.85 0.2 0.15 1" friction="1 0.01 0.001" condim="4"/></body>'
        )

    def _peg_qpos_adr(self, model) -> int:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "peg")
        return int(model.jnt_qposadr[jid])

    def place_objects(self, model, data, placement: Placement) -> None:
        a = self._peg_qpos_adr(model)
        data.qpos[a : a + 3] = (placement.x, placement.y, PEG_HALF_HEIGHT)
        data.qpos[a + 3 : a + 7] = (np.cos(placement.yaw / 2), 0.0, 0.0, np.sin(placement.yaw / 2))

    def success(self, model, data) -> bool:
        a = self._peg_qpos_adr(model)
        p = data.qpos[a : a + 3]
        inside = np.hypot(p[0] - CUP_POS[0], p[1] - CUP_POS[1]) < CUP_INNER_RADIUS
        return bool(inside and p[2] < CUP_HEIGHT + PEG_HALF_HEIGHT * 0.5)

    def progress(self, model, data):
        """1 − min(1, |p − g| / |p₀ − g|): p the peg centre, g its centre when standing in the cup, p₀ at reset."""
        bid = self.object_body_id(model)
        goal = np.array([CUP_POS[0], CUP_POS[1], PEG_HALF_HEIGHT + 0.006])
        d0 = max(float(np.linalg.norm(data.xpos[bid] - goal)), 1e-3)
        return lambda: float(1.0 - min(1.0, np.linalg.norm(data.xpos[bid] - goal) / d0))

    def expert(self, placement: Placement, physics: Physics | None = None) -> ExpertPlan:
        """Reach over the peg, put the thumb behind it, push it onto the thumb with index and middle finger,
        squeeze, lift, carry it over the cup, lower and let go."""
        p = (placement.x, placement.y)
        cup = CUP_POS
        home = np.asarray(self.config.home_arm)
        keys = [
            (0.0, OPEN, None),
            (1.0, OPEN, (*p, GRASP_HEIGHT + 0.12)),
            (2.2, OPEN, (*p, GRASP_HEIGHT)),
            (2.8, BACKSTOP, (*p, GRASP_HEIGHT)),
            (3.6, PRESSED, (*p, GRASP_HEIGHT)),
            (4.0, CLOSED, (*p, GRASP_HEIGHT)),
            (5.0, CLOSED, (*p, CARRY_HEIGHT)),
            (6.4, CLOSED, (*cup, CARRY_HEIGHT)),
            (7.2, CLOSED, (*cup, RELEASE_HEIGHT)),
            (7.7, OPEN, (*cup, RELEASE_HEIGHT)),
            (8.2, OPEN, (*cup, RELEASE_HEIGHT + 0.05)),
            (9.0, OPEN, (*cup, RETRACT_HEIGHT)),  # hand out of the camera's view: the last frames show the result
        ]
        times = np.array([k[0] for k in keys])
        actions = np.array(
            [np.concatenate([j, home if c is None else wrist_pose_for_grasp(c, GRASP_POINT)]) for _, j, c in keys]
        )
        return ExpertPlan(times, actions)


NOMINAL = Placement(0.06, -0.08)
CONFIG = TaskConfig(
    name="peg_insertion",
    description="Pick up a peg and put it into a cup that stays at a fixed place.",
    episode_length=95,
    nominal=NOMINAL,
    train_placements=PlacementRange(dx=(-0.05, 0.05), dy=(-0.05, 0.05), min_offset=0.02),
    eval_placements=tuple(Placement(NOMINAL.x + dx, NOMINAL.y + dy, 0.0) for dx, dy, _ in ring_offsets((0.03, 0.045))),
    # The paper learns the base joints of all fingers; placements here move the peg by up to 5 cm, which
    # finger joints alone cannot reach, so the residual also moves the wrist in the table plane.
    residual_dims=(0, 4, 8, 12, 16, 17),
    hand_offset_scale=0.1,
    arm_offset_scale=0.05,
    object_height=PEG_HALF_HEIGHT,
    object_body="peg",
    home_joints=tuple(OPEN),
    home_arm=tuple(wrist_pose_for_grasp((NOMINAL.x, NOMINAL.y, GRASP_HEIGHT + 0.15), GRASP_POINT)),
)

register_task(CONFIG)(PegInsertion)
