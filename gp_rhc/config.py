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

A file may start from another run config: ``base = "parent.toml"`` (relative to the
file) takes every key of the parent and this file's keys over them, tables merged
(:func:`read_run_toml`).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import sys
import typing
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from gp_rhc.validation import check_type

BIG = 1e6  # the largest value a scale, rate or weight may take (1e308 overflows the solves)


def setting(
    default=dataclasses.MISSING,
    low=None,
    high=None,
    low_open=False,
    high_open=False,
    doc: str = "",
    omit_default: bool = False,
):
    """A config field with its allowed range (checked on load by
    [`check_ranges`][gp_rhc.config.check_ranges])
    and a one-line description.

    ``omit_default``: a field added after run folders were written; at its default it is
    left out of [`to_dict`][gp_rhc.config.RunConfig.to_dict] (``config.json`` and the run's
    hash), so that a folder written before the field existed keeps its identity.
    """
    meta = {"low": low, "high": high, "low_open": low_open, "high_open": high_open, "doc": doc}
    meta["omit_default"] = omit_default
    return field(default=default, metadata=meta)


def config_dict(section) -> dict:
    """A config dataclass as a JSON-ready dict, nested sections as dicts, without the
    ``omit_default`` fields that are at their default."""
    out = {}
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        if f.metadata.get("omit_default") and value == f.default:
            continue
        out[f.name] = (
            config_dict(value) if dataclasses.is_dataclass(value) else copy.deepcopy(value)
        )
    return out


def _numbers(value, name: str) -> list[float]:
    """The numbers of a number or of a (nested) list of numbers, flattened.

    Raises:
        TypeError: an entry is not a number (a bool is none), or a list is empty.
    """
    if isinstance(value, list):
        if not value:
            raise TypeError(f"{name} must not be an empty list")
        return [x for v in value for x in _numbers(v, name)]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{name}: every entry must be a number, got {value!r}")
    return [float(value)]


def check_ranges(section, where: str = "") -> None:
    """Check every field of a config dataclass against its [`setting`][gp_rhc.config.setting] range.

    Raises:
        ValueError: naming the config key, the allowed range and the value given.
    """
    for f in dataclasses.fields(section):
        low, high = f.metadata.get("low"), f.metadata.get("high")
        value = getattr(section, f.name)
        if value is None or (low is None and high is None) or isinstance(value, str):
            continue
        key = f"{where}.{f.name}" if where else f.name
        lo_open, hi_open = f.metadata["low_open"], f.metadata["high_open"]
        ok = True
        for x in _numbers(value, f"config key `{key}`"):
            ok = ok and math.isfinite(x)
            ok = ok and (low is None or (x > low if lo_open else x >= low))
            ok = ok and (high is None or (x < high if hi_open else x <= high))
        if not ok:
            lo = "-inf" if low is None else f"{low:g}" if isinstance(low, float) else str(low)
            hi = "inf" if high is None else f"{high:g}" if isinstance(high, float) else str(high)
            span = f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
            kind = "an integer" if isinstance(value, int) else "a finite number"
            kind = "finite numbers" if isinstance(value, list) else kind
            raise ValueError(f"config key `{key}` must be {kind} in {span}, got {value!r}")


@dataclass(frozen=True)
class ModelConfig:
    """``[model]``: the model of f (kind), its kernel and hyperparameters."""

    kind: str = setting("exact", doc="exact | sparse | ensemble")
    hyper: str = setting("fixed", doc="fixed hyperparameters, or fitted by marginal likelihood")
    kernel: str = setting("rbf", doc="one of gp_rhc.models.kernels.KERNELS")
    lengthscale: float | list = setting(
        1.0, 0.0, BIG, low_open=True, doc="kernel lengthscale: a number, [d] per input or [p][d]"
    )
    outputscale: float | list = setting(
        0.25, 0.0, BIG, low_open=True, doc="kernel output variance: a number or [p] per output"
    )
    noise: float | list = setting(
        1e-4, 0.0, BIG, low_open=True, doc="observation noise variance: a number or [p]"
    )
    angles: list | None = setting(
        None,
        doc="rbf_angles: the inputs of z that are angles (default: the task's Task.angles)",
        omit_default=True,
    )
    members: int = setting(5, 1, 1000, doc="ensemble: networks")
    hidden: int = setting(32, 1, 10**5, doc="ensemble: hidden width")
    epochs: int = setting(300, 1, 10**7, doc="ensemble: Adam steps per episode")


