"""Compose the full MuJoCo scene: options, table, light, camera, the hand and a task's objects.

:class:`CameraConfig` lives in :mod:`tavi.tasks.camera` (a task may set its own) and is re-exported here."""

from __future__ import annotations

from .._mujoco import mujoco
from ..robot.model import HandConfig, hand_mjcf
from ..tasks.base import Task
from ..tasks.camera import CameraConfig

TIMESTEP = 0.002
CONTROL_HZ = 10
SUBSTEPS = int(round(1.0 / (CONTROL_HZ * TIMESTEP)))

__all__ = ["CONTROL_HZ", "SUBSTEPS", "TIMESTEP", "CameraConfig", "build_model", "build_scene_xml"]


def _camera_xml(cam: CameraConfig) -> str:
    right, up, _ = cam.axes()
    p = cam.pos
    xy = " ".join(f"{v:.6g}" for v in (*right, *up))
    return f'<camera name="front" pos="{p[0]:.6g} {p[1]:.6g} {p[2]:.6g}" xyaxes="{xy}" fovy="{cam.fovy}"/>'


def build_scene_xml(task: Task, camera: CameraConfig | None = None, hand: HandConfig | None = None) -> str:
    """The scene's MJCF as a string."""
    cam = camera or task.config.camera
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
  <actuator>{h.actuator}{task.actuators_xml()}</actuator>
  <sensor>{h.sensor}</sensor>
</mujoco>"""


def build_model(task: Task, camera: CameraConfig | None = None, hand: HandConfig | None = None) -> "mujoco.MjModel":
    return mujoco.MjModel.from_xml_string(build_scene_xml(task, camera, hand))
