"""Two-player tasks with known ground truth, made by name: ``make("pendulum", horizon=50)``."""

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


def make(name: str, **overrides) -> Task:
    """Build the task registered as ``name`` with its defaults changed by ``overrides``."""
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
    "make",
]