@dataclass(frozen=True)
class BetaConfig:
    """``[beta]``: the confidence-width schedule beta_t."""

    schedule: str = setting("constant", doc="rkhs | igp_ucb | constant | recalibrated")
    value: float = setting(1.0, 0.0, BIG, doc="constant: beta; recalibrated: the first beta")
    delta: float = setting(0.05, 0.0, 1.0, True, True, doc="failure probability, in (0, 1)")
    B: float = setting(1.0, 0.0, BIG, low_open=True, doc="RKHS-norm bound of f")
    R: float | None = setting(None, 0.0, BIG, low_open=True, doc="noise level (task's if unset)")
    target: float = setting(0.95, 0.0, 1.0, True, True, doc="recalibrated: target coverage")
    scale: float = setting(
        1.0, 0.0, BIG, low_open=True, doc="multiplies beta_t (1: as the schedule says; a control)"
    )


@dataclass(frozen=True)
class PlannerConfig:
    """``[planner]``: the planner of lines 9 and 10 and its budget (the gradient-play
    planner's fields; another planner takes its own settings in ``options``)."""

    kind: str = setting(
        "gradient", doc="gradient | exact (1-D worlds) | evolution, or a registered planner"
    )
    iters: int = setting(40, 1, 10**6, doc="gradient steps per line")
    lr: float = setting(0.05, 0.0, BIG, low_open=True, doc="step size")
    particles: int = setting(8, 1, 10**5, doc="noise sequences (common random numbers)")
    restarts: int = setting(1, 1, 1000, doc="independent starts per line")
    eta_mode: str = setting("separate", doc="separate etas for J_r and J_u, or one joint eta")
    policy: str = setting("affine", doc="the agent's (and the oracle's) class: affine | rbf | mlp")
    dual_lr: float = setting(
        0.5, 0.0, BIG, low_open=True, doc="primal_dual: nu <- [nu + dual_lr (b - J_u)]_+"
    )
    options: dict = field(
        default_factory=dict, metadata={"doc": "keyword options of the planner's factory"}
    )
    one_pass: bool = setting(
        True,
        doc="gradient play: J_r's and J_u's gradients from one backward pass (false: one "
        "per objective, the float order before commit e436012; both exact)",
        omit_default=True,
    )


@dataclass(frozen=True)
class LedgerConfig:
    """``[ledger]``: the budget of the ground-truth evaluation on the true f."""

    eval_particles: int = setting(16, 2, 10**6, doc="noise sequences per evaluation (>= 2)")
    br_iters: int = setting(
        100, 0, 10**6, doc="best-response gradient steps (0: the best of the starts, no descent)"
    )
    br_restarts: int = setting(4, 1, 1000, doc="best-response starts")
    oracle: bool = setting(True, doc="compute pi* (regret is unknown without it)")
    oracle_iters: int = setting(100, 1, 10**6, doc="oracle gradient steps")
    oracle_restarts: int = setting(8, 1, 1000, doc="oracle starts")
    oracle_seed: int | None = setting(
        None, 0, 2**62, doc="seed of the oracle's solve (the run's if unset): one pi* per sweep"
    )
    oracle_solves: int = setting(
        1,
        1,
        100,
        doc="pi* is the best of this many solves, of seeds oracle_seed, +1, ...",
        omit_default=True,
    )
    grid_points: int = setting(
        17, 0, 65, doc="exact grids (oracle, best-response starts) of <= 2-parameter classes; 0 off"
    )
    oracle_polish: int = setting(
        0,
        0,
        10**4,
        doc="rounds of local search of pi* on the ledger's own objective after each solve; 0 off",
        omit_default=True,
    )
    oracle_polish_margin: float = setting(
        0.0,
        0.0,
        10.0,
        doc="the polish keeps pi*'s robust J_u this many standard errors above b",
        omit_default=True,
    )
    oracle_policy: list | None = setting(
        None,
        doc="pi* given as the agent's parameter vector (scored, not solved), e.g. the one "
        "experiments/dominance.py --polish prints",
        omit_default=True,
    )
    switch_particles: int = setting(
        0,
        0,
        10**6,
        doc="noise sequences of the fresh draw that must confirm a played policy beating "
        "the comparator before it replaces it; 0: the episode's own draw decides",
        omit_default=True,
    )


