"""How far can the ledger's robust values be from the truth? A stronger best response on
the ledger's own noise says (issue 15).

The ledger's robust J_r and J_u of an episode, min_pibar J_g(f, pi, pibar), are the values
of the best adversary that ``ledger.br_iters`` gradient steps from ``ledger.br_restarts``
starts found on the episode's ``ledger.eval_particles`` noise sequences. An adversary
found is an adversary: each is an **upper bound** on the true minimum over the class, so
a weak best response makes pi_t look more robust than it is (robust J_u too high, robust
violation too low) and moves regret by the difference of two such errors.

For each ended episode of a run this script replays the episode (the played pair from
``played/``, the episode's generator, so the ledger's noise and starts are drawn again:
the replayed trajectory must equal the recorded one, else it refuses), scores pi_t and the
comparator (pi* of ``oracle.pt``, or the played agent the ledger switched to) by

- the ledger's own protocol (its budget, its batch): the **replay**, which should equal
  the recorded values (it measures the float-order fragility of a batch that differs only
  in float order where it does not), and
- a **stronger** best response on the same noise and starts (``--br-iters``,
  ``--br-restarts``),

and prints, per episode, the recorded value, the replay and the **tighter** (the smaller
of the two bounds, the best upper bound on the true minimum known), with regret and
robust violation on each, then how many verdicts (pi_t robustly feasible, pi* robustly
feasible, the sign of the regret) the tighter values change. The tighter value is still
an upper bound: the check can show the ledger wrong, never right.

Run: ``python experiments/ledger_check.py RUN_FOLDER [--br-iters 200] [--br-restarts 8]
[--episodes 1 3 ...]`` (a run folder with ``episodes.csv`` and ``played/``).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
from pathlib import Path

import torch

from gp_rhc.config import read_run_config
from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise
from gp_rhc.integrity import IntegrityError, config_hash
from gp_rhc.metrics import instantaneous_regret, violation
from gp_rhc.oracles import FEASIBILITY_TOLERANCE
from gp_rhc.records import EpisodeRecord, read_record
from gp_rhc.runner import load_pi_star, robust_values
from gp_rhc.seeding import generator

#: (value, its ledger column, whose: 0 pi_t and 1 the comparator, objective: 0 J_r and 1 J_u)
VALUES = (
    ("J_r", "robust_J_r", 0, 0),
    ("J_u", "robust_J_u", 0, 1),
    ("star_J_r", "oracle_J_r", 1, 0),
    ("star_J_u", "oracle_J_u", 1, 1),
)


def load_record(folder: Path, cfg, t: int) -> EpisodeRecord:
    """Episode t's record (``played/``), checked to be of the run ``cfg`` and episode t."""
    return read_record(folder, t, config_hash(cfg.to_dict()))


def ledger_draw(task, cfg, record: EpisodeRecord) -> tuple[CommonNoise, torch.Tensor]:
    """The ledger's noise and best-response generator state of ``record``'s episode,
    drawn again as [`play_episode`][gp_rhc.runner.play_episode] and
    [`evaluate_episode`][gp_rhc.runner.evaluate_episode] drew them: the played rollout
    from the episode's generator, then the evaluation noise.

    Raises:
        IntegrityError: the replayed trajectory is not the recorded one (the draws would
            not be the ledger's).
    """
    gen = generator(cfg.seed, record.episode - 1)
    with torch.no_grad():
        traj = task.rollout(record.policy, record.adversary, n=1, generator=gen)
    if not torch.equal(traj.inputs.reshape(record.inputs.shape), record.inputs):
        raise IntegrityError(
            f"episode {record.episode} does not replay: its trajectory differs from the "
            "recorded one, so the ledger's draws cannot be made again"
        )
    noise = CommonNoise.draw(task, cfg.ledger.eval_particles, gen)
    return noise, gen.get_state()


def comparator_of(folder: Path, task, cfg, source: str):
    """The policy a ledger row's ``comparator`` names: pi* ("oracle (...)") or a played
    agent ("played, episode k"); None for an empty source (no oracle)."""
    if not source:
        return None
    if source.startswith("played, episode "):
        return load_record(folder, cfg, int(source.rsplit(" ", 1)[1])).policy
    return load_pi_star(folder, task, cfg)


def check_episode(task, cfg, folder: Path, row: dict, strong) -> dict:
    """Episode ``row["episode"]``'s robust values: recorded, replayed with the ledger's
    budget, and the tighter of the replay and the ``strong`` budget's (a
    [`LedgerConfig`][gp_rhc.config.LedgerConfig]), for pi_t and the comparator.

    Returns:
        {"episode", and per value ("J_r", "J_u", "star_J_r", "star_J_u") the keys
        "recorded_<v>", "replay_<v>", "tighter_<v>"} (comparator values NaN without one).
    """
    record = load_record(folder, cfg, int(row["episode"]))
    star = comparator_of(folder, task, cfg, row["comparator"])
    policies = [record.policy] + ([] if star is None else [star])
    noise, state = ledger_draw(task, cfg, record)
    stronger = dataclasses.replace(cfg, ledger=strong)
    replay = robust_values(task, policies, record.adversary, noise, cfg, state)
    strong_values = robust_values(task, policies, record.adversary, noise, stronger, state)
    out = {"episode": int(row["episode"])}
    for name, column, who, g in VALUES:
        out[f"recorded_{name}"] = float(row[column]) if row[column] else math.nan
        if who < len(policies):
            replayed = float(replay[who][g].value)
            out[f"replay_{name}"] = replayed
            out[f"tighter_{name}"] = min(replayed, float(strong_values[who][g].value))
        else:  # no comparator: its values are unknown
            out[f"replay_{name}"] = out[f"tighter_{name}"] = math.nan
    return out


