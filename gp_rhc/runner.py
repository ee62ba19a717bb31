"""Episodes, persistence and resume: one results folder a run, owned by one process.

``run(config, out)`` takes the folder's lock ([`FolderLock`][gp_rhc.integrity.FolderLock]),
writes ``config.json``, appends ``episodes.csv`` after every episode, checkpoints the
algorithm (GP data and factor, policies, etas), the ledger's totals and the exact rows
it covers to ``checkpoint.pt``, caches the oracle pi* in ``oracle.pt`` and ends with
``summary.json``. Every record carries the run's config hash
([`config_hash`][gp_rhc.integrity.config_hash]) and is rejected when it belongs to another
config. Each episode's record (``played/episode_XXXX.json``,
[`EpisodeRecord`][gp_rhc.records.EpisodeRecord]) is what audits and figures read. Every
random draw of episode t comes from a generator seeded by (seed, t)
([`gp_rhc.seeding`][gp_rhc.seeding]), so a resume after a crash, even a SIGKILL
mid-episode, continues from the last checkpoint and ends with the same numbers as an
uninterrupted run.

A folder is fresh (missing or empty), the run's own (its ``config.json`` is this
config: the run continues where its checkpoint left it), or foreign (refused unless
``overwrite=True``, which clears it first).
"""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

from gp_rhc.algorithms import make_algorithm
from gp_rhc.calibration import coverage
from gp_rhc.config import RunConfig, config_from_dict
from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise, true_J
from gp_rhc.information import gamma_paper_increment
from gp_rhc.integrity import (
    LOCK_NAME,
    FolderLock,
    IntegrityError,
    atomic_save,
    atomic_write_text,
    config_hash,
    load_artifact,
)
from gp_rhc.metrics import COLUMNS, Ledger, instantaneous_regret, verify_rows, violation
from gp_rhc.models.base import hyperparameters_of
from gp_rhc.oracles import (
    FEASIBILITY_TOLERANCE,
    Oracle,
    best_of_solves,
    oracle_pi_star,
    polish_pi_star,
    score_candidates,
)
from gp_rhc.planners import make_planner
from gp_rhc.policies import Population, adversary_policy, agent_policy
from gp_rhc.records import EpisodeRecord, write_record, write_warmup
from gp_rhc.seeding import (
    INIT_STREAM,
    ORACLE_STREAM,
    SELECTION_STREAM,
    SWITCH_STREAM,
    WARMUP_STREAM,
    generator,
)
from gp_rhc.solvers import robust_values as solver_robust_values


def oracle_record(
    task, cfg: RunConfig, b: float, out: Path, run_hash: str, shared: Path | None = None
) -> dict | None:
    """pi* of eqn:opt in the agent's policy class, solved once and cached in ``oracle.pt``
    (with the run's config hash: a cached oracle of another config is refused).

    ``shared`` (a sweep's ``oracles`` folder) holds solves by their
    [`oracle_inputs`][gp_rhc.runner.oracle_inputs] hash: a run whose pi* is already there
    takes it instead of solving it again, so the cells of a sweep that share the oracle's
    inputs (its seed ``ledger.oracle_seed`` included) share one pi*.

    Returns:
        None without an oracle (``ledger.oracle = false``: regret is unknown), else a dict:
        ``robust_reward``, ``robust_utility`` (best responses on the oracle's own noise),
        ``feasible`` (robust utility >= b; when False pi* is the least infeasible policy
        and regret is measured against it), ``source`` ("gradient" or "grid"),
        ``unconstrained_reward`` (the best robust reward of any candidate, feasible or
        not), ``candidates``, ``policy`` (its state dict), ``seed`` (the seed of the first
        solve), ``solves`` and ``solve_values`` (each solve's seed, robust reward and
        utility and feasibility on its own noise) and ``oracle_key`` (the hash of its
        inputs).
    """
    if not cfg.ledger.oracle:
        return None
    path = out / "oracle.pt"
    if path.exists():
        return load_artifact(path, "the cached oracle", run_hash)
    key = config_hash(oracle_inputs(cfg, b))
    pooled = None if shared is None else shared / f"oracle_{key}.pt"
    if pooled is not None and pooled.exists():
        solved = load_artifact(pooled, "the sweep's shared oracle", key)
    else:
        solved = {"config_hash": key, **solve_oracle(task, cfg, b)}
        if pooled is not None:
            pooled.parent.mkdir(parents=True, exist_ok=True)
            atomic_save(solved, pooled)
    record = {**solved, "config_hash": run_hash, "oracle_key": key}
    atomic_save(record, path)
    return record


