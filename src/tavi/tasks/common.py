"""Helpers shared by the task files: hand poses by finger, contact queries, evaluation rings."""

from __future__ import annotations

import numpy as np

from .._mujoco import mujoco


def hand_pose(index, middle, ring, thumb) -> np.ndarray:
    """(16,) hand joint targets (rad) in the paper's order from four 4-joint finger poses (knuckle ``j0`` first)."""
    parts = [np.asarray(p, dtype=float).reshape(4) for p in (index, middle, ring, thumb)]
    return np.concatenate(parts)


#: Named finger poses (j0..j3, rad) that several tasks use.
FINGER_REST = (0.0, 0.3, 0.3, 0.3)
FINGER_CURLED = (0.0, 0.1, 0.1, 0.1)


def hand_body_ids(model) -> np.ndarray:
    """Ids of all bodies of the hand (those under ``hand_root``)."""
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand_root")
    return np.flatnonzero(model.body_rootid == root)


def touches_hand(model, data, body_id: int) -> bool:
    """Whether body ``body_id`` is in contact with any part of the hand now."""
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand_root")
    for c in data.contact[: data.ncon]:
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        if body_id in (b1, b2):
            other = b2 if b1 == body_id else b1
            if model.body_rootid[other] == root:
                return True
    return False


def hand_contact_force(model, data, body_id: int) -> tuple[float, float]:
    """Total normal and tangential contact force (N) between the hand and body ``body_id`` now (sums of the
    magnitudes over all hand-object contacts)."""
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand_root")
    f6 = np.zeros(6)
    normal = shear = 0.0
    for i in range(data.ncon):
        c = data.contact[i]
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        if body_id in (b1, b2) and model.body_rootid[b2 if b1 == body_id else b1] == root:
            mujoco.mj_contactForce(model, data, i, f6)
            normal += f6[0]
            shear += float(np.hypot(f6[1], f6[2]))
    return normal, shear


def ring_offsets(radii, yaw: float = 0.0, phase: float = 0.3) -> tuple[tuple[float, float, float], ...]:
    """Ten (dx m, dy m, dyaw rad) offsets on rings around a nominal placement: offset ``k`` at radius
    ``radii[k % len(radii)]`` and angle ``2πk/10 + phase``, yaw ``+yaw``, ``-yaw``, ``0`` in turn."""
    out = []
    for k in range(10):
        r = radii[k % len(radii)]
        a = 2 * np.pi * k / 10 + phase
        out.append((r * np.cos(a), r * np.sin(a), yaw * (1, -1, 0)[k % 3]))
    return tuple(out)
