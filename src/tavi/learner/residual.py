"""The residual policy's action: base action (open-loop replay of the demo) plus a masked, scaled offset.

Offsets are produced in units of the actor's output range [-1, 1]:

- hand joints (dims 0-15): ``base + out * scale``, radians;
- arm position (dims 16-18): ``base + out * scale``, metres;
- arm rotation (dims 19-21 of the offset): a rotation vector ``out * scale`` (radians, world frame) composed
  with the base orientation, ``q = exp(rotvec) ⊗ q_base``, so the quaternion stays unit. Offset dim 22 is unused
  and must be masked out.

The mask zeroes the dimensions the residual may not change. The result is clipped to the robot's limits, and
:func:`executed_offset` turns the executed action back into the offset the critic should learn on.
"""

from __future__ import annotations

import numpy as np

from ..tasks.base import ACTION_DIM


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


def check_mask(mask: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(mask, dtype=np.float64)
    s = np.asarray(scale, dtype=np.float64)
    if m.shape != (ACTION_DIM,) or s.shape != (ACTION_DIM,):
        raise ValueError(f"offset mask and scale must have shape ({ACTION_DIM},), got {m.shape} and {s.shape}")
    if m[22] != 0:
        raise ValueError("offset dim 22 is unused (rotation offsets are dims 19-21) and must be masked out")
    return m, s


def compose_action(
    base: np.ndarray, out: np.ndarray, scale: np.ndarray, mask: np.ndarray, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """Executed 23-d action for a base action and the actor's output ``out`` in [-1, 1]^23."""
    m, s = check_mask(mask, scale)
    off = np.clip(np.asarray(out, dtype=np.float64), -1.0, 1.0) * s * m
    base = np.asarray(base, dtype=np.float64)
    a = base.copy()
    a[:19] = base[:19] + off[:19]
    if np.any(off[19:22] != 0):
        qb = base[19:] / np.linalg.norm(base[19:])
        a[19:] = quat_mul(rotvec_to_quat(off[19:22]), qb)
    a[:19] = np.clip(a[:19], low[:19], high[:19])
    a[19:] /= np.linalg.norm(a[19:])
    return a


def executed_offset(
    base: np.ndarray, action: np.ndarray, out: np.ndarray, scale: np.ndarray, mask: np.ndarray
) -> np.ndarray:
    """The actor-unit offset that produced ``action`` after clipping (what the critic should see).

    Position dims are recovered from the executed action; rotation dims are never clipped and are taken from
    ``out``; masked dims are 0.
    """
    m, s = check_mask(mask, scale)
    res = np.zeros(ACTION_DIM)
    lin = (m[:19] > 0) & (s[:19] > 0)
    res[:19][lin] = (np.asarray(action)[:19][lin] - np.asarray(base)[:19][lin]) / s[:19][lin]
    res[19:22] = np.clip(np.asarray(out)[19:22], -1, 1) * m[19:22]
    return res