def oracle_seed(cfg: RunConfig) -> int:
    """The seed of pi*'s solve: ``ledger.oracle_seed``, else the run's."""
    return cfg.seed if cfg.ledger.oracle_seed is None else cfg.ledger.oracle_seed


def oracle_inputs(cfg: RunConfig, b: float) -> dict:
    """What pi*'s solve depends on: the config without what only the learner reads (the
    algorithm, T, the warm-up, lam, the model, beta, the label), with the oracle's seed
    and b."""
    inputs = cfg.to_dict()
    learner = ("algorithm", "episodes", "warmup_episodes", "lam", "lam_kappa", "label")
    for key in (*learner, "model", "beta"):
        inputs.pop(key, None)
    inputs["ledger"].pop("switch_particles", None)  # the comparator's switch, not pi*
    inputs.update(seed=oracle_seed(cfg), b=b)
    return inputs


def solve_oracle(task, cfg: RunConfig, b: float) -> dict:
    """Solve pi* for the run config ``cfg`` (no caching): the fields of
    [`oracle_record`][gp_rhc.runner.oracle_record], and ``max_robust_utility`` (the largest
    robust utility of any candidate: the margin by which b is feasible at all).

    pi* lives in the class the planner searches: the agent's policy class, or, for a
    planner that declares a finite ``policy_class`` (parameter vectors [N, P], the exact
    planner's grid), the best of those N agents by the ledger's protocol (theory/README.md
    choice 24: regret is against the best policy of the algorithm's class).

    With ``ledger.oracle_solves`` = k > 1 there are k solves, of seeds oracle_seed,
    oracle_seed + 1, ..., oracle_seed + k - 1 (each the solve a run of that seed would make
    alone), and pi* is the best of their answers scored together on fresh noise
    ([`best_of_solves`][gp_rhc.oracles.best_of_solves]; theory/README.md choice 60).
    """
    if cfg.ledger.oracle_policy is not None:
        return given_oracle(task, cfg, b)
    seeds = [oracle_seed(cfg) + j for j in range(cfg.ledger.oracle_solves)]
    solves = [solve_pi_star(task, cfg, b, seed) for seed in seeds]
    o = solves[0]
    if len(solves) > 1:
        gen = generator(oracle_seed(cfg), SELECTION_STREAM)
        particles = SELECTION_PARTICLES * cfg.ledger.eval_particles
        o = best_of_solves(
            task,
            solves,
            [f"{s.source}, seed {seed}" for s, seed in zip(solves, seeds, strict=True)],
            adversary_policy(task),
            b,
            CommonNoise.draw(task, particles, gen),
            br_restarts=cfg.ledger.br_restarts,
            generator=gen,
            grid_points=cfg.ledger.grid_points,
        )
    return {
        **o.record(),
        "seed": oracle_seed(cfg),
        "solves": len(solves),
        # each solve's answer on its own noise: (seed, robust J_r, robust J_u, feasible)
        "solve_values": [
            (seed, float(s.robust_reward.value), float(s.robust_utility.value), s.feasible)
            for s, seed in zip(solves, seeds, strict=True)
        ],
    }


def score_by_ledger(task, cfg: RunConfig, b: float, members: list, source: str, noise, gen):
    """The best of ``members`` by the oracle's rule
    ([`score_candidates`][gp_rhc.oracles.score_candidates]), scored on ``noise`` by the
    ledger's own protocol (its best-response steps, starts and grid), as pi_t is; each
    member's ``source`` is ``source``."""
    return score_candidates(
        task,
        members,
        adversary_policy(task),
        b,
        noise,
        [source] * len(members),
        cfg.ledger.br_restarts,
        gen,
        grid_points=cfg.ledger.grid_points,
        iters=cfg.ledger.br_iters,
    )


