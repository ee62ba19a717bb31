"""Tables of an experiment's measured results, computed from its results folder.

    python experiments/summarize.py results/theory_rkhs > experiments/theory_rkhs/RESULTS.md

One row per series (algorithm or variant): seeds, R_T and V_T at the last episode (mean
and 95% Student-t interval over seeds, as every ± of the tables), the fitted log-log
slope of R_T, the last three episodes' robust reward and robust violation, the share of
the last five episodes whose played pair violated the constraint (J_u < b), the mean
coverage of the new transitions, the oracle's robust reward, the wall time of a run, and
for each lemma the share of the audited episodes in which it held; where the runs record
it, the share of episodes whose line 9 was flat in the agent (``line9_zero_gap``); for
runs of 50 episodes or more, the rates table (measured exponents of R_T and V_T against
thm:1's, ``gp_rhc.rates``) and each series' planner error. Every number is read from the
runs' files.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from gp_rhc.audit import LEMMAS
from gp_rhc.plotting import (
    group_runs,
    interval_text,
    load_runs,
    oracle_infeasible_share,
    slope_text,
)


def lemma_shares(group) -> dict:
    """{lemma: "held/checked (v vacuous)"} over the counted episodes of the group's audits:
    a vacuous row (its right side at least the largest possible left side) cannot fail
    and is not counted as holding."""
    held, checked, vacuous = defaultdict(int), defaultdict(int), defaultdict(int)
    for run in group:
        for row in run.audit_file("lemmas.csv"):
            ratio = float(row["log10_ratio"])
            if row["counted"] == "True" and not math.isnan(ratio):
                if row.get("vacuous") == "True":
                    vacuous[row["lemma"]] += 1
                    continue
                checked[row["lemma"]] += 1
                held[row["lemma"]] += ratio <= 1e-9
    out = {}
    for k in LEMMAS:
        if not checked[k] and not vacuous[k]:
            out[k] = "unknown"
        else:
            out[k] = f"{held[k]}/{checked[k]}" + (f" ({vacuous[k]} vacuous)" if vacuous[k] else "")
    return out


def robust_note(runs) -> str:
    """How the robust columns were measured, from the runs' own ``ledger`` budget: a best
    response searched by gradient steps from a few starts finds an upper bound on the
    played agent's robust J (a lower bound on its robust violation), never the truth."""
    budgets = sorted(
        {
            (L["br_iters"], L["br_restarts"], L["eval_particles"])
            for L in (r.cfg["ledger"] for r in runs)
        }
    )
    said = "; ".join(f"{i} steps × {k} starts on {n} noise sequences" for i, k, n in budgets)
    return (
        "Robust J_r, robust J_u and robust violation: each played agent against the ledger's "
        f"best response ({said}; `ledger.br_iters`, `br_restarts`, `eval_particles`), an "
        "upper bound on its robust J and a lower bound on its robust violation: a stronger "
        "best response can lower the one and raise the other "
        "(`experiments/ledger_check.py RUN` measures by how much)."
    )


