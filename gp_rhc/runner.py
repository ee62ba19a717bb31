"""Episodes, persistence and resume: one results folder a run.

``run(config, out)`` writes ``config.json``, appends ``episodes.csv`` after every episode,
checkpoints the algorithm (GP data and factor, policies, etas) and the ledger's totals to
``checkpoint.pt`` (written to a temporary file, then renamed), caches the oracle pi* in
``oracle.pt`` and ends with ``summary.json``. Every random draw of episode t comes from a
generator seeded by (seed, t), so ``run(..., resume=True)`` after a crash, even a SIGKILL
mid-episode, continues from the last checkpoint and ends with the same numbers as an
uninterrupted run.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch

from gp_rhc.algorithms import make_algorithm
from gp_rhc.calibration import coverage
from gp_rhc.config import RunConfig, config_from_dict
from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise, true_J
from gp_rhc.information import gamma_paper_increment
from gp_rhc.metrics import Ledger, instantaneous_regret, violation
from gp_rhc.models import ExactGPModel
from gp_rhc.oracles import oracle_pi_star
from gp_rhc.policies import adversary_policy, agent_policy
from gp_rhc.solvers import best_response

ORACLE_SEED = 10**6  # the stream of the oracle's draws, apart from the episodes'
INIT_STREAM = 10**6 + 1  # the stream of the initial policies' parameters


def generator(seed: int, stream: int) -> torch.Generator:
    """A torch generator for (seed, stream), via numpy's SeedSequence."""
    state = np.random.SeedSequence([seed, stream]).generate_state(1, dtype=np.uint64)[0]
    return torch.Generator().manual_seed(int(state % (2**63)))


def oracle_value(task, cfg: RunConfig, b: float, out: Path) -> float | None:
    """Robust reward of pi* (eqn:opt) in the agent's policy class, cached in ``oracle.pt``."""
    if not cfg.ledger.oracle:
        return None
    path = out / "oracle.pt"
    if path.exists():
        return torch.load(path, weights_only=False)["robust_reward"]
    gen = generator(cfg.seed, ORACLE_SEED)
    noise = CommonNoise.draw(task, cfg.ledger.eval_particles, gen)
    o = oracle_pi_star(
        task,
        agent_policy(task, cfg.planner.policy),
        adversary_policy(task),
        b,
        noise,
        iters=cfg.ledger.oracle_iters,
        restarts=cfg.ledger.oracle_restarts,
        br_restarts=cfg.ledger.br_restarts,
        generator=gen,
    )
    record = {
        "robust_reward": float(o.robust_reward.value),
        "robust_utility": float(o.robust_utility.value),
        "feasible": o.feasible,
        "policy": o.policy.state_dict(),
    }
    _atomic_save(record, path)
    return record["robust_reward"]


