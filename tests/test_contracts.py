"""The contracts between stages: no module reaches into another's private names, the
registries are the one source of the config's choices, and the stages meet through the
typed contracts (planner, model, task) and the episode record."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted(
    p
    for folder in ("gp_rhc", "experiments", "benchmarks", "examples")
    for p in (ROOT / folder).rglob("*.py")
)


def private_uses(path: Path) -> list[str]:
    """``from gp_rhc.x import _name`` and ``module._name`` / ``obj._name`` attribute reads
    on names imported from another gp_rhc module, in one file."""
    tree = ast.parse(path.read_text())
    found, modules = [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("gp_rhc"):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    found.append(f"{path.name}:{node.lineno}: imports {node.module}.{alias.name}")
                modules.add(alias.asname or alias.name)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("gp_rhc"):
                    modules.add((alias.asname or alias.name).split(".")[0])
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and node.attr.startswith("_")
            and not node.attr.startswith("__")
            and isinstance(node.value, ast.Name)
            and node.value.id in modules | {"task"}
        ):
            found.append(f"{path.name}:{node.lineno}: reads {node.value.id}.{node.attr}")
    return found


def test_the_checker_sees_a_private_import_and_a_private_read(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text(
        "from gp_rhc.plotting import _groups\nfrom gp_rhc import solvers\n"
        "solvers._solve()\ntask._f(1, 2, 3)\n"
    )
    assert len(private_uses(bad)) == 3


def test_no_module_uses_another_modules_private_names():
    found = [use for path in SOURCES for use in private_uses(path)]
    assert not found, "\n".join(found)


def test_every_config_choice_comes_from_a_registry():
    from gp_rhc.algorithms import VARIANTS
    from gp_rhc.config import choices, load_config
    from gp_rhc.models.base import MODELS
    from gp_rhc.planners import PLANNERS

    cfg = load_config(ROOT / "tests" / "fixtures" / "tiny.toml")
    allowed = {key: values for key, _, values in choices(cfg)}
    assert allowed["algorithm"] == tuple(VARIANTS)
    assert allowed["model.kind"] == tuple(MODELS)
    assert allowed["planner.kind"] == tuple(PLANNERS)


def public_members():
    """(qualified name, object) of every public function, class and method defined in
    gp_rhc (a method that overrides a documented base method inherits its docstring)."""
    import importlib
    import inspect
    import pkgutil

    import gp_rhc

    for info in pkgutil.walk_packages(gp_rhc.__path__, "gp_rhc."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != info.name:
                continue
            if inspect.isfunction(obj) or inspect.isclass(obj):
                yield f"{info.name}.{name}", obj
            if inspect.isclass(obj):
                for attr, member in vars(obj).items():
                    wrapped = isinstance(member, property | staticmethod | classmethod)
                    if not attr.startswith("_") and (wrapped or inspect.isfunction(member)):
                        yield f"{info.name}.{name}.{attr}", getattr(obj, attr)


def test_every_public_function_and_class_has_a_docstring():
    import inspect

    missing = [name for name, obj in public_members() if not inspect.getdoc(obj)]
    assert not missing, "\n".join(missing)


def test_every_config_field_has_a_one_line_doc():
    import dataclasses

    from gp_rhc import config

    sections = [config.RunConfig, config.ModelConfig, config.BetaConfig]
    sections += [config.PlannerConfig, config.LedgerConfig]
    missing = [
        f"{cls.__name__}.{f.name}"
        for cls in sections
        for f in dataclasses.fields(cls)
        if not dataclasses.is_dataclass(f.type)
        and not f.metadata.get("doc")
        and f.name not in ("model", "beta", "planner", "ledger")
    ]
    assert not missing, missing
