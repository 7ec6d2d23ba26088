"""The 15 tactile pads: layout, pad frames, and reading MuJoCo's ``touch_grid`` sensors.

Pad order (index into the first axis of every tactile array) follows the XELA/T-Dex convention used by the
reference recordings: the thumb's three pads first, then four pads for each of index, middle and ring finger. Within
a finger the pads run from the palm outwards, the fingertip last::

     0 thumb_medial    1 thumb_distal    2 thumb_tip
     3 index_proximal  4 index_medial    5 index_distal    6 index_tip
     7 middle_proximal 8 middle_medial   9 middle_distal  10 middle_tip
    11 ring_proximal  12 ring_medial    13 ring_distal    14 ring_tip

Each pad is a 4x4 grid of taxels with a 3-axis force each. A reading has shape ``(15, 4, 4, 3)``, float32, newtons,
indexed ``[pad, i, j, axis]``:

- pad frame: ``z`` is the outward surface normal, ``x`` points along the finger towards its tip, ``y = z × x``;
- ``i`` runs along the pad's ``x`` (palm side first, tip side last), ``j`` along the pad's ``y``;
- axes ``(x, y, z)`` as on a XELA uSkin sensor: ``x`` and ``y`` are the shear force the object exerts on the pad,
  ``z`` the normal force, positive when the pad is pressed.

A fingertip pad's frame is tilted 40 degrees from the palmar normal towards the tip, so that its window (±70°)
covers the pulp and the end of the rounded fingertip. Its ``z`` is the force along that central axis, not along
the local surface normal: near the rim of the window a contact with friction can read a small negative ``z``
(measured: -0.25 N for a 1 N press 63° off the axis with 0.8 N of friction). The flat pads do not have this.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._mujoco import mujoco

NUM_PADS = 15
TAXELS = (4, 4)
TACTILE_SHAPE = (NUM_PADS, 4, 4, 3)
SENSOR_PREFIX = "tactile_"


@dataclass(frozen=True)
class PadSpec:
    """Where a pad sits on its link.

    ``kind`` is ``"flat"`` (a pad on the palmar face of a phalanx) or ``"tip"`` (the rounded fingertip).
    ``center`` is the pad centre along the link's z axis, ``half_length``/``half_width`` its extent along the link
    (z) and across it (y), in metres. Tip pads ignore the extents and use a wide tilted window.
    """

    name: str
    finger: str
    link: str
    kind: str
    center: float
    half_length: float = 0.0
    half_width: float = 0.011


PADS: tuple[PadSpec, ...] = (
    PadSpec("thumb_medial", "thumb", "medial", "flat", 0.0257, 0.012),
    PadSpec("thumb_distal", "thumb", "distal", "flat", 0.011, 0.008),
    PadSpec("thumb_tip", "thumb", "distal", "tip", 0.0383),
    *(
        spec
        for finger in ("index", "middle", "ring")
        for spec in (
            PadSpec(f"{finger}_proximal", finger, "proximal", "flat", 0.027, 0.012),
            PadSpec(f"{finger}_medial", finger, "medial", "flat", 0.0192, 0.010),
            PadSpec(f"{finger}_distal", finger, "distal", "flat", 0.007, 0.006),
            PadSpec(f"{finger}_tip", finger, "distal", "tip", 0.0227),
        )
    ),
)
PAD_NAMES: tuple[str, ...] = tuple(p.name for p in PADS)
assert len(PADS) == NUM_PADS


def sensor_addresses(model: "mujoco.MjModel") -> np.ndarray:
    """Start index into ``data.sensordata`` of each pad's 48 values, in pad order."""
    adr = []
    for name in PAD_NAMES:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, SENSOR_PREFIX + name)
        if sid < 0:
            raise ValueError(f"model has no tactile sensor named {SENSOR_PREFIX + name!r}")
        if model.sensor_dim[sid] != 48:
            raise ValueError(f"tactile sensor {name!r} has {model.sensor_dim[sid]} values, expected 48 (4x4x3)")
        adr.append(model.sensor_adr[sid])
    return np.asarray(adr)


def raw_to_pad_frame(raw: np.ndarray) -> np.ndarray:
    """Convert touch_grid output to the documented pad-frame layout.

    Args:
        raw: (15, 48) sensordata slices; per pad touch_grid's ``[channel, row, col]`` with channels
            (normal, site x, site y), rows along the site's +y and columns along its +x.

    Returns:
        (15, 4, 4, 3) float32 ``[pad, i, j, (x, y, z)]`` as documented in this module.
    """
    r = np.asarray(raw, dtype=np.float32).reshape(NUM_PADS, 3, 4, 4)
    # site x == pad x, site y == -pad y; column index follows site x (-> i), row follows site y (-> reversed j).
    normal, shear_x, shear_y = r[:, 0], r[:, 1], -r[:, 2]
    stacked = np.stack([shear_x, shear_y, normal], axis=-1)  # [pad, row, col, axis]
    return np.ascontiguousarray(stacked.transpose(0, 2, 1, 3)[:, :, ::-1, :])


def read_tactile(model: "mujoco.MjModel", data: "mujoco.MjData", addresses: np.ndarray | None = None) -> np.ndarray:
    """Current tactile reading, ``(15, 4, 4, 3)`` float32 newtons in pad frames."""
    adr = sensor_addresses(model) if addresses is None else addresses
    raw = np.stack([data.sensordata[a : a + 48] for a in adr])
    return raw_to_pad_frame(raw)