def oracle_cells(summaries: list[dict], group) -> str:
    """The oracle's columns: robust J_r, robust J_u against b, feasible in how many runs
    (on its own solve's noise) and in what share of episodes it missed b on the fresh
    evaluation noise, the binding gap, and the episodes in which a played policy beat it
    (and those a larger draw did not confirm, ``ledger.switch_particles``);
    "unknown" in each where the runs solved no oracle (``ledger.oracle = false``)."""
    b = summaries[0]["b"]
    feasible = [s.get("oracle_feasible") for s in summaries]
    if all(f is None for f in feasible):  # ledger.oracle = false: nothing to report
        return f"| unknown | unknown / {b:.3g} | unknown (no oracle) | unknown | unknown "
    n_feasible = sum(bool(f) for f in feasible)
    beaten = sum(len(s.get("episodes_oracle_beaten", [])) for s in summaries)
    noise = sum(len(s.get("episodes_beaten_on_draw_only", [])) for s in summaries)
    if noise:  # ledger.switch_particles: a larger draw refused these switches
        beaten = f"{beaten} (and {noise} on their own draw only)"
    gap = [s.get("binding_gap", math.nan) for s in summaries]
    flag = "" if n_feasible == len(summaries) else " **(regret against the least-infeasible)**"
    reward = interval_text([s["oracle_robust_reward"] or math.nan for s in summaries])
    utility = interval_text([s.get("oracle_robust_utility", math.nan) for s in summaries])
    gap_cell = interval_text([100 * g for g in gap]) + (
        "%" if any(math.isfinite(g) for g in gap) else ""
    )
    return (
        f"| {reward} | {utility} / {b:.3g} "
        f"| {n_feasible}/{len(summaries)}{flag}; misses b in "
        f"{100 * np.mean([oracle_infeasible_share(r) for r in group]):.0f}% of episodes "
        f"| {gap_cell} | {beaten} "
    )


def oracle_provenance(summaries: list[dict]) -> str:
    """Where the runs' pi* came from: each distinct (source, seed, number of solves), with
    how many runs were measured against it."""
    found = {}
    for s in summaries:
        if s.get("oracle_feasible") is None:
            continue
        k, seed = s.get("oracle_solves", 1), s["oracle_seed"]
        solved = (
            f"best of {k} solves (seeds {seed}-{seed + k - 1})"
            if k > 1
            else f"one solve (seed {seed})"
            if k == 1
            else f"not solved, scored on the oracle stream of seed {seed}"  # ledger.oracle_policy
        )
        what = f"{solved}: {s['oracle_source']}"
        found[what] = found.get(what, 0) + 1
    if not found:
        return "pi*: none solved."
    runs = [f"{what} ({n} run{'s' if n != 1 else ''})" for what, n in found.items()]
    return "pi*: " + "; ".join(runs) + "."


FLAT_TOL = 0.02  # line 9 is flat where the planned agent beats the zero agent by <= this x H


def recorded(runs, key: str):
    """(run, value) for every episode of ``runs`` that recorded ledger column ``key``."""
    return [(run, float(row[key])) for run in runs for row in run.rows if row.get(key, "") != ""]


def flatness_section(runs) -> list[str]:
    """Per series, the share of episodes whose line 9 was flat in the agent: the planned
    agent's L^(o) at most ``FLAT_TOL`` H above the zero agent's (``line9_zero_gap``;
    theory/README.md, choice 55), and the median gap. Empty where no run has the column
    (runs of an earlier version, or a planner that does not record it)."""
    if not recorded(runs, "line9_zero_gap"):
        return []
    lines = [
        "",
        f"Line 9 against the zero agent: the share of episodes whose planned agent's L^(o) "
        f"was at most {FLAT_TOL:g} H above the zero agent's (line 9 flat in the agent: "
        "its maximiser is arbitrary), over the episodes that recorded it, and the median "
        "gap (`line9_zero_gap`; with the tie-break, the played agent's).",
        "",
        "| series | episodes | line 9 flat | median gap |",
        "|---|---|---|---|",
    ]
    for label, group in group_runs(runs).items():
        seen = recorded(group, "line9_zero_gap")
        flat = sum(gap <= FLAT_TOL * run.task.horizon for run, gap in seen)
        share = f"{100 * flat / len(seen):.0f}%" if seen else "unknown"
        median = f"{np.median([gap for _, gap in seen]):.3g}" if seen else "unknown"
        lines.append(f"| {label} | {len(seen)} | {share} | {median} |")
    return lines