@dataclass(frozen=True)
class RunConfig:
    """A run: the task, the algorithm, the episodes and every budget (validated on load)."""

    task: str = setting(doc="a registry name of gp_rhc.envs")
    algorithm: str = setting(doc="a registry name of gp_rhc.algorithms.VARIANTS")
    episodes: int = setting(low=1, high=10**6, doc="episodes T")
    warmup_episodes: int = setting(
        0,
        0,
        10**4,
        doc="episodes of uniformly random a and abar before pi_1: data D_0, not in R_T or V_T",
        omit_default=True,
    )
    seed: int = setting(0, 0, 2**62, doc="seed of every random draw")
    lam: float = setting(50.0, 0.0, BIG, doc="penalty weight lam (ignored by rh_ucrl)")
    lam_kappa: float | None = setting(
        None, 0.0, 0.5, True, True, doc="lam = episodes^kappa (thm:1), kappa in (0, 1/2)"
    )
    b: float | None = setting(None, doc="utility threshold (the task's default if unset)")
    label: str = setting("", doc="the run's name in figures (the algorithm's by default)")
    task_options: dict = field(default_factory=dict, metadata={"doc": "overrides of make()"})
    model: ModelConfig = field(default_factory=ModelConfig)
    beta: BetaConfig = field(default_factory=BetaConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    ledger: LedgerConfig = field(default_factory=LedgerConfig)

    def __post_init__(self) -> None:
        from gp_rhc.envs import TASKS, load_plugins

        load_plugins()  # once per process: plugin tasks, planners, models and variants
        if self.task not in TASKS:
            raise ValueError(
                f"config key `task`: unknown task {self.task!r}; one of {sorted(TASKS)}"
            )
        check_ranges(self)
        for section in ("model", "beta", "planner", "ledger"):
            check_ranges(getattr(self, section), section)
        for key, value, allowed in choices(self):
            if value not in allowed:
                raise ValueError(f"config key `{key}`: {value!r} is not one of {allowed}")
        self.check_parts()

    def check_parts(self) -> None:
        """Build the task and the planner once, so that their own checks name the key."""
        import torch

        from gp_rhc.envs import make
        from gp_rhc.planners import make_planner

        try:  # the task's own checks name the option
            task = make(self.task, **self.task_options)
        except (TypeError, ValueError) as err:
            raise ValueError(f"config key `task_options`: {err}") from None
        if self.b is not None and not 0.0 <= self.b <= task.horizon:
            raise ValueError(
                f"config key `b` must be a finite number in [0, H = {task.horizon}] (the "
                f"utility sums H steps of u in [0, 1]), got {self.b!r}"
            )
        check_hyper_shapes(self.model, task)
        planner = make_planner(task, self.planner, torch.Generator())
        finite = getattr(planner, "policy_class", None) is not None
        if self.ledger.oracle_polish_margin and not self.ledger.oracle_polish:
            raise ValueError(
                f"config key `ledger.oracle_polish_margin` = {self.ledger.oracle_polish_margin}"
                " has no effect without the polish; set ledger.oracle_polish > 0, or remove it"
            )
        check_oracle_policy(self, task)
        for key, off in (("oracle_solves", 1), ("oracle_polish", 0)):
            value = getattr(self.ledger, key)
            if finite and value != off:
                raise ValueError(
                    f"config key `ledger.{key}` = {value}: planner {self.planner.kind!r} "
                    "searches a finite class, whose best agent pi* is found exactly by one "
                    f"scoring; set ledger.{key} = {off}"
                )

    def to_dict(self) -> dict:
        """The config as a JSON-ready dict (what ``config.json`` holds and the run's hash
        covers; [`config_dict`][gp_rhc.config.config_dict])."""
        return config_dict(self)


def check_oracle_policy(cfg: RunConfig, task) -> None:
    """``ledger.oracle_policy``, where set, is a list of finite numbers, one per parameter
    of the agent's class, and replaces the solve (no ``oracle_solves``, ``oracle_polish``;
    an oracle at all)."""
    import math

    from gp_rhc.policies import agent_policy

    given = cfg.ledger.oracle_policy
    if given is None:
        return
    n = agent_policy(task, cfg.planner.policy).vector().numel()
    ok = isinstance(given, list) and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in given
    )
    if not ok or len(given) != n:
        raise ValueError(
            f"config key `ledger.oracle_policy` must be {n} finite numbers (the parameters of "
            f"task {task.name!r}'s {cfg.planner.policy!r} agent), got {given!r}"
        )
    for key, off in (("oracle", True), ("oracle_solves", 1), ("oracle_polish", 0)):
        if getattr(cfg.ledger, key) != off:
            raise ValueError(
                f"config key `ledger.{key}` = {getattr(cfg.ledger, key)}: ledger.oracle_policy "
                f"gives pi*, nothing is solved; set ledger.{key} = {off} or remove oracle_policy"
            )


