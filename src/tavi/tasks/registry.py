"""The task registry: a task file registers its class and default configuration with :func:`register_task`.

Adding a task is one file in ``tavi/tasks/``: a :class:`~tavi.tasks.base.Task` subclass decorated with
``@register_task(CONFIG)``. ``tavi.tasks`` imports every module of the package, so the task is then known to
:func:`make_task`, ``TASK_NAMES``, the CLI's ``--task`` choices, the Gymnasium ids (:func:`env_id`) and the tests
that iterate over the registry.
"""

from __future__ import annotations

from typing import NamedTuple

from .base import ORIGINAL_OBJECT, VARIATIONS, Task, TaskConfig


class TaskEntry(NamedTuple):
    cls: type[Task]
    config: TaskConfig


_REGISTRY: dict[str, TaskEntry] = {}


def register_task(config: TaskConfig):
    """Class decorator: register a :class:`Task` subclass under ``config.name`` with ``config`` as its default."""

    def deco(cls: type[Task]) -> type[Task]:
        if not (isinstance(cls, type) and issubclass(cls, Task)):
            raise TypeError(f"register_task: {cls!r} is not a Task subclass")
        if config.name in _REGISTRY and _REGISTRY[config.name].cls is not cls:
            raise ValueError(f"task {config.name!r} is registered twice ({_REGISTRY[config.name].cls.__name__}, "
                             f"{cls.__name__})")
        _REGISTRY[config.name] = TaskEntry(cls, config)
        return cls

    return deco


def task_names() -> tuple[str, ...]:
    """Names of the registered tasks, in registration order."""
    return tuple(_REGISTRY)


def env_id(name: str) -> str:
    """Gymnasium id of a task: ``tavi/<CamelCaseName>-v0`` (``sponge_flipping`` → ``tavi/SpongeFlipping-v0``)."""
    return "tavi/" + "".join(w.capitalize() for w in name.split("_")) + "-v0"


def make_task(name: str, config: TaskConfig | None = None, variation: str = "full",
              object: str = ORIGINAL_OBJECT) -> Task:
    """Build a registered task by name, optionally with a modified configuration.

    Args:
        variation: ``"physics"`` — hidden per-episode physics and small placement jitter (the paper-like regime);
            ``"full"`` — hidden physics and the task's full placement ranges (default).
        object: one of the task's objects (:func:`object_names`; default the original). An unknown name, or any
            other than the original for a task without variants, is a ValueError listing the task's objects.
    """
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(_REGISTRY)}")
    if variation not in VARIATIONS:
        raise ValueError(f"variation must be one of {', '.join(VARIATIONS)}, got {variation!r}")
    cls, default = _REGISTRY[name]
    return cls(config or default, variation=variation, object=object)


def object_names(name: str) -> tuple[str, ...]:
    """The objects task ``name`` can be run with (``--object``), the original first."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(_REGISTRY)}")
    return _REGISTRY[name].config.object_names


def check_object(task: str, obj: str) -> str:
    """``obj`` if task ``task`` has that object, else a one-line ValueError listing the task's objects."""
    if task not in _REGISTRY:
        raise ValueError(f"unknown task {task!r}; known tasks: {', '.join(_REGISTRY)}")
    return _REGISTRY[task].config.check_object(obj)
