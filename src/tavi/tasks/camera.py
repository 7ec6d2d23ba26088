"""The fixed RGB camera's pose and calibration. A task may set its own in :attr:`TaskConfig.camera`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraConfig:
    """The fixed RGB camera: resolution and pose (looking at ``target`` from ``pos``, no roll), vertical field of
    view ``fovy`` (degrees) — also its calibration (:meth:`backproject`). Positions in metres, world frame."""

    width: int = 84
    height: int = 84
    pos: tuple[float, float, float] = (0.26, -0.26, 0.27)
    target: tuple[float, float, float] = (0.06, 0.02, 0.0)
    fovy: float = 38.0

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World-frame unit vectors of the image's right and up directions and of the viewing direction."""
        p, t = np.asarray(self.pos, dtype=float), np.asarray(self.target, dtype=float)
        fwd = (t - p) / np.linalg.norm(t - p)
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        return right, np.cross(right, fwd), fwd

    def backproject(self, u: float, v: float, height: float = 0.0) -> np.ndarray:
        """World (x, y) (m) of the point of the horizontal plane ``z = height`` seen at image position (``u``,
        ``v``): fractions of the image's width (from its left) and height (from its top)."""
        right, up, fwd = self.axes()
        f = 1.0 / np.tan(np.radians(self.fovy) / 2)
        ray = fwd + right * (2 * u - 1) * (self.width / self.height) / f + up * (1 - 2 * v) / f
        p = np.asarray(self.pos, dtype=float)
        if ray[2] * (height - p[2]) <= 0:
            raise ValueError(f"image point ({u:.3f}, {v:.3f}) does not look down onto the plane z = {height} m")
        return (p + (height - p[2]) / ray[2] * ray)[:2]
