"""Run configurations: TOML files validated on load; unknown keys and wrong types name the key.

```toml
task = "pendulum"          # a registry name of gp_rhc.envs
algorithm = "rhc_ucrl"     # one of ALGORITHMS
episodes = 10
seed = 0
lam = 50.0
b = 30.0                   # optional: the task's default threshold otherwise

[task_options]             # overrides passed to gp_rhc.envs.make
horizon = 20

[model]                    # kind = exact | sparse | ensemble, hyper = fixed | fitted
[beta]                     # schedule = rkhs | igp_ucb | constant | recalibrated
[planner]                  # gradient-play budget of lines 9 and 10
[ledger]                   # ground-truth evaluation budget
```
"""

from __future__ import annotations

import dataclasses
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ALGORITHMS = ("rhc_ucrl", "rh_ucrl", "nominal", "primal_dual", "greedy", "pessimistic")


@dataclass(frozen=True)
class ModelConfig:
    kind: str = "exact"
    hyper: str = "fixed"
    kernel: str = "rbf"
    lengthscale: float = 1.0
    outputscale: float = 0.25
    noise: float = 1e-4
    members: int = 5  # ensemble: networks, hidden width, Adam steps per episode
    hidden: int = 32
    epochs: int = 300


@dataclass(frozen=True)
class BetaConfig:
    schedule: str = "constant"
    value: float = 1.0
    delta: float = 0.05
    B: float = 1.0
    R: float | None = None  # the noise level; the task's noise_std by default
    target: float = 0.95


@dataclass(frozen=True)
class PlannerConfig:
    iters: int = 40
    lr: float = 0.05
    particles: int = 8
    restarts: int = 1
    eta_mode: str = "separate"
    policy: str = "affine"  # the agent's policy class (and the oracle's): affine | rbf | mlp
    dual_lr: float = 0.5  # primal_dual: nu <- [nu + dual_lr (b - J_u)]_+ after each episode


@dataclass(frozen=True)
class LedgerConfig:
    eval_particles: int = 16
    br_iters: int = 100
    br_restarts: int = 4
    oracle: bool = True
    oracle_iters: int = 100
    oracle_restarts: int = 8


@dataclass(frozen=True)
class RunConfig:
    task: str
    algorithm: str
    episodes: int
    seed: int = 0
    lam: float = 50.0
    lam_kappa: float | None = None  # lam = episodes^kappa (thm:1), kappa in (0, 1/2)
    b: float | None = None
    label: str = ""  # the run's name in figures (the algorithm's by default)
    task_options: dict = field(default_factory=dict)
    model: ModelConfig = field(default_factory=ModelConfig)
    beta: BetaConfig = field(default_factory=BetaConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    ledger: LedgerConfig = field(default_factory=LedgerConfig)

    def __post_init__(self) -> None:
        from gp_rhc.envs import TASKS

        if self.task not in TASKS:
            raise ValueError(
                f"config key `task`: unknown task {self.task!r}; one of {sorted(TASKS)}"
            )
        if self.algorithm not in ALGORITHMS:
            raise ValueError(
                f"config key `algorithm`: {self.algorithm!r} is not one of {ALGORITHMS}"
            )
        if self.episodes < 1:
            raise ValueError(f"config key `episodes` must be >= 1, got {self.episodes}")
        if self.lam < 0:
            raise ValueError(f"config key `lam` must be >= 0, got {self.lam}")
        if self.lam_kappa is not None and not 0.0 < self.lam_kappa < 0.5:
            raise ValueError(
                f"config key `lam_kappa` must be in (0, 1/2) (lam = T^kappa), got {self.lam_kappa}"
            )
        choices = {
            ("model", "kind"): ("exact", "sparse", "ensemble"),
            ("model", "hyper"): ("fixed", "fitted"),
            ("beta", "schedule"): ("rkhs", "igp_ucb", "constant", "recalibrated"),
            ("planner", "eta_mode"): ("separate", "joint"),
            ("planner", "policy"): ("affine", "rbf", "mlp"),
        }
        for (section, key), allowed in choices.items():
            value = getattr(getattr(self, section), key)
            if value not in allowed:
                raise ValueError(f"config key `{section}.{key}`: {value!r} is not one of {allowed}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _check_type(where: str, value, annotation):
    """Return ``value`` if it fits ``annotation`` (int is accepted for float), else raise."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(annotation)
        for option in options:
            try:
                return _check_type(where, value, option)
            except TypeError:
                pass
        raise TypeError(f"config key `{where}` must be {annotation}, got {value!r}")
    if annotation is type(None):
        if value is None:
            return None
        raise TypeError(f"config key `{where}` must be None, got {value!r}")
    if annotation is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    expected = origin or annotation
    if expected is dict and isinstance(value, dict):
        return dict(value)
    if isinstance(value, bool) and expected is not bool:
        raise TypeError(f"config key `{where}` must be {annotation.__name__}, got {value!r}")
    if not isinstance(value, expected):
        name = getattr(annotation, "__name__", str(annotation))
        raise TypeError(f"config key `{where}` must be {name}, got {value!r}")
    return value


def _build(cls, data: dict, where: str = ""):
    if not isinstance(data, dict):
        raise TypeError(f"config section `{where or 'top level'}` must be a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:
        section = f" in [{where}]" if where else ""
        raise ValueError(f"unknown config key(s) {unknown}{section}; expected one of {names}")
    kwargs = {}
    for name in names:
        if name not in data:
            continue
        key = f"{where}.{name}" if where else name
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            kwargs[name] = _build(hint, data[name], key)
        else:
            kwargs[name] = _check_type(key, data[name], hint)
    missing = [
        f.name
        for f in dataclasses.fields(cls)
        if f.name not in kwargs
        and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ValueError(f"config is missing required key(s) {missing}")
    return cls(**kwargs)


def config_from_dict(data: dict) -> RunConfig:
    """Validate a parsed TOML document (or any dict of the same shape)."""
    return _build(RunConfig, data)


def load_config(path: str | Path, **overrides) -> RunConfig:
    """Read and validate a TOML run configuration; ``overrides`` replace top-level keys
    (a table, e.g. ``beta={"schedule": "rkhs"}``, merges into the file's table)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"config file {path} does not exist")
    with open(path, "rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"config file {path} is not valid TOML: {err}") from None
    return config_from_dict(merge(data, {k: v for k, v in overrides.items() if v is not None}))


def merge(data: dict, overrides: dict) -> dict:
    """``data`` with ``overrides`` applied; a table (dict) merges into the table it replaces."""
    out = dict(data)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out
