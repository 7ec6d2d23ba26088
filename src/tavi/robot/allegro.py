"""Allegro Hand V3 (right) kinematics, joint order and limits.

Numbers are those of the public Allegro V3 description (identical in the Menagerie MJCF and the ManiSkill URDF):
link offsets in metres, joint axes in the parent link frame, joint ranges in radians.

Joint order is the paper's action order: index 0-3, middle 4-7, ring 8-11, thumb 12-15. Within a finger the joints
run from the knuckle (abduction, ``j0``) to the distal joint (``j3``).

Link frames: each finger extends along its local +z and flexes about +y, so the palmar (pad) side is local +x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FINGERS: tuple[str, ...] = ("index", "middle", "ring", "thumb")
FINGER_PREFIX = {"index": "ff", "middle": "mf", "ring": "rf", "thumb": "th"}

#: Finger base (knuckle) frames in the palm frame: position and quaternion (w, x, y, z).
FINGER_BASE = {
    "index": ((0.0, 0.0435, -0.001542), (0.999048, -0.0436194, 0.0, 0.0)),
    "middle": ((0.0, 0.0, 0.0007), (1.0, 0.0, 0.0, 0.0)),
    "ring": ((0.0, -0.0435, -0.001542), (0.999048, 0.0436194, 0.0, 0.0)),
    "thumb": ((-0.0182, 0.019333, -0.045987), (0.477714, -0.521334, -0.521334, -0.477714)),
}

#: Offsets of the child link frames along the chain, per finger: base->proximal, proximal->medial,
#: medial->distal, distal->tip (the fingertip point used for forward kinematics).
FINGER_OFFSETS = {
    "index": ((0.0, 0.0, 0.0164), (0.0, 0.0, 0.054), (0.0, 0.0, 0.0384), (0.0, 0.0, 0.0267)),
    "middle": ((0.0, 0.0, 0.0164), (0.0, 0.0, 0.054), (0.0, 0.0, 0.0384), (0.0, 0.0, 0.0267)),
    "ring": ((0.0, 0.0, 0.0164), (0.0, 0.0, 0.054), (0.0, 0.0, 0.0384), (0.0, 0.0, 0.0267)),
    "thumb": ((-0.027, 0.005, 0.0399), (0.0, 0.0, 0.0177), (0.0, 0.0, 0.0514), (0.0, 0.0, 0.0423)),
}

#: Joint axes (in the frame of the link the joint moves), j0..j3.
FINGER_AXES = {
    "index": ((0, 0, 1), (0, 1, 0), (0, 1, 0), (0, 1, 0)),
    "middle": ((0, 0, 1), (0, 1, 0), (0, 1, 0), (0, 1, 0)),
    "ring": ((0, 0, 1), (0, 1, 0), (0, 1, 0), (0, 1, 0)),
    "thumb": ((-1, 0, 0), (0, 0, 1), (0, 1, 0), (0, 1, 0)),
}

_FINGER_RANGE = ((-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618))
_THUMB_RANGE = ((0.263, 1.396), (-0.105, 1.163), (-0.189, 1.644), (-0.162, 1.719))

JOINT_NAMES: tuple[str, ...] = tuple(f"{FINGER_PREFIX[f]}j{i}" for f in FINGERS for i in range(4))
JOINT_RANGES = np.array([r for f in FINGERS for r in (_THUMB_RANGE if f == "thumb" else _FINGER_RANGE)])
JOINT_LOW = JOINT_RANGES[:, 0].copy()
JOINT_HIGH = JOINT_RANGES[:, 1].copy()
NUM_HAND_JOINTS = 16


@dataclass(frozen=True)
class ActuatorParams:
    """Position servo of one Allegro joint.

    The real hand's motors give about 0.7 N m; MuJoCo Menagerie's gains (kp 24, kv 8, no force limit) go unstable
    at a 2 ms step once the fingers close, so the gains here are lower and the force is limited.
    """

    kp: float = 3.0
    kv: float = 0.1
    force_limit: float = 0.7
    armature: float = 0.001
    damping: float = 0.05


def _quat_to_mat(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _axis_angle(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def fingertip_positions(joints: np.ndarray) -> np.ndarray:
    """Forward kinematics of the four fingertips in the palm frame.

    Args:
        joints: (..., 16) joint angles in radians, in the paper's order.

    Returns:
        (..., 4, 3) fingertip positions in metres (index, middle, ring, thumb), in the palm (hand root) frame.
    """
    q = np.asarray(joints, dtype=float)
    if q.shape[-1] != NUM_HAND_JOINTS:
        raise ValueError(f"fingertip_positions: expected joints of shape (..., 16), got {q.shape}")
    flat = q.reshape(-1, NUM_HAND_JOINTS)
    out = np.empty((flat.shape[0], 4, 3))
    for n, angles in enumerate(flat):
        for fi, finger in enumerate(FINGERS):
            pos, quat = FINGER_BASE[finger]
            p = np.asarray(pos, dtype=float)
            R = _quat_to_mat(quat)
            offsets = FINGER_OFFSETS[finger]
            for j in range(4):
                R = R @ _axis_angle(FINGER_AXES[finger][j], angles[4 * fi + j])
                p = p + R @ np.asarray(offsets[j], dtype=float)
            out[n, fi] = p
    return out.reshape(q.shape[:-1] + (4, 3))
