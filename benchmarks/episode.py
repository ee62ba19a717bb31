"""Wall time of one RHC-UCRL episode (model update + both solves + ledger) on Pendulum.

The default experiment's config (`experiments/configs/pendulum_rhc_ucrl.toml`, H = 20),
run for 31 episodes; the table gives the seconds of episodes 1, 10, 20 and 31 (the
episode after 30, the issue's target: at most 20 s on 2 cores) and, for the last one,
the time of a model refit from scratch against the incremental update the loop uses.
Run: ``python benchmarks/episode.py`` (about 3 minutes).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import torch

from gp_rhc.config import load_config
from gp_rhc.metrics import Ledger
from gp_rhc.runner import run

CONFIG = Path(__file__).resolve().parents[1] / "experiments" / "configs" / "pendulum_rhc_ucrl.toml"


def main() -> None:
    cfg = load_config(CONFIG, episodes=31)
    with tempfile.TemporaryDirectory() as tmp:
        run(cfg, tmp)
        rows = Ledger.read(Path(tmp) / "episodes.csv")
        algo = torch.load(Path(tmp) / "checkpoint.pt", weights_only=False)["algorithm"]
    print(
        f"torch {torch.__version__}, threads {torch.get_num_threads()}; Pendulum H = 20, "
        f"{cfg.planner.iters} iterations x {cfg.planner.restarts} restarts per solve"
    )
    print(f"{'episode':>8} {'data n':>7} {'seconds':>8}")
    for t in (1, 10, 20, 31):
        print(f"{t:>8} {t * 20:>7} {float(rows[t - 1]['seconds']):>8.2f}")
    model = algo.model
    Z, Y = model.Z, model.Y
    t0 = time.perf_counter()
    model.set_data(Z, Y)
    refit = time.perf_counter() - t0
    model.set_data(Z[:-20], Y[:-20])
    t0 = time.perf_counter()
    model.add_data(Z[-20:], Y[-20:])
    inc = time.perf_counter() - t0
    print(
        f"model update at n = {len(Z)}: incremental {inc * 1e3:.1f} ms, refit {refit * 1e3:.1f} ms "
        f"({refit / inc:.1f}x)"
    )
    last = float(rows[-1]["seconds"])
    print(f"episode_31_seconds={last:.2f} (target <= 20: {'met' if last <= 20 else 'not met'})")


if __name__ == "__main__":
    main()
