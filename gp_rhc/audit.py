"""Lemma audits: both sides of the appendix's lemmas, evaluated on a finished run.

For each episode t the run wrote a record (``played/episode_XXXX.json``,
[`EpisodeRecord`][gp_rhc.records.EpisodeRecord]): the pair (pi_t, pibar_t) it played, the
etas and beta_{t-1} of the solve that chose them, the model's size and hyperparameters
before the episode, and the episode's transitions. The audit reads only the records, the
config and the ledger (no pickled object), rebuilds the model of episode t, draws
``particles`` noise sequences (common to the true and the hallucinated rollouts, so the
lemmas' couplings hold pathwise), and evaluates:

- ``transition_bind``: ||f(s, pi(s), pibar(s)) - f(s', ...)|| <= L_f sqrt(1 + L_pi^2 +
  L_pibar^2) ||s - s'|| on the pairs (s_h, s~_h) of true and hallucinated states;
- ``reward_bind`` / ``utility_bind``: |J_g(f) - J_g(f~)| <= L_g sqrt(...) sum_h E||s_h -
  s~_h||, for every eta of the episode's solves (where the planner recorded none, the
  exact planner's tabular eta, for eta = 0 and the constant corner etas:
  [`fixed_etas`][gp_rhc.audit.fixed_etas]);
- ``state_bind``: ||s_h - s~_h|| <= 2 beta ((1 + L_f + 2 beta L_sigma) sqrt(...))^{h-1}
  sum_{h' < h} ||sigma(s_h', ...)||, per particle and step;
- ``calibration``: max_j |f_j(z) - s_j - mu_j(z)| / (beta sigma_j(z)) <= 1 on the visited
  inputs (the played episode and the particles' true paths), i.e. f in M_{t-1} there;
- ``opt_viol_bound``: [b - min_pibar J_u^(o)(pi_t, pibar)]_+ <= c R_max / lam;
- ``robust_viol_bound``: [b - J_u(f, pi_t, pibar_t)]_+ <= 2 L_u H beta_T^H C^H (1 + alpha)
  sum_h E||sigma||;
- ``opt_pes_rew_util``: r_t <= 4 L_{r,lam,u} beta_T^H C^H H sum_h E||sigma||.

Each row holds LHS, RHS and log10(LHS / RHS) (RHS may overflow a float; the ratio is
computed in log space). A lemma whose constant is unknown (an indicator utility has no
L_u) or that does not apply (lam = 0) is reported as such, never guessed. Episode 1's
policy is the random initial one, not chosen by line 9: lemmas about Algorithm 1's choice
(opt_viol_bound, robust_viol_bound, opt_pes_rew_util) are not counted for it.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from gp_rhc import bounds
from gp_rhc.hallucination import CommonNoise, HallucinatedModel, rollout_path, true_step
from gp_rhc.integrity import IntegrityError, atomic_write_text, config_hash
from gp_rhc.policies import eta_policy
from gp_rhc.records import EpisodeRecord, model_data, read_records, read_warmup
from gp_rhc.seeding import AUDIT_STREAM, TRAJECTORY_STREAM, generator
from gp_rhc.solvers import Player, best_response, gradient_play, hallucinated_value
from gp_rhc.validation import require_int

LEMMAS = (
    "transition_bind",
    "reward_bind",
    "utility_bind",
    "state_bind",
    "calibration",
    "optimism",
    "opt_viol_bound",
    "robust_viol_bound",
    "opt_pes_rew_util",
)
ALGORITHM_LEMMAS = ("opt_viol_bound", "robust_viol_bound", "opt_pes_rew_util")
FIELDS = ("episode", "lemma", "lhs", "rhs", "log10_ratio", "counted", "vacuous", "note")


@dataclass(frozen=True)
class AuditOptions:
    """Budget and the constants the paper leaves open: c > 2 (lem:opt_viol_bound; the
    ratio is reported at c = 2, so a ratio <= 1 holds for every c > 2) and R_max = H (the
    largest value of J_r with r in [0, 1])."""

    particles: int = 16
    c: float = 2.0
    minmax_iters: int = 60
    minmax_restarts: int = 4
    lsigma_points: int = 2000
    every: int = 1  # audit episodes 1, every, 2 every, ... and the last (long runs)

    def __post_init__(self) -> None:
        require_int("audit option `every`", self.every)

    def audited(self, episode: int, last: int) -> bool:
        """True when ``episode`` (of ``last`` done) is one this audit examines."""
        return episode in (1, last) or episode % self.every == 0


def _log10(x: float) -> float:
    return math.log10(x) if x > 0 else -math.inf


def _row(t, lemma, lhs, log10_rhs, note="", counted=True, lhs_max=None) -> dict:
    """One audit row. ``lhs_max`` is the largest value the left side can take at all (b
    for a violation, H for a return difference or a regret): a right side at least that
    large cannot fail, and the row is marked ``vacuous`` rather than counted as holding."""
    ratio = _log10(lhs) - log10_rhs if math.isfinite(log10_rhs) else -math.inf
    rhs = 10.0**log10_rhs if log10_rhs < 300 else math.inf
    vacuous = lhs_max is not None and log10_rhs >= _log10(lhs_max)
    return dict(
        episode=t,
        lemma=lemma,
        lhs=lhs,
        rhs=rhs,
        log10_ratio=ratio,
        counted=counted,
        vacuous=vacuous,
        note=note,
    )


def _unknown(t, lemma, note) -> dict:
    return dict(
        episode=t,
        lemma=lemma,
        lhs=math.nan,
        rhs=math.nan,
        log10_ratio=math.nan,
        counted=False,
        vacuous=False,
        note=note,
    )


def _pairwise_ratio(task, policy, adversary, s, s_tilde, L) -> float:
    """lem:transition_bind: max over pairs of ||f(s,..) - f(s~,..)|| / (L ||s - s~||), log10."""
    s, s_tilde = s.reshape(-1, s.shape[-1]), s_tilde.reshape(-1, s.shape[-1])
    gap = (s - s_tilde).norm(dim=-1)
    keep = gap > 1e-12
    if not keep.any():
        return -math.inf
    s, s_tilde, gap = s[keep], s_tilde[keep], gap[keep]
    fs = task.f(s, policy(s), adversary(s))
    ft = task.f(s_tilde, policy(s_tilde), adversary(s_tilde))
    return float(((fs - ft).norm(dim=-1) / (L * gap)).max().log10())


def _state_bind_ratio(D, sig_norm, beta, C_t) -> float:
    """lem:state_bind per particle and step h >= 1, in log10 (C_t^{h-1} may overflow)."""
    H = sig_norm.shape[-1]
    cum = sig_norm.cumsum(-1)  # [n, H]: sum_{h' < h} for h = 1..H
    h = torch.arange(1, H + 1, dtype=torch.float64)
    log_rhs = math.log10(2 * beta) + (h - 1) * math.log10(C_t) + cum.clamp_min(1e-300).log10()
    log_lhs = D[..., 1:].clamp_min(1e-300).log10()
    return float((log_lhs - log_rhs).max())


def min_optimistic_utility(hm, policy, adversary, eta, opts: AuditOptions, gen) -> float:
    """min_pibar J_u^(o)(pi, pibar) = min_pibar max_eta J_u(f~): adversaries descend and
    etas ascend together, ``minmax_restarts`` pairs at once (one from the played pair);
    then, for each final adversary, eta is maximised again on its own, and the smallest
    of those maxima is returned (an upper estimate of the min over pibar)."""
    from gp_rhc.policies import Population

    R = opts.minmax_restarts
    advs = Population(adversary, R, gen, spread=3.0)
    etas = Population(eta, R, gen, spread=1.0)
    noise = hm.noise.stacked(R)

    def per_restart() -> torch.Tensor:
        step = hm.step(etas, noise)
        return rollout_path(hm.task, policy, advs, step, noise).J_u.mean(-1)  # [R]

    players = [
        Player("adversaries", advs, "sum", -1, 0.1, clip=math.inf),
        Player("etas", etas, "sum", 1, 0.1, clip=math.inf),
    ]
    gradient_play(players, lambda: {"sum": per_restart().sum()}, "sum", opts.minmax_iters)
    # J_u^(o)(pi, pibar) is a max over eta for each pibar: re-maximise eta against each
    # final adversary (from the played eta and from that restart's eta) before the min;
    # keeping the joint play's own minimum would under-report it
    values = []
    for r in range(R):
        adv = advs.member(r)
        best = -math.inf
        for start in (eta, etas.member(r)):
            est, _ = hallucinated_value(
                hm, policy, adv, "J_u", "optimistic", copy.deepcopy(start), opts.minmax_iters
            )
            best = max(best, float(est.value))
        values.append(best)
    return min(values)


def rebuild_model(task, cfg, data: tuple[torch.Tensor, torch.Tensor], record: EpisodeRecord):
    """The exact GP of episode t: the run's model kind with the episode's recorded
    hyperparameters and the first ``record.n_data`` transitions of ``data`` (inputs [n, d],
    targets [n, p], every episode's, in order)."""
    from gp_rhc.models.base import build_model

    n = record.n_data
    if data[0].shape[0] < n:
        raise IntegrityError(
            f"episode {record.episode} was planned on {n} transitions and the run's records "
            f"hold {data[0].shape[0]} (is its played/warmup.json missing?); rerun the run"
        )
    model = build_model(task, cfg.model, cfg.seed)
    model.load_hyperparameters(record.hyperparameters)
    if n:
        model.set_data(data[0][:n], data[1][:n])
    return model


def standardized_errors_of(task, model, Z: torch.Tensor) -> torch.Tensor:
    """(f(z) - s - mu(z)) / sigma(z) [n, p] on inputs Z [n, d]: noise-free errors, the
    calibration plot's data."""
    with torch.no_grad():
        mu, sigma = model.predict(Z)
        return (task.true_difference(Z) - mu) / sigma


def fixed_etas(task) -> dict:
    """The etas the binding lemmas are checked with where the planner recorded none (the
    exact planner's eta is a table per step and state, not a policy): eta = 0 (the mean
    model) and the constant etas at the corners of [-1, 1]^p (tanh(3) = 0.995 of the
    way), the hallucinated paths that stray furthest. lem:transition_bind to
    lem:state_bind hold for every eta, so these are checks of the lemmas, not of the
    planner's eta; ``{"eta = 0": eta, "eta = corner 0": eta, ...}``."""
    template = eta_policy(task)
    etas = {"eta = 0": template}
    for k, theta in enumerate(template.corner_vectors()):
        etas[f"eta = corner {k}"] = copy.deepcopy(template)
        etas[f"eta = corner {k}"].set_vector(theta)
    return etas


def audit_episode(
    task, cfg, b, rec: EpisodeRecord, model, run_constants, row_csv, opts, gen
) -> list[dict]:
    """The lemma rows of one episode (see the module docstring)."""
    t, beta = rec.episode, rec.beta
    pi, pibar = rec.policy, rec.adversary
    H = task.horizon
    noise = CommonNoise.draw(task, opts.particles, gen)
    L_pi, L_pibar = rec.L_pi, rec.L_pibar
    root = math.sqrt(1 + L_pi**2 + L_pibar**2)
    rows: list[dict] = []
    with torch.no_grad():
        P = rollout_path(task, pi, pibar, true_step(task, noise), noise)
        Z = P.inputs
        sig_norm = model.predict(Z)[1].norm(dim=-1)  # [n, H]
        sigma_sum = float(sig_norm.sum(-1).mean())
    L_sigma = run_constants["L_sigma"][t]
    if beta <= 0:
        return [_unknown(t, lem, "beta = 0: no confidence set") for lem in LEMMAS]
    # calibration on the visited inputs: the played episode's and the particles' paths
    visited = torch.cat([rec.inputs, Z.reshape(-1, Z.shape[-1])])
    ratio = float(standardized_errors_of(task, model, visited).abs().max()) / beta
    rows.append(_row(t, "calibration", ratio, 0.0, f"max |f - mu| / (beta sigma), beta={beta:.4g}"))
    hm = HallucinatedModel(task, model, beta, noise)
    bind_lemmas = ("transition_bind", "reward_bind", "utility_bind", "state_bind")
    worst = {k: (-math.inf, None, None) for k in bind_lemmas}  # (log10 ratio, eta, value)
    for name, eta in (rec.etas() or fixed_etas(task)).items():
        with torch.no_grad():
            Q = rollout_path(task, pi, pibar, hm.step(eta), noise)
            D = (P.states - Q.states).norm(dim=-1)  # [n, H+1]
            gap_sum = float(D[:, :H].sum(-1).mean())
            checks = {}
            if task.L_f is not None:
                checks["transition_bind"] = _pairwise_ratio(
                    task, pi, pibar, P.states[:, :H], Q.states[:, :H], task.L_f * root
                )
                C_t = (1 + task.L_f + 2 * beta * L_sigma) * root
                checks["state_bind"] = _state_bind_ratio(D, sig_norm, beta, C_t)
            for lemma, L_g, J, Jt in (
                ("reward_bind", task.L_r, P.J_r, Q.J_r),
                ("utility_bind", task.L_u, P.J_u, Q.J_u),
            ):
                if L_g is not None:
                    lhs = float((J.mean() - Jt.mean()).abs())
                    checks[lemma] = (lhs, _log10(L_g * root * gap_sum))
        for lemma, value in checks.items():
            ratio = value if not isinstance(value, tuple) else _log10(value[0]) - value[1]
            if ratio > worst[lemma][0]:
                worst[lemma] = (ratio, name, value)
    for lemma, (ratio, name, value) in worst.items():
        note = f"worst over etas: {name}, {opts.particles} particles"
        if name is None:
            rows.append(_unknown(t, lemma, "a Lipschitz constant is unknown"))
        elif isinstance(value, tuple):  # |J_g - J~_g| <= H: a right side >= H cannot fail
            rows.append(_row(t, lemma, value[0], value[1], note, lhs_max=float(H)))
        else:  # a ratio of norms, per pair or per step: no a priori largest left side
            rows.append(_unknown(t, lemma, note) | {"log10_ratio": ratio, "counted": True})
    rows.append(optimism_row(t, hm, rec, P, opts))
    rows += _algorithm_rows(task, b, rec, hm, sigma_sum, P, run_constants, row_csv, opts, gen)
    return rows


def optimism_row(t, hm, rec: EpisodeRecord, P, opts: AuditOptions) -> dict:
    """Optimism of the confidence set for the played pair: J^(p)_g <= J_g(f) <= J^(o)_g
    for g in {r, u} (eqn:opt_def, eqn:pes_def), on the audit's common noise.

    J^(o)_g is maximised (J^(p)_g minimised) over the affine eta class by gradient steps
    from the episode's own etas: a lower (upper) estimate of the paper's max (min) over
    every eta, so a failure here can be the eta class or its solve, not only a failed
    calibration (theory/README.md). The row's ratio is the worst of J_g(f) / J^(o)_g and
    J^(p)_g / J_g(f); above 1, optimism failed.
    """
    eps = 1e-9
    worst, note = -math.inf, ""
    for g, J_true in (("r", float(P.J_r.mean())), ("u", float(P.J_u.mean()))):
        for sense, prefix, line in (("optimistic", "o", "line9"), ("pessimistic", "p", "line10")):
            start = copy.deepcopy(rec.eta(line, g))  # None: a fresh eta
            est, _ = hallucinated_value(
                hm, rec.policy, rec.adversary, f"J_{g}", sense, start, opts.minmax_iters
            )
            J_h = float(est.value)
            ratio = (
                (J_true + eps) / (J_h + eps)
                if sense == "optimistic"
                else (J_h + eps) / (J_true + eps)
            )
            if math.log10(ratio) > worst:
                worst = math.log10(ratio)
                note = f"J_{g}(f) = {J_true:.4g}, J^({prefix})_{g} = {J_h:.4g}"
    return _unknown(t, "optimism", note) | {"log10_ratio": worst, "counted": True}


def _algorithm_rows(task, b, rec, hm, sigma_sum, P, K, row_csv, opts, gen) -> list[dict]:
    """The three lemmas about Algorithm 1's choice of (pi_t, pibar_t)."""
    t, lam, H = rec.episode, rec.weight, task.horizon
    counted = t > 1
    note0 = "" if counted else "initial policy, not chosen by line 9: not counted"
    R_max, c = float(H), opts.c
    rows = []
    if lam <= 0:
        rows.append(_unknown(t, "opt_viol_bound", "lam = 0: the lemma needs lam > 0"))
    else:  # started from the played eta, or from eta = 0 where none was recorded
        eta_u = rec.eta("line9", "u")
        eta_u = eta_policy(task) if eta_u is None else eta_u  # eta_policy's start: eta = 0
        J_opt = min_optimistic_utility(hm, rec.policy, rec.adversary, eta_u, opts, gen)
        rows.append(
            _row(
                t,
                "opt_viol_bound",
                max(0.0, b - J_opt),
                _log10(c * R_max / lam),
                note0 or f"min_pibar J_u^(o) = {J_opt:.4g}, c = {c:g}, R_max = H",
                counted,
                lhs_max=b,
            )
        )
    log_C_beta = bounds.log10_power_term(K["beta_T"], K["C"], H)
    viol = max(0.0, b - float(P.J_u.mean()))
    if task.L_u is None or lam <= 0:
        rows.append(_unknown(t, "robust_viol_bound", "L_u unknown or lam = 0"))
    else:
        rhs = bounds.log10_violation_episode(
            task.L_u, K["beta_T"], K["C"], H, sigma_sum, c, R_max, lam
        )
        rows.append(
            _row(
                t,
                "robust_viol_bound",
                viol,
                rhs,
                note0 or f"C^H beta_T^H = 10^{log_C_beta:.1f}",
                counted,
                lhs_max=b,
            )
        )
    regret = float(row_csv["regret"])
    if (task.L_u is None and lam > 0) or math.isnan(regret):
        rows.append(_unknown(t, "opt_pes_rew_util", "L_u unknown or no oracle (regret unknown)"))
    else:
        L = task.L_r if lam == 0 else bounds.L_rlu(task.L_r, task.L_u, lam)
        rhs = bounds.log10_regret_episode(L, K["beta_T"], K["C"], H, sigma_sum)
        rows.append(
            _row(
                t,
                "opt_pes_rew_util",
                regret,  # signed: a negative regret holds, and is shown as it is
                rhs,
                note0 or f"regret = {regret:.4g}",
                counted,
                lhs_max=float(H),
            )
        )
    return rows


def run_constants(task, cfg, records: list[EpisodeRecord], data, opts: AuditOptions, gen) -> dict:
    """Run-wide constants of thm:1: L_sigma (estimated per audited episode, on uniform
    points of the box and the data so far: with ``opts.every > 1`` its maximum is over
    the audited episodes only), the largest L_pi, L_pibar and L_sigma over the
    episodes, C from them, and beta_T = max_t beta_t (the last record's beta after its
    data included). ``data``: the model's transitions in order
    ([`model_data`][gp_rhc.records.model_data])."""
    from gp_rhc.bounds import C_constant, estimate_L_sigma

    L_sigma = {}
    last = records[-1].episode
    for rec in (r for r in records if opts.audited(r.episode, last)):
        model = rebuild_model(task, cfg, data, rec)
        n = rec.n_data + task.horizon
        z = torch.cat([task.sample_box(opts.lsigma_points, gen), data[0][:n]])
        L_sigma[rec.episode] = estimate_L_sigma(model, z)
    L_pi = max(r.L_pi for r in records)
    L_pibar = max(r.L_pibar for r in records)
    L_sig = max(L_sigma.values())
    L_f = task.L_f
    return {
        "L_f": L_f,
        "L_r": task.L_r,
        "L_u": task.L_u,
        "L_pi": L_pi,
        "L_pibar": L_pibar,
        "L_sigma": L_sigma,
        "L_sigma_max": L_sig,
        "C": None if L_f is None else C_constant(L_f, L_sig, L_pi, L_pibar),
        "beta_T": max([r.beta for r in records] + [records[-1].next_beta]),
    }


def auditable(cfg, task=None) -> bool:
    """Whether a run config's model is an exact GP (what the lemmas' sigma is); ``task``:
    the config's task, built here if None."""
    from gp_rhc.envs import make
    from gp_rhc.models.base import build_model
    from gp_rhc.models.exact import ExactGPModel

    task = make(cfg.task, **cfg.task_options) if task is None else task
    return isinstance(build_model(task, cfg.model, cfg.seed), ExactGPModel)


def ledger_episodes(run_dir: Path) -> dict[int, dict]:
    """The rows of ``episodes.csv`` by episode, checked to be episodes 1..K in order."""
    from gp_rhc.metrics import Ledger

    rows = {int(r["episode"]): r for r in Ledger.read(run_dir / "episodes.csv")}
    if sorted(rows) != list(range(1, len(rows) + 1)):
        raise IntegrityError(f"{run_dir / 'episodes.csv'} does not hold episodes 1..K in order")
    return rows


def finished_audit(run_dir: str | Path, opts: AuditOptions) -> tuple[list, dict] | None:
    """The audit already written in ``run_dir/audit`` when it belongs to the run's current
    config and checkpoint and was made with the options ``opts``; else None."""
    from gp_rhc.config import read_run_config

    run_dir = Path(run_dir)
    try:
        constants = json.loads((run_dir / "audit" / "constants.json").read_text())
        cfg = read_run_config(run_dir)
        episodes = len(ledger_episodes(run_dir))
        with open(run_dir / "audit" / "lemmas.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, ValueError, TypeError, IntegrityError):
        return None
    same = (
        constants.get("config_hash") == config_hash(cfg.to_dict())
        and constants.get("episodes") == episodes
        and constants.get("options") == dataclasses.asdict(opts)
    )
    if not same:
        return None
    for r in rows:
        r.update(
            episode=int(r["episode"]),
            lhs=float(r["lhs"]),
            rhs=float(r["rhs"]),
            log10_ratio=float(r["log10_ratio"]),
            counted=r["counted"] == "True",
            vacuous=r["vacuous"] == "True",
        )
    return rows, constants


def audit_run(
    run_dir: str | Path,
    opts: AuditOptions | None = None,
    force: bool = True,
    progress: bool = False,
) -> tuple[list, dict]:
    """Audit every episode of a run's ledger from its records; writes ``audit/lemmas.csv``
    (one row per episode and lemma), ``audit/constants.json`` (written last, with the
    run's config hash and the options) and ``audit/summary.csv``.

    Args:
        run_dir: the run folder.
        opts: the audit's budget and open constants.
        force: recompute even when a finished audit of this config, checkpoint and
            options is on disk (``force=False`` returns that one).
        progress: print a line per audited episode.

    Returns:
        The rows and the constants.
    """
    from gp_rhc.algorithms import penalty_weight
    from gp_rhc.config import read_run_config
    from gp_rhc.envs import make

    opts = opts or AuditOptions()
    run_dir = Path(run_dir)
    if not force and (done := finished_audit(run_dir, opts)) is not None:
        if progress:
            print(f"audit {run_dir}: reusing the finished audit (--force recomputes it)")
        return done
    for name in ("config.json", "episodes.csv"):
        if not (run_dir / name).exists():
            raise FileNotFoundError(f"{run_dir} is not a run folder: {name} is missing")
    cfg = read_run_config(run_dir)
    task = make(cfg.task, **cfg.task_options)
    b = task.b if cfg.b is None else cfg.b
    if not auditable(cfg, task):  # the sparse GP's variance is not the exact posterior's
        raise ValueError(
            f"the lemma audits need an exact GP; model.kind = {cfg.model.kind!r} is not one"
        )
    run_hash = config_hash(cfg.to_dict())
    ledger = ledger_episodes(run_dir)
    done = len(ledger)
    if not done:
        raise FileNotFoundError(f"{run_dir / 'episodes.csv'} holds no episode yet")
    records = read_records(run_dir, done, run_hash)
    warmup = read_warmup(run_dir, cfg.warmup_episodes * task.horizon, run_hash)
    data = model_data(records, warmup)
    gen = generator(cfg.seed, AUDIT_STREAM)
    K = run_constants(task, cfg, records, data, opts, gen)
    rows, errors = [], []
    for rec in (r for r in records if opts.audited(r.episode, done)):
        t0 = time.perf_counter()
        model = rebuild_model(task, cfg, data, rec)
        rows += audit_episode(task, cfg, b, rec, model, K, ledger[rec.episode], opts, gen)
        if progress:
            print(
                f"audit {run_dir.name}: episode {rec.episode}/{done} "
                f"({time.perf_counter() - t0:.1f} s)",
                flush=True,
            )
        z = standardized_errors_of(task, model, rec.inputs)
        errors += [
            {"episode": rec.episode, "output": j, "error": float(e)}
            for row in z
            for j, e in enumerate(row)
        ]
    out = run_dir / "audit"
    out.mkdir(exist_ok=True)
    _write_csv(out / "errors.csv", errors, ("episode", "output", "error"))
    _write_csv(out / "lemmas.csv", rows, FIELDS)
    table = summarize(rows)
    _write_csv(out / "summary.csv", table, list(table[0]))
    constants = dict(K)
    constants["L_sigma"] = {str(k): v for k, v in K["L_sigma"].items()}
    # the algorithm's own lam: 0 for RH-UCRL, whose config may carry one it ignores
    lam = penalty_weight(cfg)
    constants.update(H=task.horizon, lam=lam, b=b, c=opts.c, R_max=float(task.horizon))
    constants.update(config_hash=run_hash, episodes=done, options=dataclasses.asdict(opts))
    atomic_write_text(out / "constants.json", json.dumps(constants, indent=2))  # written last
    return rows, constants


def summarize(rows: list[dict]) -> list[dict]:
    """One line per lemma: the episodes counted, how many held, failed or were vacuous (a
    right side at least the largest possible left side: the row cannot fail), the worst
    LHS/RHS over the non-vacuous rows (10^max log10 ratio) and where, and the verdict:
    "NO (...)" when any failed (with 1e-9 of float slack), "vacuous" when every row was,
    "yes" otherwise, "unknown" when nothing could be computed."""
    table = []
    for lemma in LEMMAS:
        mine = [r for r in rows if r["lemma"] == lemma and r["counted"]]
        mine = [r for r in mine if not math.isnan(r["log10_ratio"])]
        if not mine:
            notes = {r["note"] for r in rows if r["lemma"] == lemma}
            table.append(
                dict(
                    lemma=lemma,
                    episodes=0,
                    held=0,
                    failed=0,
                    vacuous=0,
                    worst_ratio=math.nan,
                    worst_episode="",
                    holds="unknown",
                    note="; ".join(sorted(notes))[:80],
                )
            )
            continue
        vacuous = [r for r in mine if r["vacuous"]]
        live = [r for r in mine if not r["vacuous"]]
        failed = [r["episode"] for r in live if r["log10_ratio"] > 1e-9 / math.log(10)]
        worst = max(live or mine, key=lambda r: r["log10_ratio"])
        if failed:
            verdict = f"NO ({len(failed)} episodes: {_first(failed)})"
        else:
            verdict = "vacuous" if not live else "yes"
        table.append(
            dict(
                lemma=lemma,
                episodes=len(mine),
                held=len(live) - len(failed),
                failed=len(failed),
                vacuous=len(vacuous),
                worst_ratio=10.0 ** worst["log10_ratio"] if worst["log10_ratio"] > -300 else 0.0,
                worst_episode=worst["episode"],
                holds=verdict,
                note=worst["note"][:80],
            )
        )
    return table


def _first(episodes: list, k: int = 5) -> str:
    return ", ".join(map(str, episodes[:k])) + (", ..." if len(episodes) > k else "")


def format_table(table: list[dict]) -> str:
    """The audit table as Markdown: per lemma the rows that held, failed and were vacuous
    (could not fail), the worst LHS/RHS of the non-vacuous rows, and the verdict."""
    lines = [
        "| lemma | episodes checked | held | failed | vacuous | worst LHS/RHS | at episode "
        "| verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        ratio = "unknown" if math.isnan(r["worst_ratio"]) else f"{r['worst_ratio']:.3g}"
        lines.append(
            f"| {r['lemma']} | {r['episodes']} | {r['held']} | {r['failed']} | {r['vacuous']} "
            f"| {ratio} | {r['worst_episode']} | {r['holds']} |"
        )
    return "\n".join(lines)


def _write_csv(path: Path, rows: list[dict], fields) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(fields))
        writer.writeheader()
        writer.writerows(rows)


def worst_case_trajectory(run_dir: str | Path, particles: int = 8) -> Path:
    """The last played policy of a run against the worst-case adversary for the utility
    (a best response on the true f), written to ``trajectory.csv`` in the run folder: per
    state coordinate and the utility u, one row per particle and step (``series``,
    ``particle``, ``x``, ``mean``), what the trajectory figure draws. Reads the run's
    config and its last episode record."""
    from gp_rhc.config import read_run_config
    from gp_rhc.envs import make

    run_dir = Path(run_dir)
    cfg = read_run_config(run_dir)
    task = make(cfg.task, **cfg.task_options)
    done = len(ledger_episodes(run_dir))
    last = read_records(run_dir, done, config_hash(cfg.to_dict()))[-1]
    gen = generator(cfg.seed, TRAJECTORY_STREAM)
    noise = CommonNoise.draw(task, particles, gen)
    _, worst = best_response(task, last.policy, last.adversary, "J_u", noise, generator=gen)
    with torch.no_grad():
        path = rollout_path(task, last.policy, worst, true_step(task, noise), noise)
    names = getattr(task, "state_names", None) or [f"s[{i}]" for i in range(task.state_dim)]
    series = [(names[i], path.states[..., i]) for i in range(task.state_dim)]
    series.append(("utility u", path.utilities))
    table = [
        {"series": name, "particle": k, "x": i, "mean": float(v)}
        for name, values in series
        for k in range(values.shape[0])
        for i, v in enumerate(values[k].tolist())
    ]
    out = run_dir / "trajectory.csv"
    _write_csv(out, table, ("series", "particle", "x", "mean"))
    return out