def given_oracle(task, cfg: RunConfig, b: float) -> dict:
    """pi* given by ``ledger.oracle_policy`` (theory/README.md choice 69), scored as a
    solve's answer is (best responses of the ledger's protocol on ``eval_particles``
    sequences of the oracle seed's stream) but not solved: ``source`` "given", and
    ``unconstrained_reward`` NaN (no candidate but pi* was scored, so how far b binds is
    unknown)."""
    gen = generator(oracle_seed(cfg), ORACLE_STREAM)
    noise = CommonNoise.draw(task, cfg.ledger.eval_particles, gen)
    policy = agent_policy(task, cfg.planner.policy)
    policy.set_vector(torch.tensor(cfg.ledger.oracle_policy, dtype=policy.vector().dtype))
    o = score_by_ledger(task, cfg, b, [policy], "given (ledger.oracle_policy)", noise, gen)
    o.unconstrained_reward = math.nan
    return {**o.record(), "seed": oracle_seed(cfg), "solves": 0, "solve_values": []}


# pi* among several solves is picked on this many times the ledger's noise sequences, so
# that one lucky draw does not decide which solve is best
SELECTION_PARTICLES = 4


def solve_pi_star(task, cfg: RunConfig, b: float, seed: int) -> Oracle:
    """One solve of pi* for ``cfg`` from the generator of ``seed`` (see
    [`solve_oracle`][gp_rhc.runner.solve_oracle]): its noise, restarts and scoring, then,
    with ``ledger.oracle_polish`` = n > 0, n rounds of
    [`polish_pi_star`][gp_rhc.oracles.polish_pi_star] on a fresh draw of 4 x
    ``eval_particles`` noise sequences from the same generator, keeping robust J_u
    ``ledger.oracle_polish_margin`` standard errors above b (theory/README.md
    choice 65)."""
    gen = generator(seed, ORACLE_STREAM)
    noise = CommonNoise.draw(task, cfg.ledger.eval_particles, gen)
    policy = agent_policy(task, cfg.planner.policy)
    finite = getattr(make_planner(task, cfg.planner, torch.Generator()), "policy_class", None)
    if finite is not None:  # a planner over a finite class: pi* is the best of that class
        members = [copy.deepcopy(policy) for _ in range(len(finite))]
        for member, theta in zip(members, finite, strict=True):
            member.set_vector(theta)
        return score_by_ledger(task, cfg, b, members, "planner's class", noise, gen)
    o = oracle_pi_star(
        task,
        policy,
        adversary_policy(task),
        b,
        noise,
        iters=cfg.ledger.oracle_iters,
        restarts=cfg.ledger.oracle_restarts,
        br_restarts=cfg.ledger.br_restarts,
        generator=gen,
        grid_points=cfg.ledger.grid_points,
        # the evolution planner's method on the true f, with the oracle's step budget
        es_rounds=cfg.ledger.oracle_iters if cfg.planner.kind == "evolution" else 0,
    )
    if not cfg.ledger.oracle_polish:
        return o
    return polish_pi_star(
        task,
        o,
        adversary_policy(task),
        CommonNoise.draw(task, SELECTION_PARTICLES * cfg.ledger.eval_particles, gen),
        cfg.ledger.oracle_polish,
        br_iters=cfg.ledger.br_iters,  # the ledger's own protocol, as for pi_t
        br_restarts=cfg.ledger.br_restarts,
        generator=gen,
        grid_points=cfg.ledger.grid_points,
        margin=cfg.ledger.oracle_polish_margin,
    )


def robust_values(task, policies: list, start, noise: CommonNoise, cfg: RunConfig, state):
    """min_pibar J_r(f, pi, .) and min_pibar J_u(f, pi, .) for each pi of ``policies``: the
    ledger's one evaluation protocol, used alike for pi_t and pi* (one batched best
    response per objective: the same noise, the same budget and the same starts for every
    policy, drawn from the generator state ``state``: ``start``, random draws, the box's
    saturated corners and the grid argmin): [`solvers.robust_values`][gp_rhc.solvers.robust_values]
    with the ledger's budget.

    Returns:
        Per policy, the pair of [`Estimate`][gp_rhc.hallucination.Estimate] (J_r, J_u).
    """
    gen = torch.Generator()
    gen.set_state(state)
    L = cfg.ledger
    (R, _), (U, _) = solver_robust_values(
        task, Population.of(policies), start, noise, L.br_iters, L.br_restarts, gen, L.grid_points
    )
    return list(zip(R, U, strict=True))