def with_model(cfg: RunConfig, model: dict) -> RunConfig:
    """``cfg`` with its ``[model]`` table replaced by ``model`` (keys left out take their
    defaults), checked as a whole config: a kernel table read from a file is refused,
    naming the key, before anything uses it."""
    return config_from_dict(cfg.to_dict() | {"model": model})


def _shape(value) -> tuple[int, ...] | None:
    """The shape of a number (()) or of a rectangular nested list; None if ragged."""
    if not isinstance(value, list):
        return ()
    inner = {_shape(v) for v in value}
    return (len(value), *inner.pop()) if len(inner) == 1 and None not in inner else None


def kernel_angles(m: ModelConfig, task) -> tuple[int, ...]:
    """The inputs of z = (s, a, abar) that the ``rbf_angles`` kernel embeds as (cos, sin):
    ``model.angles`` where set, else the task's ``Task.angles`` (theory/README.md, choice
    68); () for the other kernels."""
    if m.kernel != "rbf_angles":
        return ()
    return tuple(getattr(task, "angles", ())) if m.angles is None else tuple(m.angles)


def check_hyper_shapes(m: ModelConfig, task) -> None:
    """``model.lengthscale`` is a number, [d] (one per input of z = (s, a, abar)) or [p][d]
    (one row per output), and with ``rbf_angles`` also [p][d + k], the embedding's own
    (cos and sin of each of the k angles apart, as a marginal-likelihood fit leaves them);
    ``outputscale`` and ``noise`` a number or [p] (d = ``task.input_dim``, p =
    ``task.state_dim``): the shapes ``make_kernel`` takes. ``model.angles`` lists
    distinct inputs of z and needs ``kernel = "rbf_angles"``.

    Raises:
        ValueError: naming the key, its shape and the shapes the task allows.
    """
    d, p = task.input_dim, task.state_dim
    if m.angles is not None:
        ok = all(isinstance(k, int) and not isinstance(k, bool) for k in m.angles)
        if not (ok and m.angles and len(set(m.angles)) == len(m.angles)):
            raise ValueError(
                f"config key `model.angles` must be a list of distinct input indices, got "
                f"{m.angles!r}"
            )
        if not all(0 <= k < d for k in m.angles):
            raise ValueError(
                f"config key `model.angles` = {m.angles}: task {task.name!r} has d = {d} "
                "inputs (s, a, abar), indices 0 to d - 1"
            )
        if m.kernel != "rbf_angles":
            raise ValueError(
                f'config key `model.angles` is read by kernel = "rbf_angles" only (this '
                f"one is {m.kernel!r}); set the kernel or remove the key"
            )
    k = len(kernel_angles(m, task))
    if m.kernel == "rbf_angles" and not k:
        raise ValueError(
            f'config key `model.kernel` = "rbf_angles": task {task.name!r} declares no angles '
            '(Task.angles); name the angle inputs of z in model.angles, or use kernel = "rbf"'
        )
    ls = ((), (d,), (p, d)) + (((p, d + k),) if k else ())
    allowed = {"lengthscale": ls, "outputscale": ((), (p,)), "noise": ((), (p,))}
    for key, shapes in allowed.items():
        shape = _shape(getattr(m, key))
        if shape not in shapes:
            given = "a ragged list" if shape is None else f"shape {list(shape)}"
            ok = " or ".join("a number" if not s else str(list(s)) for s in shapes)
            raise ValueError(
                f"config key `model.{key}` is {given}; task {task.name!r} (d = {d} inputs "
                f"(s, a, abar), p = {p} outputs) takes {ok}"
            )


