"""GP posterior speed: this project's exact path vs gpytorch, on the same data in the same run.

Task: posterior mean + std + their gradient w.r.t. z for 256 query points, input dim 5,
3 outputs, n in {250, 1000, 4000} (the gradient is of sum(mean) + sum(std)). Compared:

- ours: ``ExactGPModel.predict`` (cached Cholesky, triangular solves, autograd)
- gpytorch default: the same ExactGP in eval mode under gpytorch's default settings
  (above 800 points that is CG / Lanczos, not Cholesky)
- gpytorch LOVE: the same with ``fast_pred_var()``

Warm timings (caches built by one call first) are the median of repeats; the one-off
cost of each cache is reported beside them. Then one episode (H = 50) added to n = 2000
incrementally vs a refit, and the peak memory of the exact path at n = 4000 (measured in
a child process), and at n = 2000 one kernel for all outputs against the per-output path.
Run: ``python benchmarks/gp_posterior.py`` (about four minutes).
"""

from __future__ import annotations

import json
import resource
import statistics
import subprocess
import sys
import time

import gpytorch
import torch

from gp_rhc.models import ExactGPModel

D, P, M = 5, 3, 256


def make_data(n: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    Z = torch.rand(n, D, generator=g, dtype=torch.float64) * 2 - 1
    W = torch.randn(D, P, generator=g, dtype=torch.float64)
    Y = torch.sin(2 * Z @ W) + 0.05 * torch.randn(n, P, generator=g, dtype=torch.float64)
    zq = torch.rand(M, D, generator=g, dtype=torch.float64) * 2 - 1
    return Z, Y, zq


def model_for(Z, Y) -> ExactGPModel:
    model = ExactGPModel(D, P, lengthscale=0.8, outputscale=1.0, noise=0.05**2)
    model.set_data(Z, Y)
    return model


def timed(fn, repeats: int) -> tuple[float, object]:
    out = fn()  # warm-up: builds any cache
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def ours(model, zq):
    def run():
        z = zq.clone().requires_grad_(True)
        mu, sd = model.predict(z)
        (grad,) = torch.autograd.grad(mu.sum() + sd.sum(), z)
        return sd.detach(), grad

    return run


def gpytorch_path(model, zq, love: bool):
    gp, _ = model.to_gpytorch()

    def run():
        z = zq.clone().requires_grad_(True)
        with gpytorch.settings.fast_pred_var(love):
            post = gp(z.expand(P, M, D))
            sd = post.variance.clamp_min(1e-300).sqrt()
            (grad,) = torch.autograd.grad(post.mean.sum() + sd.sum(), z)
        return sd.detach().T, grad

    return run


def cold(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def posterior_rows(sizes=(250, 1000, 4000)) -> list[dict]:
    rows = []
    for n in sizes:
        Z, Y, zq = make_data(n)
        t0 = time.perf_counter()
        model = model_for(Z, Y)
        factor = time.perf_counter() - t0
        repeats = 5 if n <= 1000 else 3
        t_ours, (sd_ref, g_ref) = timed(ours(model, zq), repeats)
        row = {"n": n, "ours_s": t_ours, "ours_factor_s": factor}
        for name, love in (("default", False), ("love", True)):
            first = cold(gpytorch_path(model, zq, love))
            t, (sd, g) = timed(gpytorch_path(model, zq, love), repeats)
            row[f"{name}_s"] = t
            row[f"{name}_first_call_s"] = first
            row[f"{name}_std_err"] = float((sd - sd_ref).abs().max())
            row[f"{name}_grad_err"] = float((g - g_ref).abs().max())
        rows.append(row)
    return rows


def incremental_vs_refit(n: int = 2000, H: int = 50, repeats: int = 7) -> dict:
    """Episode n -> n + H as in a run (the model reached n by earlier episodes of H),
    against a refit on the same n + H points. The two are timed in alternation, one of
    each per repeat, so that a burst of load from other processes (the incremental add
    is memory-bound, the refit compute-bound) falls on both; medians of ``repeats``."""
    Z, Y, _ = make_data(n + H, seed=1)
    t_inc, t_ref = [], []
    model_for(Z, Y)  # warm: the first factorisation of a process pays its page faults
    for _ in range(repeats):
        model = model_for(Z[: n - 4 * H], Y[: n - 4 * H])
        for start in range(n - 4 * H, n, H):  # earlier episodes
            model.add_data(Z[start : start + H], Y[start : start + H])
        t0 = time.perf_counter()
        model.add_data(Z[n:], Y[n:])
        t_inc.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        model_for(Z, Y)
        t_ref.append(time.perf_counter() - t0)
    ratios = sorted(r / i for r, i in zip(t_ref, t_inc, strict=True))
    return {
        "n": n,
        "H": H,
        "incremental_s": statistics.median(t_inc),
        "refit_s": statistics.median(t_ref),
        "ratio_range": (ratios[0], ratios[-1]),
    }


def shared_vs_per_output(n: int = 2000, repeats: int = 7) -> dict:
    """One kernel for every output (rows and solves computed once) against the per-output
    path it replaces, on the same data: the per-output model's lengthscale differs by a
    relative 1e-12 in the last output (the same numbers to rounding, but not shared)."""
    Z, Y, zq = make_data(n)
    shared = model_for(Z, Y)
    ls = torch.full((P, D), 0.8, dtype=torch.float64)
    ls[-1] *= 1 + 1e-12
    per_output = ExactGPModel(D, P, lengthscale=ls, outputscale=1.0, noise=0.05**2)
    per_output.set_data(Z, Y)
    assert shared._data.shared and not per_output._data.cross.shared
    t_shared, (sd_s, g_s) = timed(ours(shared, zq), repeats)
    t_own, (sd_o, g_o) = timed(ours(per_output, zq), repeats)
    return {
        "n": n,
        "shared_s": t_shared,
        "per_output_s": t_own,
        "std_diff": float((sd_s - sd_o).abs().max()),
        "grad_diff": float((g_s - g_o).abs().max()),
    }


def peak_memory_child(n: int) -> None:
    """Child process: peak RSS growth of the exact path at n points."""
    Z, Y, zq = make_data(n)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    ours(model_for(Z, Y), zq)()
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"n": n, "peak_rss_mib": after / 1024, "growth_mib": (after - before) / 1024}))


