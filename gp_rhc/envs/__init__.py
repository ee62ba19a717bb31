"""Two-player tasks with known ground truth, made by name: ``make("pendulum", horizon=50)``.

Tasks, planners, models and algorithm variants defined outside this package register
themselves in two ways, both honoured by every command (``run``, ``sweep`` and its worker
processes, ``check``, ``plot``, ``audit``):

- an installed package declares an entry point in one of the groups of `PLUGIN_GROUPS`
  (``[project.entry-points."gp_rhc.tasks"] drift = "my_pkg.tasks:Drift"``; likewise
  ``gp_rhc.planners`` for a planner factory, ``gp_rhc.models`` for a model builder and
  ``gp_rhc.algorithms`` for a `Variant`), or
- a module named in the environment variable ``GP_RHC_PLUGINS`` (comma-separated module
  names on ``sys.path``) calls the registry's ``register_*`` function when it is imported.

Plugins are loaded once per process, when the first config is read or a task name is
not found among the built-in ones.
"""

from __future__ import annotations

import inspect
import typing

from gp_rhc.envs.base import Lipschitz, Task, Trajectory
from gp_rhc.envs.cartpole import CartPoleTask
from gp_rhc.envs.lane_merge import LaneMergeTask
from gp_rhc.envs.linear import LinearTask, MisalignedTask
from gp_rhc.envs.pendulum import PendulumTask
from gp_rhc.envs.pendulum_observation import PendulumObservationTask
from gp_rhc.envs.rkhs import RKHSWorldTask
from gp_rhc.validation import check_type

TASKS: dict[str, type[Task]] = {
    "rkhs": RKHSWorldTask,
    "linear": LinearTask,
    "pendulum": PendulumTask,
    "pendulum_observation": PendulumObservationTask,
    "cartpole": CartPoleTask,
    "lane_merge": LaneMergeTask,
    "misaligned": MisalignedTask,
}


PLUGIN_GROUPS = ("gp_rhc.tasks", "gp_rhc.planners", "gp_rhc.models", "gp_rhc.algorithms")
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
    """Register what the entry points of `PLUGIN_GROUPS` declare and import the modules
    named in ``GP_RHC_PLUGINS``; runs once per process."""
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    import importlib
    import os
    from importlib.metadata import entry_points

    from gp_rhc.algorithms.variants import Variant, register_variant
    from gp_rhc.models.base import register_model
    from gp_rhc.planners import register_planner

    def variant(name: str, obj) -> None:
        if not isinstance(obj, Variant):
            raise TypeError(f"entry point gp_rhc.algorithms:{name} is not a Variant: {obj!r}")
        if obj.name != name:
            raise ValueError(f"entry point gp_rhc.algorithms:{name} names {obj.name!r}")
        register_variant(obj)

    register = {
        "gp_rhc.tasks": register_task,
        "gp_rhc.planners": register_planner,
        "gp_rhc.models": register_model,
        "gp_rhc.algorithms": variant,
    }
    for group in PLUGIN_GROUPS:
        for ep in entry_points(group=group):
            register[group](ep.name, ep.load())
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
    "PLUGIN_GROUPS",
    "TASKS",
    "CartPoleTask",
    "LaneMergeTask",
    "LinearTask",
    "Lipschitz",
    "MisalignedTask",
    "PendulumObservationTask",
    "PendulumTask",
    "RKHSWorldTask",
    "Task",
    "Trajectory",
    "load_plugins",
    "make",
    "register_task",
    "task_names",
]