def choices(cfg: RunConfig) -> list[tuple[str, object, tuple]]:
    """(config key, value, allowed values) of every key with a fixed set of values, each
    read from the registry that defines it (so a registered plugin is a valid choice)."""
    from gp_rhc.algorithms.variants import VARIANTS
    from gp_rhc.confidence import SCHEDULES
    from gp_rhc.models.base import MODELS
    from gp_rhc.models.kernels import KERNELS
    from gp_rhc.planners import PLANNERS
    from gp_rhc.policies import POLICY_CLASSES
    from gp_rhc.solvers import ETA_MODES

    m, p = cfg.model, cfg.planner
    return [
        ("algorithm", cfg.algorithm, tuple(VARIANTS)),
        ("model.kind", m.kind, tuple(MODELS)),
        ("model.hyper", m.hyper, ("fixed", "fitted")),
        ("model.kernel", m.kernel, tuple(KERNELS)),
        ("beta.schedule", cfg.beta.schedule, tuple(SCHEDULES)),
        ("planner.kind", p.kind, tuple(PLANNERS)),
        ("planner.eta_mode", p.eta_mode, tuple(ETA_MODES)),
        ("planner.policy", p.policy, tuple(POLICY_CLASSES)),
    ]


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
            kwargs[name] = check_type(f"config key `{key}`", data[name], hint)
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


def read_run_config(run_dir: str | Path) -> RunConfig:
    """The validated config a run folder was written with (its ``config.json``)."""
    return config_from_dict(json.loads((Path(run_dir) / "config.json").read_text()))


def read_toml(path: str | Path, what: str = "config file") -> dict:
    """Parse a TOML file, with one-line errors that name it (missing, a folder, not
    UTF-8, not TOML)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{what} {path} does not exist")
    if not path.is_file():
        raise ValueError(f"{what} {path} is not a file")
    try:
        return tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as err:
        raise ValueError(
            f"{what} {path} is not UTF-8 text ({err.reason} at byte {err.start})"
        ) from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{what} {path} is not valid TOML: {err}") from None


def read_run_toml(path: str | Path, what: str = "config file") -> dict:
    """A run config's TOML document with its ``base`` resolved (not yet validated).

    ``base = "other.toml"`` (a path relative to this file) starts from that run config,
    itself resolved the same way; this file's keys replace the base's, and a table merges
    into the base's table (:func:`merge`): a file that changes two lines of another says
    only those two. The resolved document is what a run validates and writes to its
    ``config.json``, so a run folder does not depend on the files it was built from.

    Raises:
        TypeError: ``base`` is not a string.
        ValueError: a chain of bases that returns to a file already in it.
        FileNotFoundError: a missing file (the base is named with the file naming it).
    """
    chain: list[Path] = []
    layers: list[dict] = []
    path = Path(path)
    while True:
        data = read_toml(path, what)
        chain.append(path.resolve())
        base = data.pop("base", None)
        layers.append(data)
        if base is None:
            break
        if not isinstance(base, str):
            raise TypeError(f"{path}: base must be a path string (a run config), not {base!r}")
        path = path.parent / base
        what = f"base of {chain[-1].name}:"
        if path.resolve() in chain:
            raise ValueError(f"{chain[0]}: base {base!r} returns to a file already in the chain")
    out: dict = {}
    for layer in reversed(layers):
        out = merge(out, layer)
    return out


def load_config(path: str | Path, **overrides) -> RunConfig:
    """Read and validate a TOML run configuration (its ``base`` resolved by
    :func:`read_run_toml`); ``overrides`` replace top-level keys (a table, e.g.
    ``beta={"schedule": "rkhs"}``, merges into the file's table)."""
    data = read_run_toml(path)
    try:
        return config_from_dict(merge(data, {k: v for k, v in overrides.items() if v is not None}))
    except (TypeError, ValueError) as err:
        raise type(err)(f"{path}: {err}") from None


def merge(data: dict, overrides: dict) -> dict:
    """``data`` with ``overrides`` applied; a table (dict) merges into the table it replaces."""
    out = dict(data)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out