def tie_break_section(runs) -> list[str]:
    """Per series, how often line 9's tie-break played the mean-model agent
    (``line9_tie_break``; theory/README.md, choice 61) and the median of line 9's score
    minus that agent's (``line9_tie_gap``). Empty where no run breaks ties."""
    if not recorded(runs, "line9_tie_break"):
        return []
    lines = [
        "",
        "Line 9's tie-break (`planner.options.tie_break`): the share of plans that played "
        "the mean-model agent (its line-9 score within tie_break H / sqrt(t) of line 9's "
        "own solution), and the median of line 9's score minus the mean-model agent's "
        "(negative: the mean-model agent scored higher on line 9's own objective).",
        "",
        "| series | plans | mean-model agent played | median gap |",
        "|---|---|---|---|",
    ]
    for label, group in group_runs(runs).items():
        played = [v for _, v in recorded(group, "line9_tie_break") if not np.isnan(v)]
        gaps = [v for _, v in recorded(group, "line9_tie_gap") if not np.isnan(v)]
        share = f"{100 * sum(played) / len(played):.0f}%" if played else "unknown"
        median = f"{np.median(gaps):.3g}" if gaps else "unknown"
        lines.append(f"| {label} | {len(played)} | {share} | {median} |")
    return lines


def rates_section(runs) -> list[str]:
    """The rates table (prediction / measured exponent [95%] / held?, gp_rhc.rates) and
    each series' planner error: gradient play's line-9 solve error against the exact DP
    where measured, the exact planner's resolution gap and grid exit where it planned."""
    from gp_rhc.rates import rates_table

    lines = [
        "## Rates",
        "",
        "Exponents of T: nominal (thm:1 written out, log factors dropped: R_T 1/2 + kappa, "
        "V_T 1 - kappa, kappa = 0 for a fixed lam), the explicit bound's own log-log slope "
        "over the same window (its beta_T^H and Gamma_T factors included; needs the audit's "
        "constants), and the measured slope of log X_T over the second half of each run "
        "(lam = T^kappa: across the runs' final values, one run per T), mean over seeds with "
        "a 95% bootstrap interval. Held: the interval's upper end is at most the nominal "
        "exponent (yes), at most the bound's slope (within the log factors), or above both "
        "(no).",
        "",
        "| series | quantity | T | seeds | nominal | bound's slope | measured [95%] | held? "
        "| X_T / sqrt(T Gamma_T) at T/4, T/2, T |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rates_table(runs):
        m, lo, hi = r.measured
        measured = f"{m:.2f} [{lo:.2f}, {hi:.2f}]" if math.isfinite(m) else "unknown"
        bound = f"{r.bound_slope:.2f}" if math.isfinite(r.bound_slope) else "unknown"
        scaled = ", ".join(f"{v:.3g}" for _, v in sorted(r.scaled.items())) or "-"
        lines.append(
            f"| {r.series} | {r.quantity} | {r.T} | {r.seeds} | {r.nominal:.2f} | {bound} "
            f"| {measured} | {r.held} | {scaled} |"
        )
    lines += [
        "",
        "Planner error per series: gradient play's line-9 solve error (the exact DP's "
        "max-min value minus its score of gradient play's choice, on the same model; the "
        "episodes where it was measured), the exact planner's certificate (resolution gap: "
        "the change of the programs' values at half the resolution; grid exit: the share of "
        "hallucinated intervals leaving the state grid). Median [max] over the episodes of "
        "every seed.",
        "",
        "| series | line-9 solve error | resolution gap | grid exit |",
        "|---|---|---|---|",
    ]
    for label, group in group_runs(runs).items():
        cells = []
        for name in ("line9_solve_error", "resolution_gap", "grid_exit"):
            values = [
                float(row[name]) for run in group for row in run.rows if row.get(name, "") != ""
            ]
            values = [v for v in values if math.isfinite(v)]
            cells.append(
                f"{np.median(values):.3g} [{max(values):.3g}]" if values else "not measured"
            )
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines + [""]


def summarize(path: str | Path) -> str:
    """The tables of the ended runs at or under ``path`` (a run still playing has no
    ``summary.json`` and is named in the closing line, not tabled).

    Raises:
        SystemExit: no run under ``path`` has ended.
    """
    runs, playing = [], []
    for run in load_runs(path):
        if run.ended:
            runs.append(run)
        else:
            playing.append(run.progress)
    if not runs:
        raise SystemExit(f"{path}: no run has ended yet (no summary.json in {', '.join(playing)})")
    lines = [
        "| series | seeds | R_T (last) | V_T (last) | slope of R_T [95%] | robust J_r (last 3) "
        "| robust violation (last 3) | infeasible (last 5) | coverage | oracle robust J_r "
        "| oracle robust J_u / b | oracle feasible | binding gap | oracle beaten (episodes) "
        "| episode seconds a run |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    audits, summaries = [], []
    for label, group in group_runs(runs).items():
        oracle = [json.loads((r.folder / "summary.json").read_text()) for r in group]
        summaries += oracle
        lines.append(
            f"| {label} | {len(group)} | {interval_text([r.col('R_T')[-1] for r in group])} "
            f"| {interval_text([r.col('V_T')[-1] for r in group])} "
            f"| {slope_text([r.col('R_T') for r in group])} "
            f"| {interval_text([r.col('robust_J_r')[-3:].mean() for r in group])} "
            f"| {interval_text([r.col('robust_violation')[-3:].mean() for r in group])} "
            f"| {interval_text([(r.col('violation')[-5:] > 0).mean() for r in group])} "
            f"| {interval_text([np.nanmean(r.col('coverage')) for r in group])} "
            + oracle_cells(oracle, group)
            + f"| {interval_text([r.col('seconds').sum() for r in group])} |"
        )
        audits.append((label, lemma_shares(group)))
    lines += [
        "",
        "Each a ± w is the mean over seeds and the half-width of its 95% Student-t "
        "interval, t_{0.975, k-1} s / sqrt(k) over k seeds (the figures' bands).",
        "",
        robust_note(runs),
        "",
        "Oracle: robust J_u of pi* against b; in how many runs b was feasible for it on its "
        "own solve's noise, and in what share of episodes it missed b on the fresh "
        "evaluation noise; the binding gap (how far pi*'s robust reward lies below the best "
        "unconstrained candidate's; about 0 means the constraint is slack). "
        + oracle_provenance(summaries),
        "",
        "Episode seconds a run: the ledger's `seconds` summed over Algorithm 1's episodes "
        "(play, plan and ledger); the warm-up, the plan made on its data and the oracle's "
        "solve are not in it, so a run's wall time is longer.",
        "",
        "Lemma audits: episodes in which each lemma held / episodes checked (non-vacuous); "
        "vacuous rows (a right side at least the largest possible left side) cannot fail "
        "and are counted apart.",
        "",
    ]
    lines.append("| series | " + " | ".join(LEMMAS) + " |")
    lines.append("|---|" + "---|" * len(LEMMAS))
    for label, shares in audits:
        lines.append(f"| {label} | " + " | ".join(shares[k] for k in LEMMAS) + " |")
    lines += flatness_section(runs)
    lines += tie_break_section(runs)
    if any(len(r.rows) >= 50 for r in runs):  # long enough for a rate
        lines += ["", *rates_section(runs)]
    lengths = sorted({len(r.rows) for r in runs})
    span = f"{lengths[0]}" if len(lengths) == 1 else f"{lengths[0]} to {lengths[-1]}"
    warmups = sorted({r.warmup_transitions for r in runs})
    after = "" if warmups == [0] else f" after {'/'.join(map(str, warmups))} warm-up transitions"
    lines += ["", f"({len(runs)} runs of {span} episodes{after}; read from `{path}`.)"]
    if playing:
        lines.append(
            "\nNot tabled, not ended (no summary.json: still playing, or stopped): "
            + f"{', '.join(playing)}."
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a results folder (a sweep's out, or one run)")
    args = parser.parse_args()
    if not args.folder.is_dir():
        parser.error(f"{args.folder} is not a folder; give a results folder, e.g. results/default")
    print(summarize(args.folder), end="")
