"""The fixed RGB camera's pose and calibration (a task may set its own in :attr:`TaskConfig.camera`), and the
moves of it that the camera experiment (paper Table IV) makes: :class:`CameraShift`, :func:`parse_camera_shift`."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .geometry import mat_to_quat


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

    def project(self, xyz) -> tuple[float, float] | None:
        """Image position (``u``, ``v``) of the world point ``xyz`` (m): fractions of the image's width (from its
        left) and height (from its top), inside the image when both lie in [0, 1] (the inverse of
        :meth:`backproject`); None for a point not in front of the camera."""
        right, up, fwd = self.axes()
        d = np.asarray(xyz, dtype=float) - np.asarray(self.pos, dtype=float)
        depth = float(d @ fwd)
        if depth <= 0:
            return None
        f = 1.0 / np.tan(np.radians(self.fovy) / 2)
        u = (float(d @ right) / depth * f * self.height / self.width + 1) / 2
        return float(u), float((1 - float(d @ up) / depth * f) / 2)

    def moved(self, offset, yaw: float = 0.0) -> "CameraConfig":
        """This camera moved by ``offset`` (3,) m in its own frame — along the image's right, up and viewing
        directions (:meth:`axes`) — and its viewing direction then turned by ``yaw`` degrees about the vertical
        through the moved camera (positive: to the left, counter-clockwise seen from above). Still no roll."""
        right, up, fwd = self.axes()
        d = np.asarray(offset, dtype=float)
        pos = np.asarray(self.pos, dtype=float) + d[0] * right + d[1] * up + d[2] * fwd
        a = np.radians(yaw)
        view = np.asarray(self.target, dtype=float) - np.asarray(self.pos, dtype=float)
        view = np.array([np.cos(a) * view[0] - np.sin(a) * view[1], np.sin(a) * view[0] + np.cos(a) * view[1], view[2]])
        return replace(self, pos=tuple(float(v) for v in pos), target=tuple(float(v) for v in pos + view))

    def quat(self) -> np.ndarray:
        """(4,) MuJoCo orientation (w, x, y, z) of this camera: x the image's right, y its up, z backwards."""
        right, up, fwd = self.axes()
        return np.asarray(mat_to_quat(np.stack([right, up, -fwd], axis=1)), dtype=float)


# ------------------------------------------------------------------------------------------------ camera shifts
#: The camera moves of the paper's Table IV (bowl unstacking): the expert demo is recorded from the calibrated
#: view, the policy trained and evaluated with the camera moved. The paper gives only the sizes ("~2cm",
#: "~2-10cm", "~12cm+orientation"); the directions and the 10-degree turn are ours.
CAMERA_SHIFTS = ("none", "2cm", "2-10cm", "12cm+rotation")
#: Limits of a custom ``RIGHT,UP,FORWARD[,YAW]`` shift: metres per axis, degrees of yaw.
MAX_SHIFT_M = 0.3
MAX_SHIFT_YAW = 45.0


@dataclass(frozen=True)
class CameraShift:
    """A move of the env's camera away from the task's calibrated pose, the same in every episode or drawn anew in
    each. It moves what the policy and the reward see; the calibration the env reports (``TaviEnv.camera``) stays
    the task's — the camera was moved, not recalibrated — and recorded demonstrations are not affected.

    Attributes:
        name: the preset's name (:data:`CAMERA_SHIFTS`) or the custom text it was parsed from.
        offset: (3,) m in the camera's own frame: along the image's right, up and viewing directions.
        distance: ``(low, high)`` m: each episode moves the camera this far (uniform) in a uniformly random 3-D
            direction instead of by ``offset``; None: a fixed shift.
        yaw: degrees, the view turned about the vertical after the move (:meth:`CameraConfig.moved`).
    """

    name: str = "none"
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distance: tuple[float, float] | None = None
    yaw: float = 0.0

    @property
    def is_none(self) -> bool:
        return self.distance is None and not any(self.offset) and self.yaw == 0.0

    @property
    def per_episode(self) -> bool:
        """Whether every episode draws its own move."""
        return self.distance is not None

    def draw(self, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        """One episode's move: ``(offset (3,) m in the camera frame, yaw deg)``; ``rng`` is used only by a
        per-episode shift."""
        if self.distance is None:
            return np.asarray(self.offset, dtype=float), self.yaw
        v = rng.normal(size=3)
        return v / np.linalg.norm(v) * rng.uniform(*self.distance), self.yaw

    def apply(self, camera: CameraConfig, rng: np.random.Generator) -> CameraConfig:
        """``camera`` moved by one draw of this shift."""
        offset, yaw = self.draw(rng)
        return camera.moved(offset, yaw)


_PRESETS = {
    "none": CameraShift("none"),
    "2cm": CameraShift("2cm", offset=(0.02, 0.0, 0.0)),
    "2-10cm": CameraShift("2-10cm", distance=(0.02, 0.10)),
    "12cm+rotation": CameraShift("12cm+rotation", offset=(0.12, 0.0, 0.0), yaw=10.0),
}


def parse_camera_shift(text) -> CameraShift:
    """A :class:`CameraShift` from a preset name (:data:`CAMERA_SHIFTS`) or ``RIGHT,UP,FORWARD[,YAW]`` (metres in
    the camera's frame, degrees; e.g. ``0.05,0,0,5``); a :class:`CameraShift` is returned as it is.

    Raises:
        ValueError: anything else, or a custom shift beyond :data:`MAX_SHIFT_M` / :data:`MAX_SHIFT_YAW`.
    """
    if isinstance(text, CameraShift):
        return text
    expected = (f"expected one of {', '.join(CAMERA_SHIFTS)} or RIGHT,UP,FORWARD[,YAW] (m in the camera's frame, "
                f"deg; e.g. 0.05,0,0,5)")
    if not isinstance(text, str):
        raise ValueError(f"camera_shift: {expected}, got {text!r}")
    if text in _PRESETS:
        return _PRESETS[text]
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"camera_shift: {expected}, got {text!r}") from None
    if len(values) not in (3, 4) or not all(np.isfinite(values)):
        raise ValueError(f"camera_shift: {expected}, got {text!r}")
    if any(abs(v) > MAX_SHIFT_M for v in values[:3]):
        raise ValueError(f"camera_shift {text!r}: each move must be within ±{MAX_SHIFT_M} m")
    yaw = values[3] if len(values) == 4 else 0.0
    if abs(yaw) > MAX_SHIFT_YAW:
        raise ValueError(f"camera_shift {text!r}: yaw must be within ±{MAX_SHIFT_YAW} degrees")
    return CameraShift(text, offset=tuple(values[:3]), yaw=yaw)
