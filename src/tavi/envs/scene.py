"""Compose the full MuJoCo scene: options, table, light, camera, the hand and a task's objects."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._mujoco import mujoco
from ..robot.model import HandConfig, hand_mjcf
from ..tasks.base import Task

TIMESTEP = 0.002
CONTROL_HZ = 10
SUBSTEPS = int(round(1.0 / (CONTROL_HZ * TIMESTEP)))


@dataclass(frozen=True)
class CameraConfig:
    """The fixed RGB camera: resolution and pose (looking at ``target`` from ``pos``, no roll), vertical field of
    view ``fovy`` (degrees) — also its calibration (:meth:`backproject`)."""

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


def _camera_xml(cam: CameraConfig) -> str:
    right, up, _ = cam.axes()
    p = cam.pos
    xy = " ".join(f"{v:.6g}" for v in (*right, *up))
    return f'<camera name="front" pos="{p[0]:.6g} {p[1]:.6g} {p[2]:.6g}" xyaxes="{xy}" fovy="{cam.fovy}"/>'


def build_scene_xml(task: Task, camera: CameraConfig | None = None, hand: HandConfig | None = None) -> str:
    """The scene's MJCF as a string."""
    cam = camera or CameraConfig()
    cfg = task.config
    h = hand_mjcf(cfg.home_arm[:3], cfg.home_arm[3:], hand)
    return f"""<mujoco model="tavi_{cfg.name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <size memory="8M"/>
  <extension><plugin plugin="mujoco.sensor.touch_grid"/></extension>
  <visual>
    <quality shadowsize="0" offsamples="0" numslices="8" numstacks="4" numquads="1"/>
    <global offwidth="{max(cam.width, 64)}" offheight="{max(cam.height, 64)}"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>
  <default>{h.default}</default>
  <worldbody>
    <light name="top" pos="0 -0.2 1.2" dir="0 0.15 -1" directional="false" diffuse="0.5 0.5 0.5"/>
    <geom name="table" type="box" pos="0 0 -0.02" size="0.45 0.45 0.02" rgba="0.62 0.52 0.42 1" friction="0.8 0.01 0.001"/>
    {_camera_xml(cam)}
    {h.worldbody}
    {task.objects_xml()}
  </worldbody>
  <contact>{h.contact}</contact>
  <equality>{h.equality}</equality>
  <actuator>{h.actuator}</actuator>
  <sensor>{h.sensor}</sensor>
</mujoco>"""


def build_model(task: Task, camera: CameraConfig | None = None, hand: HandConfig | None = None) -> "mujoco.MjModel":
    return mujoco.MjModel.from_xml_string(build_scene_xml(task, camera, hand))
