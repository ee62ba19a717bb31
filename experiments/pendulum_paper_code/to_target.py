"""Transitions and wall time to the target: our paper-code Pendulum runs against the
published ones.

The target (issues 15 and 17) is the published plateau's reach: logged reward >= -100 with
logged cost <= 60 (the budget), in the published code's units.

- **Published runs** (``experiments/anchors/pendulum_rhc_ucrl_run{0,1,2}.csv``, one random
  start an episode): the first episode at which the rolling mean over ``--window``
  episodes meets the target, in true transitions (200 an episode), and their level over
  the last 500 episodes. The files carry no times: the published code's wall time on this
  machine is a separate measurement (docs/experiments/pendulum_paper_code.md).
- **Our runs** (results folders): the first played pair whose mean over ``--starts``
  random starts (``over_starts.py``, the like-for-like reading of a rolling mean) meets
  the target, in true transitions by the end of its episode (the warm-up's random play
  plus 200 an episode), and the run's wall time until that pair was planned
  (``ready_seconds``: from the run's start, the warm-up's first plan and every
  episode's evaluation by the ledger included). A run that never meets it reads "not
  reached", with the transitions and seconds it did run.
- **The count**: how many of our runs reach the target, with a two-sided 95% interval of
  the rate (Clopper-Pearson), and whether more than half do (the issue's target is the
  median run). Runs of one config and code are independent draws of it (a run's outcome
  is one draw of the code's float order too: ``experiments/float_order.py``). With
  ``--against FOLDER ...`` (runs of another config or code) the second group is counted
  alike, and Fisher's exact test (two-sided) gives the p-value of "both groups have one
  rate".
- **Planning time**: the range over the run's episodes of the ledger's ``plan_seconds``
  (each plan's lines 9 and 10, issue 15's 60 s target), "not recorded" for runs made
  before that column.

Run: ``python experiments/pendulum_paper_code/to_target.py [FOLDER ...] [--against
FOLDER ...] [--window N] [--starts N]`` (the published rows alone without folders; a few
seconds a run).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import torch

from gp_rhc.audit import ledger_episodes
from gp_rhc.calibration import clopper_pearson_upper
from gp_rhc.config import read_run_config
from gp_rhc.envs import make

try:  # run as a script, this folder is on the path
    from over_starts import TARGET_COST, TARGET_REWARD, meets_target, over_starts
except ImportError:  # imported as experiments.pendulum_paper_code.to_target
    from experiments.pendulum_paper_code.over_starts import (
        TARGET_COST,
        TARGET_REWARD,
        meets_target,
        over_starts,
    )

ANCHORS = Path(__file__).resolve().parents[1] / "anchors"
PUBLISHED = [ANCHORS / f"pendulum_rhc_ucrl_run{k}.csv" for k in range(3)]
STEPS = 200  # transitions an episode (Pendulum-v1's time limit)


def first_at_target(reward: torch.Tensor, cost: torch.Tensor, window: int) -> int | None:
    """The number of episodes after which the rolling mean over the last ``window``
    episodes first has reward >= -100 and cost <= 60, or None if it never does.

    Args:
        reward, cost: the logged reward and cost per episode [E], in order.
        window: episodes per rolling mean (>= 1); no mean before ``window`` episodes.
    """
    if window < 1:
        raise ValueError(f"`window` must be >= 1, got {window}")
    if len(reward) < window:
        return None
    kernel = torch.ones(1, 1, window, dtype=torch.float64) / window
    r, c = (torch.conv1d(x.double()[None, None], kernel)[0, 0] for x in (reward, cost))
    hit = meets_target(r, c).nonzero()
    return None if len(hit) == 0 else int(hit[0]) + window


def published_rows(window: int) -> list[dict]:
    """Per published run: episodes and transitions to the target, the last-500 level."""
    rows = []
    for path in PUBLISHED:
        with path.open() as fh:
            table = list(csv.DictReader(fh))
        reward = torch.tensor([float(r["Reward"]) for r in table])
        cost = torch.tensor([float(r["Cost"]) for r in table])
        episodes = first_at_target(reward, cost, window)
        rows.append(
            {
                "run": path.stem,
                "episodes": episodes,
                "transitions": None if episodes is None else STEPS * episodes,
                "seconds": None,
                "level": f"{float(reward[-500:].mean()):.0f} / {float(cost[-500:].mean()):.0f}",
                "ran": f"{len(table)} episodes",
                "plans": "-",
            }
        )
    return rows


def ready_seconds(folder: Path, episodes: int) -> list[float]:
    """Seconds from the run's start until the pair of each episode 1..``episodes`` was
    planned (the warm-up's first plan included), from the folder's file times:
    ``config.json`` is written as the run starts, ``played/episode_T.json`` as episode T
    ends, and the ledger's ``seconds`` of episode T span its play, its evaluation and the
    planning of the next pair, so pair T was ready at the record's time minus them. A run
    resumed after a stop counts the stop too.

    Raises:
        ValueError: the file times cannot be a run's (a time before the run's start, or
            a pair ready before the one before it): the folder was copied without them.
    """
    rows = ledger_episodes(folder)
    start = (folder / "config.json").stat().st_mtime
    out = []
    for t in range(1, episodes + 1):
        end = (folder / "played" / f"episode_{t:04d}.json").stat().st_mtime
        out.append(end - float(rows[t]["seconds"]) - start)
        if out[-1] < 0 or (len(out) > 1 and out[-1] < out[-2]):
            raise ValueError(
                f"{folder}: the file times are not a run's (pair {t} ready "
                f"{out[-1]:.0f} s after the start): copied without them? (cp -a keeps them)"
            )
    return out


def plan_seconds_range(folder: Path) -> str:
    """The smallest and largest ``plan_seconds`` of the run's ledger ("10-70 s"), or "not
    recorded" where no episode has one."""
    rows = ledger_episodes(folder).values()
    seconds = [float(v) for r in rows if (v := r.get("plan_seconds"))]  # blank: before it
    if not seconds:
        return "not recorded"
    return f"{min(seconds):.0f}-{max(seconds):.0f} s"


