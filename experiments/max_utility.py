"""How large can the robust utility be, and which thresholds b bind and are met?

A threshold b tests the constraint of eqn:opt only where it **binds** (the agent of
largest robust reward misses it) and is **met** (some agent's robust utility reaches it).
On the paper-code Pendulum the two ask for the same swing-up, and the best-known pi* for
b = 140 was also the agent of largest robust J_u found: no b was known to do both
(docs/experiments/pendulum_paper_code.md). This script searches for one. From a start
agent (the config's ``ledger.oracle_policy``, else its policy class's initial agent) it
climbs max_pi min_pibar J_u on the true f, J_u first: ``rounds`` rounds of
[`polish_pi_star`][gp_rhc.oracles.polish_pi_star] at an unreachable b (H + 1), where
every candidate misses b and the oracle's rule keeps the one of largest robust J_u (a
(1 + lambda) evolution strategy scored by best responses of ``--br-iters`` steps and
``--br-restarts`` starts on one draw of ``--particles`` sequences; theory/README.md
choice 73). The search fits its own draw, so the start and the answer are scored again
on a draw of their own, and the thresholds

    J_u(start) + margin se(start) < b <= J_u(answer) - margin se(answer)

(robust values on that draw, ``--margin`` standard errors on either side, so that a
fresh draw is unlikely to reverse either verdict) are the ones the start misses and the
answer meets: they bind for the start, the agent of largest robust reward known, and
are met by the answer. Where the answer's robust reward is not below the start's, the
answer is the better reward agent too, and no b binds for the agents known; the script
says so instead.
The start's robust reward is no proof that no other agent earns more within b: "binds"
is relative to the agents known. With ``--b B`` the answer is then polished for eqn:opt
at b = B (robust J_r up, J_u kept ``--margin`` standard errors above B; ``--polish``
rounds, on another draw) and printed as the ``oracle_policy = [...]`` line of a run at B.

Run: ``python experiments/max_utility.py CONFIG [--rounds 12] [--candidates 6]
[--particles 32] [--br-iters 60] [--br-restarts 4] [--step 0.5] [--margin 2] [--seed 0]
[--b B --polish 6] [--ledger-draws K]`` (``--ledger-draws``: both agents' robust J_u on
K draws of the config's own ledger protocol, to show how far one run's reading moves; the
paper-code Pendulum, fast config: about 2 minutes a round of 6
candidates on one core beside another job, 21-23 minutes for 10 rounds).
"""

from __future__ import annotations

import argparse

import torch

from gp_rhc.config import load_config
from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise
from gp_rhc.oracles import Oracle, polish_pi_star, score_candidates
from gp_rhc.policies import Population, adversary_policy, agent_policy
from gp_rhc.solvers import Estimate, robust_values


def start_agent(cfg, task):
    """The search's first agent: ``ledger.oracle_policy`` where the config gives it, else
    the initial agent of ``planner.policy``'s class; and its name."""
    policy = agent_policy(task, cfg.planner.policy)
    if cfg.ledger.oracle_policy is None:
        return policy, f"the initial {cfg.planner.policy} agent"
    policy.set_vector(torch.tensor(cfg.ledger.oracle_policy, dtype=policy.vector().dtype))
    return policy, "ledger.oracle_policy"


def robust_pairs(task, policies: list, noise: CommonNoise, iters: int, restarts: int, seed: int):
    """[(robust J_r, robust J_u)] of each of ``policies`` on ``noise`` as
    [`Estimate`][gp_rhc.solvers.Estimate] pairs, best responses of ``iters`` steps and
    ``restarts`` starts from seed ``seed + 1`` ([`robust_values`][gp_rhc.solvers.robust_values])."""
    gen = torch.Generator().manual_seed(seed + 1)
    (R, _), (U, _) = robust_values(
        task, Population.of(policies), adversary_policy(task), noise, iters, restarts, gen
    )
    return list(zip(R, U, strict=True))