def regret_cause(regret: float, robust_J_u: float, b: float) -> str:
    """Why an episode's regret is negative: the played policy is robustly infeasible (it
    may legitimately beat a feasible pi*), or the oracle was beaten (a defect of the
    comparator); "" when the regret is >= 0 or unknown. With ``ledger.switch_particles``
    an "oracle beaten" that a larger draw does not confirm becomes "beaten on its draw
    only" ([`switch_comparator`][gp_rhc.runner.switch_comparator])."""
    if not regret < 0:
        return ""
    return "played infeasible" if robust_J_u < b - FEASIBILITY_TOLERANCE else "oracle beaten"


def evaluate_episode(
    task, algo, traj, b: float, comparator, cfg: RunConfig, gen: torch.Generator
) -> dict:
    """Ground truth for the pair played in this episode, on the true f, with the
    comparator (pi*, or a played policy that beat it) scored by the same protocol."""
    noise = CommonNoise.draw(task, cfg.ledger.eval_particles, gen)
    with torch.no_grad():
        J_r, J_u = true_J(task, algo.policy, algo.adversary, noise)
    state = gen.get_state()
    policies = [algo.policy] + ([] if comparator is None else [comparator.policy])
    values = robust_values(task, policies, algo.adversary, noise, cfg, state)
    robust_r, robust_u = values[0]
    Z = traj.inputs.reshape(-1, algo.model.input_dim)
    with torch.no_grad():  # the model before this episode's data: sigma_{t-1}
        mu, sigma = algo.model.predict(Z)
    F = task.true_difference(Z)
    J_r_v, J_u_v = float(J_r.value), float(J_u.value)
    R, U = float(robust_r.value), float(robust_u.value)
    star = {"oracle_J_r": math.nan, "oracle_J_u": math.nan, "oracle_feasible": ""}
    if comparator is not None:
        sr, su = values[1]
        star = {
            "oracle_J_r": float(sr.value),
            "oracle_J_u": float(su.value),
            "oracle_feasible": float(su.value) >= b - FEASIBILITY_TOLERANCE,
        }
    regret = instantaneous_regret(None if comparator is None else star["oracle_J_r"], R)
    return {
        "J_r": J_r_v,
        "J_r_se": J_r.se,
        "J_u": J_u_v,
        "J_u_se": J_u.se,
        "robust_J_r": R,
        "robust_J_u": U,
        **star,
        "comparator": "" if comparator is None else comparator.source,
        "regret": regret,
        "regret_cause": regret_cause(regret, U, b),
        "violation": violation(b, J_u_v),
        "robust_violation": violation(b, U),
        "Gamma_increment": float(gamma_paper_increment(sigma)),
        # sum_h ||sigma_{t-1}(z_{h,t})||_2 along the played episode (lem:opt_pes_rew_util)
        "sigma_sum": float(sigma.norm(dim=-1).sum()),
        "L_pi": algo.policy.lipschitz(),
        "L_pibar": algo.adversary.lipschitz(),
        **task.logged(traj),
        # the greedy baseline has no confidence set (beta = 0): coverage is not defined
        "coverage": coverage(F, mu, sigma, algo.beta)["joint"] if algo.beta > 0 else math.nan,
        "beta": algo.beta,
    }


@dataclass
class Comparator:
    """The policy regret is measured against: pi* from ``oracle.pt``, replaced by a played
    policy that beat it while robustly feasible ("best known"), with where it came from."""

    policy: object
    source: str


def confirm_switch(task, record, comparator: Comparator, b: float, cfg: RunConfig) -> dict:
    """Does the policy played in ``record``'s episode, which beat the comparator on the
    episode's draw while robustly feasible, beat it on a larger draw too (theory/README.md
    choice 69)? Both are scored by the ledger's protocol
    ([`robust_values`][gp_rhc.runner.robust_values], from the played adversary) on
    ``ledger.switch_particles`` fresh noise sequences of stream ``SWITCH_STREAM`` + t.
    With 16 sequences an episode's draw is noisy at the 0.1-0.2 level on CartPole, where a
    switch on it alone took an agent below pi*.

    Returns:
        ``confirmed`` (the played policy is robustly feasible there and of larger robust
        J_r than the comparator), and ``played_J_r``, ``played_J_u``, ``comparator_J_r``
        (robust values on that draw).
    """
    gen = generator(cfg.seed, SWITCH_STREAM + record.episode - 1)
    noise = CommonNoise.draw(task, cfg.ledger.switch_particles, gen)
    policies = [record.policy, comparator.policy]
    (pr, pu), (cr, _) = robust_values(task, policies, record.adversary, noise, cfg, gen.get_state())
    r, u, c = float(pr.value), float(pu.value), float(cr.value)
    confirmed = u >= b - FEASIBILITY_TOLERANCE and r > c
    return {"confirmed": confirmed, "played_J_r": r, "played_J_u": u, "comparator_J_r": c}


