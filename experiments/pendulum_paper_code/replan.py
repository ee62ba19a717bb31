"""One more plan from a finished run's checkpoint, with planner options changed.

From a run's ``checkpoint.pt`` (the model on all its data, the planner with its etas,
the pair planned after the last episode), line 9 and line 10 are solved once more from
that pair, with the evolution planner's options set by ``--set KEY=VALUE`` (VALUE in
JSON: ``--set fresh_noise=true --set rounds=80``). The pair before and after is
replayed on the true f from the same ``--starts`` starts as ``over_starts.py`` does:
mean logged reward and cost and the share of starts at the target. Two option sets on
the same checkpoint compare planners on the same data, without a whole run each.

With ``--fresh-agent`` the plan starts from a newly drawn agent (as a run's initial one,
from a generator seeded by ``--seed``) instead of the checkpoint's, and runs the
planner's ``first_rounds``, as a run's first plan does: whether a plan on the same data
but not warm-started from the run's agent finds what the run did not.

Run: ``python experiments/pendulum_paper_code/replan.py FOLDER [--set KEY=VALUE ...]
[--fresh-agent] [--starts N] [--seed S]`` (one plan: about 5 minutes at n = 2,000 on one
core, about 15 with ``--fresh-agent`` and 175 first rounds).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from gp_rhc.algorithms.rhc_ucrl import initial_agent
from gp_rhc.runner import load_ended_run

try:  # run as a script, this folder is on the path
    from over_starts import at_target
except ImportError:  # imported as experiments.pendulum_paper_code.replan
    from experiments.pendulum_paper_code.over_starts import at_target


def option(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` with VALUE in JSON, as (KEY, value)."""
    key, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"--set takes KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"--set {key}: VALUE must be JSON ({error})") from None


def read(task, policy, adversary, starts: int, seed: int = 11) -> str:
    """The pair's mean logged reward / cost over ``starts`` true episodes, and its share
    of starts at the target."""
    with torch.no_grad():
        traj = task.rollout(policy, adversary, starts, torch.Generator().manual_seed(seed))
    reward, cost, hit = at_target(task, traj)
    share = float(hit.double().mean())
    return f"{float(reward.mean()):.0f} / {float(cost.mean()):.0f} ({share:.2f})"


def fresh_agent(algo, cfg, seed: int) -> None:
    """Put a newly drawn agent in ``algo`` (drawn as ``make_algorithm`` draws a run's
    first one, from a generator seeded by ``seed``) and make its planner's next plan a
    first plan (``plans = 0``: the evolution planner then runs ``first_rounds``), in place."""
    fresh = initial_agent(algo.task, cfg, torch.Generator().manual_seed(seed))
    algo.policy.load_state_dict(fresh.state_dict())
    algo.planner.plans = 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--set", type=option, action="append", default=[], dest="options")
    parser.add_argument("--starts", type=int, default=200)
    parser.add_argument("--seed", type=int, default=123, help="the plan's generator seed")
    parser.add_argument(
        "--fresh-agent", action="store_true", help="plan from a new agent, first_rounds rounds"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    algo, cfg = load_ended_run(args.folder)  # checked against the folder's config.json
    planner, options = algo.planner, dict(args.options)
    for key in ("fresh_noise", "keep_best", "eta_floor"):  # checkpoints from before them
        if not hasattr(planner, key):
            setattr(planner, key, False)
    try:  # the planner's own checks of each option (names and values)
        type(planner)(algo.task, planner.config, torch.Generator(), **options)
    except (TypeError, ValueError) as error:
        parser.error(f"--set: {error}")
    for key, value in options.items():
        setattr(planner, key, value)
    print(f"{args.folder.name}, options {options}")
    print(f"  before: {read(algo.task, algo.policy, algo.adversary, args.starts)}")
    if args.fresh_agent:
        fresh_agent(algo, cfg, args.seed)
        print(f"  a fresh agent (seed {args.seed}), {getattr(planner, 'first_rounds', '-')} rounds")
    t0 = time.perf_counter()
    result = algo.plan(torch.Generator().manual_seed(args.seed))
    seconds = time.perf_counter() - t0
    print(f"  after:  {read(algo.task, result.policy, result.adversary, args.starts)}")
    line9 = {k: round(v, 1) for k, v in result.diagnostics.items() if k.startswith("line9")}
    print(f"  plan {seconds:.0f} s, {line9}")


if __name__ == "__main__":
    main()
