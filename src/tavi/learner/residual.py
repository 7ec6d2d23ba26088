"""The residual policy's action: base action (open-loop replay of the demo) plus a masked, scaled offset.

Offsets are produced in units of the actor's output range [-1, 1]:

- hand joints (dims 0-15): ``base + out * scale``, radians;
- arm position (dims 16-18): ``base + out * scale``, metres;
- arm rotation (dims 19-21 of the offset): a rotation vector ``out * scale`` (radians, world frame) composed
  with the base orientation, ``q = exp(rotvec) ⊗ q_base``, so the quaternion stays unit. Offset dim 22 is unused
  and must be masked out. The rotation turns the hand about a ``pivot`` given in the palm frame (default: the
  palm's origin), e.g. the point between the fingertips where the task grasps, so that turning the hand does not
  also move its grasp: the palm position moves by ``(I - R) R_base pivot``.

The mask zeroes the dimensions the residual may not change. The result is clipped to the robot's limits, and
:func:`executed_offset` turns the executed action back into the offset the critic should learn on.
"""

from __future__ import annotations

import numpy as np

from ..tasks.base import ACTION_DIM

#: The action layout (23,): hand joint targets (rad), wrist position (m), wrist orientation quaternion (w, x, y, z).
#: Offsets use the same dims except the rotation, a rotation vector in dims 19-21 (dim 22 unused).
HAND_DIMS = slice(0, 16)
ARM_POS_DIMS = slice(16, 19)
ARM_ROT_DIMS = slice(19, 22)
ARM_DIMS = slice(16, 22)


def quat_mul(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = q1
    w2, x2, y2, z2 = q2
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def rotvec_to_quat(v: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.asarray(v) / angle
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _pivot_shift(base: np.ndarray, rotvec: np.ndarray, pivot) -> np.ndarray:
    """Palm translation that keeps the pivot (palm frame) in place when the hand turns by ``rotvec``."""
    if pivot is None or not np.any(rotvec):
        return np.zeros(3)
    r_off = quat_to_mat(rotvec_to_quat(rotvec))
    return (np.eye(3) - r_off) @ quat_to_mat(base[19:]) @ np.asarray(pivot, dtype=np.float64)


def check_mask(mask: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(mask, dtype=np.float64)
    s = np.asarray(scale, dtype=np.float64)
    if m.shape != (ACTION_DIM,) or s.shape != (ACTION_DIM,):
        raise ValueError(f"offset mask and scale must have shape ({ACTION_DIM},), got {m.shape} and {s.shape}")
    if m[22] != 0:
        raise ValueError("offset dim 22 is unused (rotation offsets are dims 19-21) and must be masked out")
    return m, s


def compose_action(
    base: np.ndarray, out: np.ndarray, scale: np.ndarray, mask: np.ndarray, low: np.ndarray, high: np.ndarray,
    pivot: np.ndarray | None = None,
) -> np.ndarray:
    """Executed 23-d action for a base action and the actor's output ``out`` in [-1, 1]^23."""
    m, s = check_mask(mask, scale)
    off = np.clip(np.asarray(out, dtype=np.float64), -1.0, 1.0) * s * m
    base = np.asarray(base, dtype=np.float64)
    a = base.copy()
    a[:19] = base[:19] + off[:19]
    a[ARM_POS_DIMS] += _pivot_shift(base, off[ARM_ROT_DIMS], pivot)
    if np.any(off[ARM_ROT_DIMS] != 0):
        qb = base[19:] / np.linalg.norm(base[19:])
        a[19:] = quat_mul(rotvec_to_quat(off[ARM_ROT_DIMS]), qb)
    a[:19] = np.clip(a[:19], low[:19], high[:19])
    a[19:] /= np.linalg.norm(a[19:])
    return a


def executed_offset(
    base: np.ndarray, action: np.ndarray, out: np.ndarray, scale: np.ndarray, mask: np.ndarray,
    pivot: np.ndarray | None = None,
) -> np.ndarray:
    """The actor-unit offset that produced ``action`` after clipping (what the critic should see).

    Position dims are recovered from the executed action (less the pivot's shift); rotation dims are never clipped
    and are taken from ``out``; masked dims are 0.
    """
    m, s = check_mask(mask, scale)
    res = np.zeros(ACTION_DIM)
    res[ARM_ROT_DIMS] = np.clip(np.asarray(out)[ARM_ROT_DIMS], -1, 1) * m[ARM_ROT_DIMS]
    base = np.asarray(base, dtype=np.float64)
    moved = np.asarray(action, dtype=np.float64)[:19] - base[:19]
    moved[ARM_POS_DIMS] -= _pivot_shift(base, res[ARM_ROT_DIMS] * s[ARM_ROT_DIMS], pivot)
    lin = (m[:19] > 0) & (s[:19] > 0)
    res[:19][lin] = moved[lin] / s[:19][lin]
    return res


#: N of total pad normal force above which a demonstration touches the object (its reach ends, its wrist is where
#: the wrist prior reads it).
TOUCH_THRESHOLD = 0.5


def reach_window(base_z: np.ndarray, touch: np.ndarray, fade: int = 10, rise: float = 0.01,
                 threshold: float = TOUCH_THRESHOLD) -> np.ndarray:
    """Per-step weight of the arm offsets that confines them to the demonstration's reach and grasp.

    The demonstration first touches the object at the first step whose total normal tactile force exceeds
    ``threshold`` (N); it lifts it at the first later step whose wrist target ``base_z`` (m) has risen ``rise``
    above its lowest value since that contact. The weight is 1 up to the lift and then fades linearly to 0 over
    ``fade`` steps, so that a shifted grasp is carried back onto the demonstration's own path: what the hand does
    with the object afterwards (set it down, put it in the cup) happens where the demonstration did it — which is
    also what matching the demonstration's last frame rewards. Without contact in the demonstration the weight is 1
    throughout.

    Args:
        base_z: (T,) wrist height targets of the demonstration's actions.
        touch: (T,) total normal tactile force of the demonstration's observations after each action.
    """
    z, f = np.asarray(base_z, dtype=np.float64), np.asarray(touch, dtype=np.float64)
    if z.ndim != 1 or f.shape != z.shape or len(z) == 0:
        raise ValueError(f"base_z and touch must be equal-length 1-d arrays, got {z.shape} and {f.shape}")
    w = np.ones(len(z))
    contact = np.flatnonzero(f > threshold)
    if len(contact) == 0:
        return w
    lowest = np.minimum.accumulate(z[contact[0]:])
    risen = np.flatnonzero(z[contact[0]:] > lowest + rise)
    if len(risen) == 0:
        return w
    lift = contact[0] + int(risen[0])
    t = np.arange(len(z))
    return np.clip(1.0 - (t - lift) / max(fade, 1), 0.0, 1.0)


def demo_reach_window(actions: np.ndarray, observations: list[dict], **kwargs) -> np.ndarray:
    """:func:`reach_window` of a recorded demonstration: its wrist height targets and, after each action, the total
    normal force on its tactile pads."""
    touch = np.array([np.abs(o["tactile"][..., 2]).sum() for o in observations[1:]])
    return reach_window(np.asarray(actions)[:, 18], touch, **kwargs)
