"""Import MuJoCo with headless rendering configured.

``MUJOCO_GL`` must be set before ``mujoco`` is first imported, otherwise the renderer tries GLFW and fails on a
machine without a display. Every module of the package imports mujoco through here.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import mujoco  # noqa: E402

__all__ = ["mujoco"]
