"""Small rotation helpers shared by the tasks' scripted experts."""

from __future__ import annotations

import numpy as np

from .._mujoco import mujoco
from ..robot.model import PALM_DOWN_QUAT


def rot_x(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def quat_to_mat(q) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=float))
    return m.reshape(3, 3)


def mat_to_quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, dtype=float).reshape(-1))
    return q


PALM_DOWN = quat_to_mat(PALM_DOWN_QUAT)


def wrist_pose_for_grasp(center, grasp_point, yaw: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Palm pose (xyz, quaternion) that puts the hand's grasp point at ``center``.

    The hand starts palm-down with fingers along world +x, is rolled by ``roll`` about world x (the fingers'
    direction) and then turned by ``yaw`` about world z.

    Args:
        center: (3,) where the grasp point should be, world frame (m).
        grasp_point: (3,) the grasp point in the palm frame (m).
    """
    R = rot_z(yaw) @ rot_x(roll) @ PALM_DOWN
    return np.concatenate([np.asarray(center, dtype=float) - R @ np.asarray(grasp_point, dtype=float), mat_to_quat(R)])
