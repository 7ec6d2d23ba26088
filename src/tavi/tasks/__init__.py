"""The paper's tasks, by name. Every module of this package is imported, so a task file registers itself
(:func:`~tavi.tasks.registry.register_task`)."""

from __future__ import annotations

import importlib
import pkgutil

from .base import (
    ACTION_DIM,
    ACTION_NAMES,
    ORIGINAL_OBJECT,
    VARIATIONS,
    Condition,
    ExpertPlan,
    Physics,
    PhysicsRange,
    Placement,
    PlacementRange,
    Task,
    TaskConfig,
    TaskObject,
)
from .camera import CameraConfig
from .registry import _REGISTRY, check_object, env_id, make_task, object_names, register_task, task_names

_NOT_TASKS = {"base", "camera", "common", "geometry", "registry", "touch"}
for _m in pkgutil.iter_modules(__path__):
    if _m.name not in _NOT_TASKS and not _m.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_m.name}")

DEFAULT_TASK = "sponge_flipping"
#: Names of the registered tasks (the registry's order).
TASK_NAMES: tuple[str, ...] = task_names()

__all__ = [
    "ACTION_DIM",
    "ACTION_NAMES",
    "DEFAULT_TASK",
    "ORIGINAL_OBJECT",
    "TASK_NAMES",
    "VARIATIONS",
    "CameraConfig",
    "Condition",
    "ExpertPlan",
    "Physics",
    "PhysicsRange",
    "Placement",
    "PlacementRange",
    "Task",
    "TaskConfig",
    "TaskObject",
    "check_object",
    "env_id",
    "make_task",
    "object_names",
    "register_task",
]