def polish_from(task, policy, b: float, noise: CommonNoise, rounds: int, args, gen) -> Oracle:
    """``rounds`` rounds of ``polish_pi_star`` at ``b`` from ``policy`` on ``noise``
    (``args``' candidates, step, best responses and margin), after scoring ``policy``
    there as the first incumbent. Returns the final incumbent."""
    kw = dict(br_restarts=args.br_restarts, generator=gen, margin=args.margin)
    first = score_candidates(
        task, [policy], adversary_policy(task), b, noise, ["start"], iters=args.br_iters, **kw
    )
    return polish_pi_star(
        task,
        first,
        adversary_policy(task),
        noise,
        rounds,
        candidates=args.candidates,
        step=args.step,
        br_iters=args.br_iters,
        **kw,
    )


def max_utility_search(task, start, noise: CommonNoise, args, gen) -> Oracle:
    """The J_u-first search: ``args.rounds`` rounds of ``polish_pi_star`` from ``start``
    at b = H + 1, which no agent meets (so the oracle's rule keeps the candidate of
    largest robust J_u, whatever the margin), on ``noise``. Returns the final incumbent."""
    return polish_from(task, start, float(task.horizon + 1), noise, args.rounds, args, gen)


def binding_window(start_u: Estimate, answer_u: Estimate, margin: float) -> tuple[float, float]:
    """(lo, hi): the thresholds lo < b <= hi are above the start's robust J_u and below
    the answer's, each by ``margin`` standard errors; empty where lo >= hi."""
    lo = float(start_u.value) + margin * float(start_u.se)
    return lo, float(answer_u.value) - margin * float(answer_u.se)


def ledger_spread(task, cfg, policies: list, draws: int, seed: int) -> torch.Tensor:
    """Robust J_u of each of ``policies`` on ``draws`` independent draws of the ledger's
    own protocol (``ledger.eval_particles`` sequences, best responses of
    ``ledger.br_iters`` steps and ``ledger.br_restarts`` starts): how far the value a run's
    ledger reads for one agent moves from draw to draw, [draws, len(policies)]."""
    rows = []
    for d in range(draws):
        gen = torch.Generator().manual_seed(seed + 1000 + 2 * d)
        noise = CommonNoise.draw(task, cfg.ledger.eval_particles, gen)
        values = robust_pairs(
            task, policies, noise, cfg.ledger.br_iters, cfg.ledger.br_restarts, seed + 1000 + 2 * d
        )
        rows.append([float(u.value) for _, u in values])
    return torch.tensor(rows, dtype=torch.float64)


def constrained_polish(task, answer, b: float, args) -> Oracle:
    """pi* for eqn:opt at ``b`` from the J_u-first answer: ``args.polish`` rounds of
    ``polish_pi_star`` (robust J_r up, J_u kept ``args.margin`` se above b) on a fresh
    draw (seed ``args.seed + 4``)."""
    gen = torch.Generator().manual_seed(args.seed + 4)
    noise = CommonNoise.draw(task, args.particles, gen)
    return polish_from(task, answer, b, noise, args.polish, args, gen)


def verdict_line(values, lo: float, hi: float, margin: float) -> str:
    """What the window says: thresholds that bind for the start and are met by the
    answer, or why there are none (the answer earns more robust reward too, or the window
    is empty). ``values``: [(J_r, J_u)] of the start and the answer on the held-out draw."""
    start_r, answer_r = float(values[0][0].value), float(values[1][0].value)
    if answer_r >= start_r:
        return (
            f"no b binds for the agents known: the answer's robust J_r ({answer_r:.2f}) is "
            f"not below the start's ({start_r:.2f}), so the answer is the better reward "
            f"agent too, and no b that it meets binds"
        )
    if lo < hi:
        return f"b in ({lo:.2f}, {hi:.2f}] binds for the start and is met by the answer"
    return (
        f"no b binds for the start and is met by the answer, {margin:g} se from each: the "
        f"answer's robust J_u less {margin:g} se ({hi:.2f}) is not above the start's plus "
        f"{margin:g} se ({lo:.2f})"
    )