def initial_comparator(task, cfg: RunConfig, record: dict | None) -> Comparator | None:
    """pi* of the oracle record as the first comparator (None without an oracle)."""
    if record is None:
        return None
    policy = agent_policy(task, cfg.planner.policy)
    policy.load_state_dict(record["policy"])
    return Comparator(policy, f"oracle ({record['source']})")


def switch_comparator(task, row: dict, record, comparator, b: float, cfg: RunConfig):
    """The comparator after an episode whose robustly feasible policy beat it (``row``'s
    ``regret_cause`` is "oracle beaten"): the played policy (the "best known", choice 24),
    or, with ``ledger.switch_particles`` > 0, only if
    [`confirm_switch`][gp_rhc.runner.confirm_switch] confirms it on a larger draw; when it
    does not, the comparator stays and ``row``'s cause becomes "beaten on its draw only".

    Returns:
        (the comparator from the next episode on, a line that says what happened).
    """
    t = record.episode
    note = f"episode {t}: the played policy beat the comparator ({comparator.source}) "
    note += f"while robustly feasible (regret {row['regret']:.4g})"
    if cfg.ledger.switch_particles:
        c = confirm_switch(task, record, comparator, b, cfg)
        note += (
            f"; on {cfg.ledger.switch_particles} fresh sequences {c['played_J_r']:.4g} / "
            f"{c['played_J_u']:.4g} against the comparator's {c['comparator_J_r']:.4g}"
        )
        if not c["confirmed"]:
            row["regret_cause"] = "beaten on its draw only"
            return comparator, f"{note}: not confirmed, the comparator stays"
    played = Comparator(record.policy, f"played, episode {t}")
    return played, f"{note}; the comparator from {t + 1} on"


def episode_record(algo, episode: int, traj, run_hash: str) -> EpisodeRecord:
    """Episode t's record, taken before line 8 adds its data: the played pair and the
    planner's etas (those of the solve that chose the pair; for t = 1 the initial ones;
    copies: the next solve changes them in place), beta_{t-1}, the weight, the model's
    size and hyperparameters, the episode's transitions. The runner sets ``next_beta``
    after the next solve."""
    model = algo.model
    plan = algo.last_plan
    return EpisodeRecord(
        episode=episode,
        config_hash=run_hash,
        policy=copy.deepcopy(algo.policy),
        adversary=copy.deepcopy(algo.adversary),
        hallucination=copy.deepcopy(algo.planner.hallucination()),
        beta=algo.beta,
        weight=algo.weight,
        n_data=model.n,
        hyperparameters=hyperparameters_of(model),
        inputs=traj.inputs.reshape(-1, model.input_dim).clone(),
        targets=traj.targets.reshape(-1, algo.task.state_dim).clone(),
        L_pi=algo.policy.lipschitz(),
        L_pibar=algo.adversary.lipschitz(),
        diagnostics=dict(plan.diagnostics) if plan is not None else {},
    )


def warmup_data(task, cfg: RunConfig):
    """The warm-up's ``cfg.warmup_episodes`` true episodes of uniformly random a and abar
    and the generator they were drawn from (stream ``WARMUP_STREAM``), which the first
    plan goes on to use: ``(Trajectory, torch.Generator)``."""
    gen = generator(cfg.seed, WARMUP_STREAM)
    with torch.no_grad():
        traj = task.random_rollout(cfg.warmup_episodes, gen)
    return traj, gen


def warm_up(task, algo, cfg: RunConfig, out: Path, run_hash: str) -> None:
    """Data D_0 before episode 1 (theory/README.md choice 54): ``cfg.warmup_episodes``
    true episodes of uniformly random a and abar
    ([`random_rollout`][gp_rhc.envs.base.Task.random_rollout]) from the stream
    ``WARMUP_STREAM``, written to ``played/warmup.json`` and given to the algorithm,
    which plans pi_1 and pibar_1 on them. Not episodes of Algorithm 1: no ledger row, no
    regret or violation. Nothing without a warm-up.
    """
    if not cfg.warmup_episodes:
        return
    traj, gen = warmup_data(task, cfg)
    Z = traj.inputs.reshape(-1, task.input_dim)
    write_warmup(out, Z, traj.targets.reshape(-1, task.state_dim), run_hash)
    algo.warm_up(traj, gen)


