"""Planners of lines 9 and 10, by ``[planner] kind``; a new one is one module and a
[`register_planner`][gp_rhc.planners.register_planner] call."""

from __future__ import annotations

import inspect
from collections.abc import Callable

from gp_rhc.planners.base import Planner, PlanningProblem, PlanResult
from gp_rhc.planners.evolution import EvolutionPlanner
from gp_rhc.planners.exact import ExactPlanner
from gp_rhc.planners.gradient import GradientPlayPlanner

PlannerFactory = Callable[..., Planner]  # (task, planner config, generator, **options)

PLANNERS: dict[str, PlannerFactory] = {
    "gradient": GradientPlayPlanner,
    "exact": ExactPlanner,
    "evolution": EvolutionPlanner,
}


def register_planner(kind: str, factory: PlannerFactory) -> PlannerFactory:
    """Register ``factory(task, planner_config, generator, **options) -> Planner`` as
    ``[planner] kind``; ``options`` are the config's ``[planner.options]`` table.

    Raises:
        ValueError: ``kind`` is taken by another factory.
    """
    if kind in PLANNERS and PLANNERS[kind] is not factory:
        raise ValueError(f"planner kind {kind!r} is taken")
    PLANNERS[kind] = factory
    return factory


def make_planner(task, config, generator) -> Planner:
    """The planner of ``config.kind`` with ``config.options`` (checked against its
    signature: an unknown option names the key and the options it takes)."""
    if config.kind not in PLANNERS:
        raise ValueError(
            f"config key `planner.kind`: {config.kind!r} is not one of {tuple(PLANNERS)}"
        )
    factory = PLANNERS[config.kind]
    allowed = list(inspect.signature(factory).parameters)[3:]
    unknown = sorted(set(config.options) - set(allowed))
    if unknown:
        raise ValueError(
            f"config key `planner.options`: planner {config.kind!r} has no option(s) "
            f"{unknown}; it takes {allowed}"
        )
    return factory(task, config, generator, **config.options)


__all__ = [
    "PLANNERS",
    "EvolutionPlanner",
    "ExactPlanner",
    "GradientPlayPlanner",
    "PlanResult",
    "Planner",
    "PlanningProblem",
    "make_planner",
    "register_planner",
]