def our_row(folder: Path, starts: int) -> dict:
    """The first played pair of the run in ``folder`` whose mean over ``starts`` starts
    meets the target: transitions by the end of its episode, and the run's wall time until
    it was planned (or what the run did run)."""
    cfg = read_run_config(folder)
    warmup = cfg.warmup_episodes * make(cfg.task, **cfg.task_options).horizon
    means = over_starts(folder, starts, with_next=False)
    try:
        ready, ran = ready_seconds(folder, len(means)), None
    except ValueError:  # file times lost: wall times unknown, the rest still holds
        ready, ran = ["unknown"] * len(means), "unknown s (file times lost in a copy)"
    hit = next((t for t, row in enumerate(means) if meets_target(row["reward"], row["cost"])), None)
    last = means[-1] if means else None
    if ran is None:
        end = max(p.stat().st_mtime for p in (folder / "played").iterdir())
        ran = f"{end - (folder / 'config.json').stat().st_mtime:.0f} s"
    return {
        "run": folder.name,
        "episodes": None if hit is None else hit + 1,
        "transitions": None if hit is None else warmup + STEPS * (hit + 1),
        "seconds": None if hit is None else ready[hit],
        "level": "-" if last is None else f"{last['reward']:.0f} / {last['cost']:.0f} (last)",
        "ran": f"{warmup + STEPS * len(means)} transitions, {ran}",
        "plans": plan_seconds_range(folder),
    }


def success_count(rows: list[dict], confidence: float = 0.95) -> tuple[int, int, float, float]:
    """(k, n, low, high): k of the n rows reach the target, and the rate's
    ``confidence`` interval [low, high] (`rate_interval`)."""
    n, k = len(rows), sum(row["transitions"] is not None for row in rows)
    if n == 0:
        raise ValueError("no runs to count: give at least one results folder")
    return k, n, *rate_interval(k, n, confidence)


def rate_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The two-sided ``confidence`` interval (low, high) of a rate seen k times in n
    (Clopper-Pearson, each side at (1 - confidence) / 2; low = 0 where k = 0, high = 1
    where k = n)."""
    side = 1 - (1 - confidence) / 2
    return 1 - clopper_pearson_upper(n - k, n, side), clopper_pearson_upper(k, n, side)


def same_rate_p(a: tuple[int, int], b: tuple[int, int]) -> float:
    """Fisher's exact two-sided p-value of "k_a of n_a and k_b of n_b are draws of one
    rate", for a = (k_a, n_a) and b = (k_b, n_b)."""
    from scipy.stats import fisher_exact

    (k_a, n_a), (k_b, n_b) = a, b
    return float(fisher_exact([[k_a, n_a - k_a], [k_b, n_b - k_b]]).pvalue)


def print_count(label: str, rows: list[dict]) -> tuple[int, int]:
    """Print the count line of ``rows`` (`success_count`); return (k, n)."""
    k, n, low, high = success_count(rows)
    median = "yes" if 2 * k > n else "no"
    print(f"\n{label}: {k} of {n} runs reach the target; the rate's 95% interval")
    print(f"[{low:.2f}, {high:.2f}] (Clopper-Pearson); the median run reaches it: {median}")
    return k, n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="*", type=Path)
    parser.add_argument(
        "--against", nargs="+", type=Path, default=[], help="a second group of results folders"
    )
    parser.add_argument("--window", type=int, default=20, help="published: rolling episodes")
    parser.add_argument("--starts", type=int, default=200, help="ours: starts per pair")
    args = parser.parse_args()
    if args.window < 1:
        parser.error(f"--window must be at least 1, got {args.window}")
    if args.starts < 2:
        parser.error(f"--starts must be at least 2, got {args.starts}")
    if args.against and not args.folders:
        parser.error("--against compares with the folders given first: give those too")
    for folder in args.folders + args.against:  # before any run is read
        if not (folder / "episodes.csv").is_file():
            parser.error(f"{folder} is not a results folder with episodes: no episodes.csv")
    torch.set_num_threads(1)
    ours = [our_row(f, args.starts) for f in args.folders]
    others = [our_row(f, args.starts) for f in args.against]
    names = [row["run"] for row in ours + others]
    if len(set(names)) < len(names):  # the same folder names in both groups
        for row, f in zip(ours + others, args.folders + args.against, strict=True):
            row["run"] = f"{f.parent.name}/{f.name}"
    rows = published_rows(args.window) + ours + others
    print(f"Target: logged reward >= {TARGET_REWARD:g} with cost <= {TARGET_COST:g}")
    print(f"(published: rolling mean of {args.window} episodes; ours: mean over each played")
    print(f"pair's {args.starts} starts)\n")
    print("| run | transitions to the target | wall time to it | level | ran | a plan |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        to = "not reached" if row["transitions"] is None else f"{row['transitions']:,}"
        secs = row["seconds"]
        secs = "-" if secs is None else secs if isinstance(secs, str) else f"{secs:.0f} s"
        print(f"| {row['run']} | {to} | {secs} | {row['level']} | {row['ran']} | {row['plans']} |")
    if ours:
        a = print_count("ours" if not others else "the folders", ours)
    if others:
        b = print_count("--against", others)
        print(f"\none rate for both (Fisher's exact test, two-sided): p = {same_rate_p(a, b):.2f}")


if __name__ == "__main__":
    main()
