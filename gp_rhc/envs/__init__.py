"""Two-player tasks with known ground truth, made by name: ``make("pendulum", horizon=50)``.

Tasks defined outside this package register themselves in two ways, both honoured by
every command (``run``, ``sweep`` and its worker processes, ``plot``, ``audit``):

- an installed package declares an entry point in the group ``gp_rhc.tasks``
  (``[project.entry-points."gp_rhc.tasks"] drift = "my_pkg.tasks:Drift"``), or
- a module named in the environment variable ``GP_RHC_PLUGINS`` (comma-separated module
  names on ``sys.path``) calls `register_task` when it is imported.

Plugins are loaded the first time a name is not found among the built-in tasks.
"""

from __future__ import annotations

import inspect
import typing

from gp_rhc.envs.base import Lipschitz, Task, Trajectory
from gp_rhc.envs.cartpole import CartPoleTask
from gp_rhc.envs.lane_merge import LaneMergeTask
from gp_rhc.envs.linear import LinearTask, MisalignedTask
from gp_rhc.envs.pendulum import PendulumTask
from gp_rhc.envs.rkhs import RKHSWorldTask
from gp_rhc.validation import check_type

TASKS: dict[str, type[Task]] = {
    "rkhs": RKHSWorldTask,
    "linear": LinearTask,
    "pendulum": PendulumTask,
    "cartpole": CartPoleTask,
    "lane_merge": LaneMergeTask,
    "misaligned": MisalignedTask,
}


PLUGIN_GROUP = "gp_rhc.tasks"
PLUGIN_VARIABLE = "GP_RHC_PLUGINS"
_plugins_loaded = False


def register_task(name: str, cls: type[Task]) -> type[Task]:
    """Register a task class under ``name`` (what configs and ``make`` call it).

    Args:
        name: the registry name; a built-in name cannot be replaced.
        cls: a subclass of [`Task`][gp_rhc.envs.base.Task].

    Returns:
        ``cls``, so the call can decorate the class's module-level definition.

    Raises:
        TypeError: ``cls`` is not a Task subclass. ValueError: ``name`` is taken by
            another class.
    """
    if not (isinstance(cls, type) and issubclass(cls, Task)):
        raise TypeError(f"register_task({name!r}, ...) needs a Task subclass, got {cls!r}")
    if name in TASKS and TASKS[name] is not cls:
        raise ValueError(f"task name {name!r} is taken by {TASKS[name].__name__}")
    TASKS[name] = cls
    return cls


def load_plugins() -> None:
    """Import the tasks declared by entry points (group ``gp_rhc.tasks``) and by the
    modules named in ``GP_RHC_PLUGINS``; runs once per process."""
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    import importlib
    import os
    from importlib.metadata import entry_points

    for ep in entry_points(group=PLUGIN_GROUP):
        register_task(ep.name, ep.load())
    for module in filter(None, os.environ.get(PLUGIN_VARIABLE, "").split(",")):
        try:
            importlib.import_module(module.strip())
        except ImportError as err:
            raise ValueError(
                f"{PLUGIN_VARIABLE}: cannot import {module.strip()!r} ({err})"
            ) from None


def task_names() -> list[str]:
    """Every registered task name, plugins included."""
    load_plugins()
    return sorted(TASKS)


def make(name: str, **overrides) -> Task:
    """Build the task registered as ``name`` with its defaults changed by ``overrides``."""
    if name not in TASKS:
        load_plugins()
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; expected one of {sorted(TASKS)}")
    cls = TASKS[name]
    allowed = list(inspect.signature(cls.__init__).parameters)[1:]
    unknown = sorted(set(overrides) - set(allowed))
    if unknown:
        raise TypeError(
            f"task {name!r} has no parameter(s) {unknown}; its parameters are {allowed}"
        )
    hints = typing.get_type_hints(cls.__init__)
    for key, value in overrides.items():  # types first: "5" for an int is named, not multiplied
        if key in hints:
            check_type(f"task {name!r} option `{key}`", value, hints[key])
    return cls(**overrides)


__all__ = [
    "TASKS",
    "CartPoleTask",
    "LaneMergeTask",
    "LinearTask",
    "Lipschitz",
    "MisalignedTask",
    "PendulumTask",
    "RKHSWorldTask",
    "Task",
    "Trajectory",
    "load_plugins",
    "make",
    "register_task",
    "task_names",
]