def play_episode(task, algo, t: int, b: float, comparator, cfg: RunConfig, run_hash: str):
    """Episode t + 1 of Algorithm 1: play the pair (pi_t, pibar_t) on the true f, score it
    against the comparator ([`evaluate_episode`][gp_rhc.runner.evaluate_episode]), add
    the transitions (line 8) and solve lines 9 and 10 for the next episode. Every draw
    comes from the episode's generator ``generator(cfg.seed, t)``.

    Returns:
        (the ledger row without ``seconds``, the episode's record, which holds a copy of
        the played pair).
    """
    gen = generator(cfg.seed, t)
    with torch.no_grad():
        traj = task.rollout(algo.policy, algo.adversary, n=1, generator=gen)
    row = {"episode": t + 1, **evaluate_episode(task, algo, traj, b, comparator, cfg, gen)}
    record = episode_record(algo, t + 1, traj, run_hash)
    algo.observe(traj)
    row["info_gain"] = float(algo.model.information_gain.sum())
    row.update(algo.plan(gen).diagnostics)
    record.next_beta = algo.beta
    return row, record


def progress_line(row: dict, episodes: int, width: int = 20) -> str:
    """One line of the progress bar: [####------] t/T  R_T  V_T  beta_t  seconds."""
    t = row["episode"]
    done = round(width * t / episodes)
    return (
        f"[{'#' * done}{'-' * (width - done)}] {t}/{episodes}  R_T={row['R_T']:.3f}  "
        f"V_T={row['V_T']:.3f}  beta={row['beta']:.3f}  ({row['seconds']:.1f} s)"
    )


