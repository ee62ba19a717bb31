"""Does pi* dominate what the learners played? pi* against a sweep's best played agents.

Issue 15 asks that pi* be at least as good as every robustly feasible policy the learners
play. The ledger compares the two each episode on that episode's noise, and a played
agent that beats pi* there (``regret_cause`` "oracle beaten") may be a lucky draw. This
check scores them again **together**: the ``top`` robustly feasible played agents of a
results folder (all its runs, ranked by their recorded robust J_r) and each distinct pi*
of the folder (the runs' ``oracle.pt``), by best responses of ``br_iters`` steps and
``br_restarts`` starts on one fresh draw of ``particles`` noise sequences: the same
sequences and starts for every agent. pi* **dominates** when no agent that is robustly
feasible on this draw has a larger robust J_r than the best pi* feasible on it; where no
pi* meets b on the draw the verdict is "unknown" (an infeasible pi* is no comparator).

Where pi* does not dominate, ``--polish ROUNDS`` solves it again **from the agents of the
check** (theory/README.md choice 69): the best of them by the oracle's rule (feasible and
largest robust J_r, on a fresh draw) starts ROUNDS rounds of
[`polish_pi_star`][gp_rhc.oracles.polish_pi_star] on that draw, keeping robust J_u
``--margin`` standard errors above b. The polish can fit its own draw, so its answer and
its start are compared on another fresh draw and the better is kept. That one is printed
as the config line ``oracle_policy = [...]`` of the ``[ledger]`` table (a run with it
takes that pi* instead of solving one), and every agent and it are scored once more on a
draw of its own, the verdict printed on that one.

Run: ``python experiments/dominance.py RESULTS_FOLDER [--top 12] [--particles 64]
[--br-iters 200] [--br-restarts 8] [--seed 0] [--oracle OTHER_PI_STAR.pt ...]
[--polish ROUNDS [--margin 2] [--candidates 8]]`` (a sweep's ``out``; every
run in it must share the task and b; runs with ``ledger.oracle = false`` give their
played agents only, and with no pi* at all ``--polish`` makes the first; ``--oracle``
adds another solve of pi* for the same task and b, e.g. another sweep's
``oracles/oracle_<key>.pt``).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path

import torch

from gp_rhc.config import read_run_config
from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise, rollout_sums, true_step
from gp_rhc.integrity import config_hash, load_artifact
from gp_rhc.oracles import FEASIBILITY_TOLERANCE, Oracle, polish_pi_star, score_candidates
from gp_rhc.plotting import load_runs
from gp_rhc.policies import Population, adversary_policy, agent_policy
from gp_rhc.records import read_record
from gp_rhc.solvers import robust_values


@dataclass
class Scored:
    """One agent of the check: where it came from, its recorded and its new values."""

    name: str  # "pi* <oracle key>" or "<run> episode <t>"
    recorded: float  # robust J_r as the ledger recorded it (pi*: its solve's value)
    robust_reward: float  # min_pibar J_r on the check's draw
    robust_utility: float  # min_pibar J_u on the check's draw
    feasible: bool  # robust_utility >= b on the check's draw
    is_oracle: bool
    samples: torch.Tensor | None = None  # [n] J_r per sequence against its best response


def collect(
    folder: Path, top: int, extra: list[Path] = ()
) -> tuple[object, float, list[tuple[str, float, object, bool]]]:
    """The task, b and the agents to score: each distinct pi* of the folder's runs (none
    from a run with ``ledger.oracle = false``; and of
    the oracle files ``extra``, say another sweep's ``oracles/oracle_<key>.pt`` of the same
    task and b) and the ``top`` robustly feasible played agents by recorded robust J_r.

    Returns:
        (task, b, [(name, recorded robust J_r, policy, is_oracle), ...]).

    Raises:
        FileNotFoundError: no run with an episode at or under ``folder``.
        ValueError: runs of different tasks or b.
    """
    data = load_runs(folder)
    setting, task, b = None, None, None
    oracles, played, hashes = {}, [], {}
    for run, rows in ((r.folder, r.rows) for r in data):
        cfg = read_run_config(run)
        hashes[run] = config_hash(cfg.to_dict())
        here = (cfg.task, json.dumps(cfg.task_options, sort_keys=True), cfg.b)
        if setting is None:
            setting, task, b = here, make(cfg.task, **cfg.task_options), cfg.b
        elif here != setting:
            raise ValueError(f"{run}: task or b differs from {data[0].folder}; check one setting")
        records = []  # a run with ledger.oracle = false has no pi*: its agents only
        if cfg.ledger.oracle:
            records.append(load_artifact(run / "oracle.pt", "the oracle", hashes[run]))
        if run == data[0].folder:
            records += [load_artifact(path, "another pi*") for path in extra]
        for record in records:
            key = record.get("oracle_key", record["config_hash"])  # a pooled file: its key
            if (key, record["source"]) not in oracles:  # a polished pi* shares its key
                star = agent_policy(task, cfg.planner.policy)
                star.load_state_dict(record["policy"])
                name = f"pi* {key[:8]} ({record['source']})"
                oracles[key, record["source"]] = (name, record["robust_reward"], star, True)
        for row in rows:
            if float(row["robust_J_u"]) >= b - FEASIBILITY_TOLERANCE:
                played.append((float(row["robust_J_r"]), run, int(row["episode"])))
    played.sort(key=lambda x: -x[0])
    agents = list(oracles.values())
    for value, run, t in played[:top]:
        record = read_record(run, t, hashes[run])
        agents.append((f"{run.name} episode {t}", value, record.policy, False))
    return task, b, agents


def rescore(task, b: float, agents: list, particles: int, iters: int, restarts: int, seed: int):
    """Every agent's robust J_r and J_u on one draw of noise and best-response starts, and
    its J_r per noise sequence against its reward best response (``Scored.samples``, for
    the margin's paired standard error)."""
    pop = Population.of([policy for _, _, policy, _ in agents])
    noise = CommonNoise.draw(task, particles, torch.Generator().manual_seed(seed))
    # the same best-response starts for both objectives
    gen = torch.Generator().manual_seed(seed + 1)
    (R, adversaries), (U, _) = robust_values(
        task, pop, adversary_policy(task), noise, iters, restarts, gen
    )
    values = [[float(e.value) for e in R], [float(e.value) for e in U]]
    # each agent against its own reward best response, same draw
    batch = noise.stacked(pop.K)
    with torch.no_grad():
        step = true_step(task, batch)
        samples = rollout_sums(task, pop, Population.of(adversaries), step, batch)[0]
    return [
        Scored(name, recorded, r, u, u >= b - FEASIBILITY_TOLERANCE, is_oracle, row)
        for (name, recorded, _, is_oracle), r, u, row in zip(agents, *values, samples, strict=True)
    ]


def polish(task, b: float, agents: list, rounds: int, args) -> Oracle:
    """pi* again, from the check's agents (theory/README.md choice 69): the best of them by
    the oracle's rule on a fresh draw of ``args.particles`` sequences (seed
    ``args.seed + 2``), refined by ``rounds`` rounds of
    [`polish_pi_star`][gp_rhc.oracles.polish_pi_star] on the same draw, robust J_u kept
    ``args.margin`` standard errors above b; then the polish's answer or its start,
    whichever ``held_out_choice`` prefers on a draw of its own. Its ``source`` names the
    agent it started from, with ", polished" when the answer was kept."""
    gen = torch.Generator().manual_seed(args.seed + 2)
    noise = CommonNoise.draw(task, args.particles, gen)
    start = best_on_draw(
        task,
        b,
        [policy for _, _, policy, _ in agents],
        [f"best of the dominance check: {name}" for name, *_ in agents],
        noise,
        gen,
        args,
    )
    answer = polish_pi_star(
        task,
        start,
        adversary_policy(task),
        noise,
        rounds,
        candidates=args.candidates,
        br_iters=args.br_iters,
        br_restarts=args.br_restarts,
        generator=gen,
        margin=args.margin,
    )
    return held_out_choice(task, b, [answer, start], args)


def best_on_draw(task, b: float, policies: list, sources: list[str], noise, gen, args) -> Oracle:
    """The best of ``policies`` by the oracle's rule (robustly feasible ``args.margin``
    standard errors above b, then the largest robust J_r) on one draw ``noise``, best
    responses of ``args.br_iters`` x ``args.br_restarts`` started from ``gen``."""
    return score_candidates(
        task,
        policies,
        adversary_policy(task),
        b,
        noise,
        sources,
        args.br_restarts,
        generator=gen,
        iters=args.br_iters,
        margin=args.margin,
    )


def held_out_choice(task, b: float, solves: list[Oracle], args) -> Oracle:
    """The best of ``solves`` by the oracle's rule on a draw that none of them was chosen
    on (seed ``args.seed + 6``; the check uses seeds ``args.seed`` and ``+ 1``, the polish
    ``+ 2``, the verdict ``+ 4`` and ``+ 5``): the polish climbs its own draw, and its
    answer can be below its start on every other one (theory/README.md choice 69). The
    first of ``solves`` wins a tie."""
    gen = torch.Generator().manual_seed(args.seed + 6)
    noise = CommonNoise.draw(task, args.particles, gen)
    return best_on_draw(
        task, b, [o.policy for o in solves], [o.source for o in solves], noise, gen, args
    )


def contenders(scored: list[Scored]) -> tuple[Scored | None, Scored | None]:
    """The best pi* and the best played agent, each among those feasible on this draw and
    by robust J_r (None where none is): the two that ``verdict`` and ``margin_se``
    compare. A pi* that misses b is no comparator (the oracle's rule), whatever its
    reward."""

    def best(agents):
        return max((s for s in agents if s.feasible), key=lambda s: s.robust_reward, default=None)

    return best(s for s in scored if s.is_oracle), best(s for s in scored if not s.is_oracle)


def verdict(scored: list[Scored]) -> tuple[bool | None, float]:
    """(pi* dominates, margin): the margin is the best feasible pi*'s robust J_r minus the
    largest robust J_r of a played agent feasible on this draw (inf when none is). Where no
    pi* is feasible on this draw, (None, nan): unknown, since an infeasible pi* dominates
    nothing."""
    star, rival = contenders(scored)
    if star is None:
        return None, float("nan")
    margin = star.robust_reward - (rival.robust_reward if rival else -float("inf"))
    return margin >= 0, margin


def margin_se(scored: list[Scored]) -> float:
    """The paired standard error of ``verdict``'s margin: of the mean over the draw's
    sequences of (best pi*'s J_r - the best feasible rival's J_r), each against its own
    best response. Common noise makes it far smaller than either value's own error; NaN
    when no pi* or no played agent is feasible or the samples are missing."""
    star, rival = contenders(scored)
    if star is None or rival is None or star.samples is None or rival.samples is None:
        return float("nan")
    diff = star.samples - rival.samples
    return float(diff.std() / math.sqrt(diff.numel()))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument(
        "--oracle", type=Path, action="append", default=[], help="another pi* file to score"
    )
    parser.add_argument("--top", type=int, default=12, help="played agents to score")
    parser.add_argument("--particles", type=int, default=64, help="noise sequences")
    parser.add_argument("--br-iters", type=int, default=200, help="best-response steps")
    parser.add_argument("--br-restarts", type=int, default=8, help="best-response starts")
    parser.add_argument("--seed", type=int, default=0, help="seed of the check's draw")
    parser.add_argument("--polish", type=int, default=0, help="rounds of a new pi*'s polish")
    parser.add_argument("--margin", type=float, default=2.0, help="J_u's margin (in se)")
    parser.add_argument("--candidates", type=int, default=8, help="agents a polish round")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    task, b, agents = collect(args.folder, args.top, args.oracle)
    if not agents:
        parser.error(
            f"{args.folder}: no pi* and no played agent recorded robustly feasible at b = "
            f"{b}, so there is nothing to check or to polish from; add runs that meet b, or "
            "pass --oracle PI_STAR.pt"
        )
    if not args.polish and not any(is_oracle for *_, is_oracle in agents):
        parser.error(
            f"{args.folder}: no pi* to check (its runs have ledger.oracle = false and no "
            "--oracle was given); pass --polish ROUNDS to make one from the played agents"
        )
    seed = args.seed
    if args.polish:
        o = polish(task, b, agents, args.polish, args)
        R, U = float(o.robust_reward.value), float(o.robust_utility.value)
        print(
            f"pi* polished from {o.source!r}: robust J_r {R:.4f}, J_u {U:.4f} on a held-out "
            "draw, where the polish's answer was compared with its start (the start is kept "
            'where the source does not end in ", polished")'
        )
        if not o.feasible:
            print(
                f"warning: this pi* is not robustly feasible {args.margin:g} standard errors "
                f"above b = {b} on the held-out draw (robust J_u {U:.4f}): no pi* with that "
                "margin was found, and a run given it records oracle_feasible = False "
                "wherever it misses b"
            )
        print(f"[ledger]\noracle_policy = {[float(v) for v in o.policy.vector()]}\n")
        agents.append(("pi* (the polish)", R, o.policy, True))
        seed = args.seed + 4  # the verdict on a draw neither the check nor the polish used
    scored = rescore(task, b, agents, args.particles, args.br_iters, args.br_restarts, seed)
    print("| agent | recorded robust J_r | robust J_r | robust J_u | feasible |")
    print("|---|---|---|---|---|")
    for s in scored:
        print(
            f"| {s.name} | {s.recorded:.4f} | {s.robust_reward:.4f} | "
            f"{s.robust_utility:.4f} | {'yes' if s.feasible else 'no'} |"
        )
    dominates, margin = verdict(scored)
    draw = f"b = {b}; {args.particles} noise sequences, best responses {args.br_iters} x "
    draw += str(args.br_restarts)
    if dominates is None:
        best = max(s.robust_utility for s in scored if s.is_oracle)
        print(
            f"\npi* dominates: unknown (no pi* is robustly feasible on this draw: the "
            f"largest robust J_u of a pi* is {best:.4f}; {draw})"
        )
        return
    se = margin_se(scored)
    tie = "; within 2 of them: a tie at this draw's resolution" if abs(margin) < 2 * se else ""
    print(
        f"\npi* dominates: {'yes' if dominates else 'no'} (margin {margin:.4g}, paired "
        f"standard error {se:.2g}{tie}; {draw})"
    )


if __name__ == "__main__":
    main()
