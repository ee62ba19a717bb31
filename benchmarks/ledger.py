"""The ledger's evaluation protocol: pi_t and pi* in one batched best response per
objective, against one best response per policy (the path it replaces).

The binding RKHS world of the theory experiment (H = 10, b = 6), the experiment's ledger
budget (16 particles, 60 best-response steps, 4 random restarts plus the box's 2 corners
and the grid argmin), pi_t a random affine agent and pi* the oracle's policy. Both paths
use the same noise and the same restart draws; their robust values must agree to float
precision (the batched path's members are independent). Run:
``python benchmarks/ledger.py`` (about a minute).
"""

from __future__ import annotations

import time

import torch

from gp_rhc.config import load_config
from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise
from gp_rhc.policies import adversary_policy, agent_policy
from gp_rhc.runner import robust_values
from gp_rhc.seeding import generator

REPEATS = 3


def main() -> None:
    torch.set_num_threads(1)
    cfg = load_config("experiments/theory_rkhs/run.toml")
    task = make(cfg.task, **cfg.task_options)
    pi_t = agent_policy(task).randomize(torch.Generator().manual_seed(1), 1.0)
    pi_star = agent_policy(task)
    pi_star.set_vector(torch.tensor([-3.0, -1.0]))
    start = adversary_policy(task)
    gen = generator(0, 0)
    noise = CommonNoise.draw(task, cfg.ledger.eval_particles, gen)
    state = gen.get_state()
    timings = {"one batch (pi_t and pi*)": [], "one best response per policy": []}
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        batched = robust_values(task, [pi_t, pi_star], start, noise, cfg, state)
        timings["one batch (pi_t and pi*)"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        single = [robust_values(task, [p], start, noise, cfg, state)[0] for p in (pi_t, pi_star)]
        timings["one best response per policy"].append(time.perf_counter() - t0)
    gap = max(
        abs(float(a.value) - float(b.value))
        for pair_a, pair_b in zip(batched, single, strict=True)
        for a, b in zip(pair_a, pair_b, strict=True)
    )
    print("| path | seconds (best of 3) |\n|---|---|")
    best = {k: min(v) for k, v in timings.items()}
    for k, v in best.items():
        print(f"| {k} | {v:.3f} |")
    ratio = best["one best response per policy"] / best["one batch (pi_t and pi*)"]
    print(f"\nlargest difference of the robust values between the paths: {gap:.2e}")
    print(f"batched_vs_per_policy={ratio:.2f}")


if __name__ == "__main__":
    main()