def config_differences(old: dict, new: dict, prefix: str = "") -> list[str]:
    """The keys whose values differ between two config dicts, as ``key: old -> new``."""
    out = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key, "<unset>"), new.get(key, "<unset>")
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_differences(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(f"{prefix}{key}: {a!r} -> {b!r}")
    return out


def prepare_folder(out: Path) -> None:
    """Create the results folder ``out``, or raise a one-line error naming it."""
    if out.exists() and not out.is_dir():
        raise IntegrityError(f"results folder {out} is a file; choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write_test.{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise IntegrityError(
            f"cannot write the results folder {out}: {err.strerror or err}; choose another --out"
        ) from None


def read_run_config(out: Path) -> dict:
    """A results folder's ``config.json`` as a dict, or an error saying what is wrong."""
    path = out / "config.json"
    if not path.exists():
        raise IntegrityError(
            f"{out} is not empty and holds no gp-rhc run (no config.json); choose another "
            "--out, or pass --overwrite to clear it"
        )
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise IntegrityError(
            f"{path} is not readable JSON ({err}); --overwrite clears it"
        ) from None


@dataclass
class Start:
    """Where a run (re)starts: the episodes done, the checkpointed algorithm (None for a
    fresh start), the ledger rows the checkpoint covers, their running totals and the
    comparator in force (None: pi* from ``oracle.pt``) and the ledger's columns (None:
    those of a fresh ledger)."""

    episode: int = 0
    algorithm: object | None = None
    lines: list[str] = field(default_factory=list)
    totals: dict = field(default_factory=dict)
    comparator: Comparator | None = None
    columns: list[str] | None = None


def open_folder(out: Path, cfg: RunConfig, run_hash: str, resume: bool, overwrite: bool) -> Start:
    """Decide, under the folder's lock, whether ``out`` starts fresh or continues.

    Fresh: the folder is empty (or ``overwrite`` cleared it). Continued: its
    ``config.json`` equals ``cfg``, and the checkpoint, made with the same config, covers
    exactly the first rows of ``episodes.csv`` ([`verify_rows`][gp_rhc.metrics.verify_rows]).
    Anything else is refused with an [`IntegrityError`][gp_rhc.integrity.IntegrityError].
    """
    cfg_dict = json.loads(json.dumps(cfg.to_dict()))
    contents = [p for p in out.iterdir() if p.name != LOCK_NAME]
    if overwrite:
        for p in contents:
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
        contents = []
    if not contents:
        if resume:
            raise IntegrityError(f"cannot resume {out}: the folder is empty")
        atomic_write_text(out / "config.json", json.dumps(cfg_dict, indent=2))
        return Start()
    saved = read_run_config(out)
    if saved != cfg_dict:
        diff = "; ".join(config_differences(saved, cfg_dict)[:4])
        verb = "cannot resume" if resume else "refusing to write into"
        raise IntegrityError(
            f"{verb} {out}: its config.json differs from this config ({diff}); use another "
            "--out, or --overwrite to replace that run"
        )
    ckpt = out / "checkpoint.pt"
    if not ckpt.exists():  # stopped inside episode 1: nothing to continue, start in place
        verify_rows(out / "episodes.csv", [])
        return Start()
    state = load_artifact(ckpt, "the checkpoint")
    if state.get("config_hash") != run_hash:
        theirs = state.get("config")
        diff = (
            "; ".join(config_differences(theirs, cfg_dict)[:4])
            if isinstance(theirs, dict)
            else "it records no config: made by another version of gp-rhc"
        )
        raise IntegrityError(
            f"{ckpt} was made with another config than {out / 'config.json'} ({diff}): the "
            "config was edited after the run started, or the checkpoint comes from another "
            "run; --overwrite starts afresh"
        )
    if not 0 < state["episode"] <= cfg.episodes:
        raise IntegrityError(f"{ckpt} covers {state['episode']} of {cfg.episodes} episodes")
    columns = state.get("ledger_columns")
    lines, note = verify_rows(out / "episodes.csv", state["ledger_lines"], columns)
    if note:
        print(f"resume {out}: {note}", flush=True)
    return Start(
        state["episode"],
        state["algorithm"],
        lines,
        state["totals"],
        state.get("comparator"),
        columns,
    )


def run(
    cfg: RunConfig,
    out: str | Path,
    resume: bool = False,
    progress: bool = False,
    overwrite: bool = False,
    shared_oracles: str | Path | None = None,
) -> dict:
    """Run (or continue) the experiment of ``cfg`` into the folder ``out``.

    Args:
        cfg: a validated run config.
        out: the results folder; created if missing.
        resume: insist on continuing (an empty folder is then an error). Without it a
            folder that holds this very config continues too, and one that holds
            another config is refused.
        progress: print one progress line an episode.
        overwrite: clear ``out`` first, whatever it holds.
        shared_oracles: a folder of oracle solves shared with other runs (a sweep's
            ``oracles``; [`oracle_record`][gp_rhc.runner.oracle_record]); None: solve here.

    Returns:
        The summary (also written to ``summary.json``).

    Raises:
        IntegrityError: ``out`` is in use, holds another run, or holds files that do not
            match its checkpoint (the message names the file and the fix).
    """
    out = Path(out)
    prepare_folder(out)
    task = make(cfg.task, **cfg.task_options)
    b = task.b if cfg.b is None else cfg.b
    run_hash = config_hash(cfg.to_dict())
    with FolderLock(out):
        start = open_folder(out, cfg, run_hash, resume, overwrite)
        algo = start.algorithm
        if algo is None:
            algo = make_algorithm(task, cfg, b, generator(cfg.seed, INIT_STREAM))
            warm_up(task, algo, cfg, out, run_hash)
        columns = start.columns or [*COLUMNS, *algo.planner.diagnostic_columns]
        ledger = Ledger(out / "episodes.csv", start.lines, start.totals, columns)
        oracle = oracle_record(
            task, cfg, b, out, run_hash, None if shared_oracles is None else Path(shared_oracles)
        )
        comparator = start.comparator or initial_comparator(task, cfg, oracle)
        for t in range(start.episode, cfg.episodes):
            t0 = time.perf_counter()
            row, record = play_episode(task, algo, t, b, comparator, cfg, run_hash)
            if row["regret_cause"] == "oracle beaten":  # best known: the played policy
                comparator, note = switch_comparator(task, row, record, comparator, b, cfg)
                print(f"{out}: {note}", flush=True)
            write_record(out, record)
            row["seconds"] = time.perf_counter() - t0
            row = ledger.append(row)
            checkpoint = {
                "config_hash": run_hash,
                "config": cfg.to_dict(),
                "episode": t + 1,
                "ledger_lines": list(ledger.lines),
                "ledger_checksum": ledger.checksum,
                "ledger_columns": list(ledger.columns),
                "totals": ledger.totals,
                "algorithm": algo,
                "comparator": comparator,
            }
            atomic_save(checkpoint, out / "checkpoint.pt")
            if progress:
                print(f"{out.name}: {progress_line(row, cfg.episodes)}", flush=True)
        summary = {
            "config_hash": run_hash,
            "episodes": len(ledger.lines),
            "complete": len(ledger.lines) == cfg.episodes,
            "R_T": ledger.R_T,
            "V_T": ledger.V_T,
            "b": b,
            **oracle_summary(oracle),
            **regret_causes(ledger.path),
            "task": cfg.task,
            "algorithm": cfg.algorithm,
            "lam": algo.lam,
            "warmup_transitions": cfg.warmup_episodes * task.horizon,
            "regret_unknown": oracle is None or math.isnan(ledger.R_T),
        }
        atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    return summary


def load_ended_run(folder: str | Path):
    """A run folder's algorithm as its last checkpoint left it, and its config.

    For the reading scripts (``experiments/``): the checkpoint is checked against the
    folder's ``config.json``, so a folder mixed from two runs is refused.

    Returns:
        (the algorithm of ``checkpoint.pt``: its model on the run's data, its policies
        and planner; the [`RunConfig`][gp_rhc.config.RunConfig] of ``config.json``).

    Raises:
        IntegrityError: no ``config.json``, no ``checkpoint.pt`` (no episode ended yet),
            or a checkpoint of another config; the message names the folder.
    """
    folder = Path(folder)
    if not (folder / "config.json").exists():
        raise IntegrityError(f"{folder} holds no gp-rhc run (no config.json)")
    saved = read_run_config(folder)
    path = folder / "checkpoint.pt"
    if not path.exists():
        raise IntegrityError(
            f"{folder} holds no checkpoint.pt: no episode of the run has ended; run or "
            "resume it first"
        )
    state = load_artifact(path, "the checkpoint", config_hash(saved))
    return state["algorithm"], config_from_dict(saved)


def load_pi_star(folder: str | Path, task, cfg: RunConfig):
    """The run's pi* (its ``oracle.pt``, checked against the run's config) as an agent of
    the run's policy class; IntegrityError naming the folder when it has none."""
    path = Path(folder) / "oracle.pt"
    if not path.exists():
        raise IntegrityError(f"{folder} holds no oracle.pt (ledger.oracle = false?)")
    star = agent_policy(task, cfg.planner.policy)
    star.load_state_dict(load_artifact(path, "the oracle", config_hash(cfg.to_dict()))["policy"])
    return star


def oracle_summary(record: dict | None) -> dict:
    """The oracle's facts for ``summary.json``: its robust reward and utility, feasibility
    and margin against b, where it came from, and how far the constraint binds."""
    if record is None:
        return {"oracle_robust_reward": None, "oracle_feasible": None}
    R, U, b = record["robust_reward"], record["robust_utility"], record["b"]
    free = record["unconstrained_reward"]
    return {
        "oracle_robust_reward": R,
        "oracle_robust_utility": U,
        "oracle_feasible": record["feasible"],
        "oracle_margin": U - b,
        "oracle_source": record["source"],
        "oracle_seed": record.get("seed"),
        "oracle_solves": record.get("solves", 1),
        "max_robust_utility": record["max_robust_utility"],
        "unconstrained_robust_reward": free,
        # (max_pi robust J_r - robust J_r of pi*) / max_pi robust J_r: > 0 where b binds
        "binding_gap": (free - R) / abs(free) if free and math.isfinite(free) else math.nan,
    }


def regret_causes(path: Path) -> dict:
    """Episodes of negative regret in ``episodes.csv``, by cause (see
    [`regret_cause`][gp_rhc.runner.regret_cause])."""
    rows = Ledger.read(path)
    return {
        "episodes_oracle_beaten": [
            int(r["episode"]) for r in rows if r["regret_cause"] == "oracle beaten"
        ],
        "episodes_played_infeasible_negative": sum(
            r["regret_cause"] == "played infeasible" for r in rows
        ),
        # beat the comparator on their own draw, not on the larger one of the switch
        "episodes_beaten_on_draw_only": [
            int(r["episode"]) for r in rows if r["regret_cause"] == "beaten on its draw only"
        ],
    }


def run_from_dict(data: dict, out: str | Path, **kw) -> dict:
    """``run`` for a config given as a dict (validated like a TOML file)."""
    return run(config_from_dict(data), out, **kw)