def peak_memory(n: int = 4000) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--memory-child", str(n)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    print(
        f"torch {torch.__version__}, gpytorch {gpytorch.__version__}, "
        f"threads {torch.get_num_threads()}; d = {D}, p = {P}, {M} queries, float64"
    )
    mem = peak_memory()  # first: a child inherits its parent's peak RSS on Linux
    rows = posterior_rows()
    print("\nposterior mean + std + gradient, warm median seconds (first-call seconds)")
    print(
        f"{'n':>5} {'ours':>9} {'gpytorch':>20} {'LOVE':>20} {'default/ours':>13} "
        f"{'ours/LOVE':>10} {'std err default':>16} {'std err LOVE':>13}"
    )
    for r in rows:
        print(
            f"{r['n']:>5} {r['ours_s']:>9.4f} {r['default_s']:>9.4f} "
            f"({r['default_first_call_s']:>7.3f}) {r['love_s']:>9.4f} "
            f"({r['love_first_call_s']:>7.3f}) "
            f"{r['default_s'] / r['ours_s']:>12.1f}x {r['ours_s'] / r['love_s']:>9.2f}x "
            f"{r['default_std_err']:>16.2e} {r['love_std_err']:>13.2e}"
        )
    print(
        "(ours excludes its one-off factorisation: "
        + ", ".join(f"n={r['n']}: {r['ours_factor_s']:.3f}s" for r in rows)
        + ")"
    )
    inc = incremental_vs_refit()
    print(
        f"\nadd one episode (H = {inc['H']}) at n = {inc['n']}: incremental "
        f"{inc['incremental_s']:.4f} s, refit {inc['refit_s']:.4f} s (medians of "
        f"alternating repeats; per-repeat ratio {inc['ratio_range'][0]:.1f} to "
        f"{inc['ratio_range'][1]:.1f})"
    )
    print(
        f"peak RSS of the exact path at n = {mem['n']}: {mem['peak_rss_mib']:.0f} MiB "
        f"({mem['growth_mib']:.0f} MiB above the process after imports and data)"
    )
    sh = shared_vs_per_output()
    print(
        f"one kernel for all {P} outputs at n = {sh['n']}: {sh['shared_s']:.4f} s, per-output "
        f"path {sh['per_output_s']:.4f} s (max differences: std {sh['std_diff']:.1e}, "
        f"gradient {sh['grad_diff']:.1e})"
    )
    r1000 = next(r for r in rows if r["n"] == 1000)
    print(f"\nspeedup_vs_gpytorch_default_n1000={r1000['default_s'] / r1000['ours_s']:.2f}")
    print(f"incremental_vs_refit_n2000={inc['refit_s'] / inc['incremental_s']:.2f}")
    print(f"shared_kernel_vs_per_output_n2000={sh['per_output_s'] / sh['shared_s']:.2f}")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--memory-child":
        peak_memory_child(int(sys.argv[2]))
    else:
        main()