def verdicts(values: dict, kind: str, b: float) -> tuple[bool, bool, float, float]:
    """(pi_t robustly feasible, pi* robustly feasible, regret, robust violation) on the
    ``kind`` values ("recorded" or "tighter") of one episode."""
    J_r, J_u = values[f"{kind}_J_r"], values[f"{kind}_J_u"]
    star_r, star_u = values[f"{kind}_star_J_r"], values[f"{kind}_star_J_u"]
    regret = instantaneous_regret(None if math.isnan(star_r) else star_r, J_r)
    tol = b - FEASIBILITY_TOLERANCE
    return J_u >= tol, star_u >= tol, regret, violation(b, J_u)


def report(checks: list[dict], b: float, strong) -> list[str]:
    """The per-episode table and the summary lines."""
    lines = [
        f"Stronger best response: {strong.br_iters} steps, {strong.br_restarts} starts; b = {b:g}.",
        "",
        "| episode | robust J_r: recorded / replay / tighter | robust J_u: recorded / replay "
        "/ tighter | pi* robust J_r: recorded / tighter | pi* robust J_u: recorded / tighter "
        "| regret: recorded / tighter | robust violation: recorded / tighter |",
        "|---|---|---|---|---|---|---|",
    ]
    changed = {"pi_t feasible": 0, "pi* feasible": 0, "regret sign": 0}
    for c in checks:
        old, new = verdicts(c, "recorded", b), verdicts(c, "tighter", b)
        changed["pi_t feasible"] += old[0] != new[0]
        changed["pi* feasible"] += old[1] != new[1] and not math.isnan(c["tighter_star_J_u"])
        changed["regret sign"] += (old[2] < 0) != (new[2] < 0)
        cells = [f"{c[f'{k}_J_r']:.3f}" for k in ("recorded", "replay", "tighter")]
        cells_u = [f"{c[f'{k}_J_u']:.3f}" for k in ("recorded", "replay", "tighter")]
        lines.append(
            f"| {c['episode']} | {' / '.join(cells)} | {' / '.join(cells_u)} "
            f"| {c['recorded_star_J_r']:.3f} / {c['tighter_star_J_r']:.3f} "
            f"| {c['recorded_star_J_u']:.3f} / {c['tighter_star_J_u']:.3f} "
            f"| {old[2]:.3f} / {new[2]:.3f} | {old[3]:.3f} / {new[3]:.3f} |"
        )

    def largest(name: str, kind: str) -> float:
        return max(abs(c[f"{kind}_{name}"] - c[f"recorded_{name}"]) for c in checks)

    replay = max(largest(n, "replay") for n in ("J_r", "J_u"))
    lines += [
        "",
        f"Replay against the recorded values: largest difference {replay:.3g}.",
        f"Tighter against recorded: robust J_r down by up to {largest('J_r', 'tighter'):.3f}, "
        f"robust J_u by up to {largest('J_u', 'tighter'):.3f} (pi_t).",
        f"Verdicts the tighter values change, in {len(checks)} episode(s) checked: "
        + ", ".join(f"{k} {v}" for k, v in changed.items())
        + ". The tighter values are upper bounds on the true minima: the check can show the "
        "ledger wrong, never right.",
    ]
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a run folder (episodes.csv and played/)")
    parser.add_argument(
        "--br-iters",
        type=int,
        default=200,
        help="gradient steps of the stronger best response (default: 200)",
    )
    parser.add_argument(
        "--br-restarts",
        type=int,
        default=8,
        help="starts of the stronger best response (default: 8)",
    )
    parser.add_argument("--episodes", type=int, nargs="*", help="default: every ended episode")
    args = parser.parse_args(argv)
    ledger = args.run / "episodes.csv"
    if not ledger.exists():
        parser.error(f"{args.run} holds no episodes.csv: not a run folder, or no episode ended")
    cfg = read_run_config(args.run)
    task = make(cfg.task, **cfg.task_options)
    b = task.b if cfg.b is None else cfg.b
    rows = list(csv.DictReader(ledger.open()))
    wanted = set(args.episodes or [int(r["episode"]) for r in rows])
    missing = wanted - {int(r["episode"]) for r in rows}
    if missing:
        parser.error(f"--episodes {sorted(missing)}: not in {ledger}")
    strong = dataclasses.replace(cfg.ledger, br_iters=args.br_iters, br_restarts=args.br_restarts)
    checks = [
        check_episode(task, cfg, args.run, row, strong)
        for row in rows
        if int(row["episode"]) in wanted
    ]
    print("\n".join(report(checks, b, strong)))


if __name__ == "__main__":
    main()