def _row(name: str, values) -> str:
    cells = " ".join(f"{float(e.value):9.2f} {float(e.se):6.2f}" for e in values)
    return f"{name:<22} {cells}"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--rounds", type=int, default=12, help="rounds of the J_u-first search")
    parser.add_argument("--candidates", type=int, default=6, help="agents a round")
    parser.add_argument("--particles", type=int, default=32, help="noise sequences a draw")
    parser.add_argument("--br-iters", type=int, default=60, help="best-response steps")
    parser.add_argument("--br-restarts", type=int, default=4, help="best-response starts")
    parser.add_argument("--step", type=float, default=0.5, help="the first round's sigma")
    parser.add_argument("--margin", type=float, default=2.0, help="se kept on each side of b")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws")
    parser.add_argument("--b", type=float, default=None, help="polish the answer for this b")
    parser.add_argument("--polish", type=int, default=6, help="rounds of the polish at --b")
    parser.add_argument(
        "--ledger-draws", type=int, default=0, help="score both on this many ledger draws too"
    )
    args = parser.parse_args(argv)
    for key in ("candidates", "particles", "br_iters", "br_restarts"):
        if getattr(args, key) < 1:
            parser.error(f"--{key.replace('_', '-')} must be at least 1")
    if args.rounds < 0 or args.ledger_draws < 0:
        parser.error("--rounds and --ledger-draws must be at least 0 (--rounds 0 scores the start)")
    if args.step <= 0 or args.margin < 0:
        parser.error("--step must be > 0 and --margin >= 0")
    cfg = load_config(args.config)
    task = make(cfg.task, **cfg.task_options)
    if args.b is not None and not 0 <= args.b <= task.horizon:
        parser.error(f"--b {args.b}: a threshold on J_u lies in [0, H = {task.horizon}]")
    start, where = start_agent(cfg, task)
    gen = torch.Generator().manual_seed(args.seed)
    answer = max_utility_search(task, start, CommonNoise.draw(task, args.particles, gen), args, gen)
    held_out = CommonNoise.draw(task, args.particles, torch.Generator().manual_seed(args.seed + 2))
    protocol = (args.br_iters, args.br_restarts, args.seed + 2)
    values = robust_pairs(task, [start, answer.policy], held_out, *protocol)
    lo, hi = binding_window(values[0][1], values[1][1], args.margin)
    print(f"start: {where}; {args.rounds} rounds of {args.candidates} candidates, J_u first")
    print(f"held-out draw of {args.particles} sequences (seed {args.seed + 2}):")
    print(f"{'agent':<22} {'robust J_r':>9} {'se':>6} {'robust J_u':>9} {'se':>6}")
    print(_row("start", values[0]))
    print(_row("J_u-first answer", values[1]))
    if args.rounds:  # with no rounds the answer is the start: nothing to compare
        print(verdict_line(values, lo, hi, args.margin))
    print("J_u-first answer: oracle_policy = " + str(answer.policy.vector().tolist()))
    result = {"start": values[0], "answer": values[1], "window": (lo, hi), "pi_star": None}
    if args.ledger_draws:
        spread = ledger_spread(task, cfg, [start, answer.policy], args.ledger_draws, args.seed)
        print(
            f"robust J_u on {args.ledger_draws} draws of the ledger's protocol "
            f"({cfg.ledger.eval_particles} sequences, best responses of "
            f"{cfg.ledger.br_iters} x {cfg.ledger.br_restarts}): mean, sd, min, max"
        )
        for name, column in zip(("start", "J_u-first answer"), spread.T, strict=True):
            print(
                f"{name:<22} {float(column.mean()):9.2f} {float(column.std()):6.2f} "
                f"{float(column.min()):9.2f} {float(column.max()):9.2f}"
            )
        result["ledger_spread"] = spread
    if args.b is not None:
        star = constrained_polish(task, answer.policy, args.b, args)
        check = robust_pairs(task, [star.policy], held_out, *protocol)[0]
        met = float(check[1].value) - args.margin * float(check[1].se) >= args.b
        print(_row(f"pi* at b = {args.b:g}", check) + ("" if met else "  (misses b - margin se)"))
        if not met:
            print(f"warning: this pi* is not robustly feasible {args.margin:g} se above b")
        print("oracle_policy = " + str(star.policy.vector().tolist()))
        result["pi_star"] = (star, check)
    return result


if __name__ == "__main__":
    main()