def _atomic_save(obj, path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def evaluate_episode(
    task, algo, traj, b: float, oracle_R: float | None, cfg: RunConfig, gen: torch.Generator
) -> dict:
    """Ground truth for the pair played in this episode, on the true f."""
    L = cfg.ledger
    noise = CommonNoise.draw(task, L.eval_particles, gen)
    with torch.no_grad():
        J_r, J_u = true_J(task, algo.policy, algo.adversary, noise)
    kw = dict(iters=L.br_iters, restarts=L.br_restarts, generator=gen)
    robust_r, _ = best_response(task, algo.policy, algo.adversary, "J_r", noise, **kw)
    robust_u, _ = best_response(task, algo.policy, algo.adversary, "J_u", noise, **kw)
    Z = traj.inputs.reshape(-1, algo.model.input_dim)
    with torch.no_grad():  # the model before this episode's data: sigma_{t-1}
        mu, sigma = algo.model.predict(Z)
    F = task.dynamics(*task.split(Z)) - Z[:, : task.state_dim]
    J_r_v, J_u_v = float(J_r.value), float(J_u.value)
    return {
        "J_r": J_r_v,
        "J_r_se": J_r.se,
        "J_u": J_u_v,
        "J_u_se": J_u.se,
        "robust_J_r": float(robust_r.value),
        "robust_J_u": float(robust_u.value),
        "regret": instantaneous_regret(oracle_R, float(robust_r.value)),
        "violation": violation(b, J_u_v),
        "robust_violation": violation(b, float(robust_u.value)),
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


def save_played(algo, episode: int, out: Path) -> None:
    """What the lemma audits need of episode t: the played pair (pi_t, pibar_t), the etas
    and beta_{t-1} of the solve that chose them, and the model's size and hyperparameters
    before the episode's data (the data itself is in the final checkpoint)."""
    exact = isinstance(algo.model, ExactGPModel)
    folder = out / "played"
    folder.mkdir(exist_ok=True)
    record = {
        "episode": episode,
        "beta": algo.beta,
        "weight": algo.nu if algo.algorithm == "primal_dual" else algo.lam,
        "n_data": algo.model.n,
        "kernel": algo.model.kernel.state_dict() if exact else None,
        "noise": algo.model.noise.clone() if exact else None,
        "policy": algo.policy,
        "adversary": algo.adversary,
        "etas": {
            **{f"o_{k}": e for k, e in algo.etas_o.items()},
            **{f"p_{k}": e for k, e in algo.etas_p.items()},
        },
    }
    _atomic_save(record, folder / f"episode_{episode:04d}.pt")


def progress_line(row: dict, episodes: int, width: int = 20) -> str:
    """One line of the progress bar: [####------] t/T  R_T  V_T  beta_t  seconds."""
    t = row["episode"]
    done = round(width * t / episodes)
    return (
        f"[{'#' * done}{'-' * (width - done)}] {t}/{episodes}  R_T={row['R_T']:.3f}  "
        f"V_T={row['V_T']:.3f}  beta={row['beta']:.3f}  ({row['seconds']:.1f} s)"
    )


def run(cfg: RunConfig, out: str | Path, resume: bool = False, progress: bool = False) -> dict:
    """Run (or resume) the experiment of ``cfg`` into the folder ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config_path, ckpt_path = out / "config.json", out / "checkpoint.pt"
    if resume:
        if not config_path.exists():
            raise FileNotFoundError(f"cannot resume: {config_path} does not exist")
        saved = json.loads(config_path.read_text())
        if saved != json.loads(json.dumps(cfg.to_dict())):
            raise ValueError(f"cannot resume {out}: its config.json differs from this config")
    config_path.write_text(json.dumps(cfg.to_dict(), indent=2))
    task = make(cfg.task, **cfg.task_options)
    b = task.b if cfg.b is None else cfg.b
    start, algo = 0, None
    if resume and ckpt_path.exists():
        state = torch.load(ckpt_path, weights_only=False)
        start, algo = state["episode"], state["algorithm"]
    algo = algo or make_algorithm(task, cfg, b, generator(cfg.seed, INIT_STREAM))
    ledger = Ledger(out / "episodes.csv", keep_rows=start)
    oracle_R = oracle_value(task, cfg, b, out)
    for t in range(start, cfg.episodes):
        t0 = time.perf_counter()
        gen = generator(cfg.seed, t)
        with torch.no_grad():
            traj = task.rollout(algo.policy, algo.adversary, n=1, generator=gen)
        row = {"episode": t + 1, **evaluate_episode(task, algo, traj, b, oracle_R, cfg, gen)}
        save_played(algo, t + 1, out)
        algo.observe(traj)
        row["info_gain"] = float(algo.model.information_gain.sum())
        row.update(algo.plan(gen))
        row["seconds"] = time.perf_counter() - t0
        row = ledger.append(row)
        _atomic_save({"episode": t + 1, "algorithm": algo}, ckpt_path)
        if progress:
            print(progress_line(row, cfg.episodes), flush=True)
    rows = Ledger.read(out / "episodes.csv")
    summary = {
        "episodes": len(rows),
        "R_T": float(rows[-1]["R_T"]),
        "V_T": float(rows[-1]["V_T"]),
        "oracle_robust_reward": oracle_R,
        "b": b,
        "task": cfg.task,
        "algorithm": cfg.algorithm,
        "regret_unknown": oracle_R is None or math.isnan(float(rows[-1]["R_T"])),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def run_from_dict(data: dict, out: str | Path, **kw) -> dict:
    """``run`` for a config given as a dict (validated like a TOML file)."""
    return run(config_from_dict(data), out, **kw)
