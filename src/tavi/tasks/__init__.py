"""The paper's tasks, by name."""

from __future__ import annotations

from .base import ACTION_DIM, ACTION_NAMES, ExpertPlan, Placement, PlacementRange, Task, TaskConfig
from .peg_insertion import CONFIG as PEG_INSERTION
from .peg_insertion import PegInsertion
from .sponge_flipping import CONFIG as SPONGE_FLIPPING
from .sponge_flipping import SpongeFlipping

_REGISTRY: dict[str, tuple[type[Task], TaskConfig]] = {
    "sponge_flipping": (SpongeFlipping, SPONGE_FLIPPING),
    "peg_insertion": (PegInsertion, PEG_INSERTION),
}
DEFAULT_TASK = "sponge_flipping"
TASK_NAMES: tuple[str, ...] = tuple(_REGISTRY)


def make_task(name: str, config: TaskConfig | None = None) -> Task:
    """Build a task by name, optionally with a modified configuration."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASK_NAMES)}")
    cls, default = _REGISTRY[name]
    return cls(config or default)


__all__ = [
    "ACTION_DIM",
    "ACTION_NAMES",
    "DEFAULT_TASK",
    "TASK_NAMES",
    "ExpertPlan",
    "Placement",
    "PlacementRange",
    "Task",
    "TaskConfig",
    "make_task",
]
