"""The paper-code reading scripts against hand-solved cases and a plain loop."""

import csv
import math
import os
from pathlib import Path

import pytest
import torch

from experiments.pendulum_paper_code.to_target import (
    PUBLISHED,
    first_at_target,
    plan_seconds_range,
    published_rows,
    ready_seconds,
    same_rate_p,
    success_count,
)


def test_the_success_count_and_its_interval_where_solved_by_hand():
    """Clopper-Pearson at its closed forms: with no success in n the upper end is
    1 - 0.025^(1/n) (P(0 of n) = (1 - p)^n = 0.025), with n of n the lower end is
    0.025^(1/n); and k of n is 1 - (n - k of n) mirrored."""
    miss, hit = {"transitions": None}, {"transitions": 2000}
    assert success_count([miss] * 5) == (0, 5, 0.0, pytest.approx(1 - 0.025 ** (1 / 5)))
    assert success_count([hit] * 4) == (4, 4, pytest.approx(0.025 ** (1 / 4)), 1.0)
    k, n, low, high = success_count([hit, miss, miss, miss, miss, miss, miss, miss, miss])
    _, _, low_m, high_m = success_count([miss] + [hit] * 8)
    assert (
        (k, n) == (1, 9) and low == pytest.approx(1 - high_m) and high == pytest.approx(1 - low_m)
    )
    assert 0 < low < 1 / 9 < high < 1
    with pytest.raises(ValueError, match="no runs"):
        success_count([])


def test_one_rate_for_two_groups_where_solved_by_hand():
    """Fisher's two-sided p: with 3 successes among 4 + 4 runs split 3 / 0, the tables
    of the hypergeometric law (a's count j = 0..3, P(j) = C(4, j) C(4, 3 - j) / C(8, 3))
    as or less likely than the observed one are j = 0 and 3: p = (4 + 4) / 56."""
    assert same_rate_p((3, 4), (0, 4)) == pytest.approx(8 / 56)
    assert same_rate_p((0, 4), (3, 4)) == pytest.approx(8 / 56)  # symmetric
    assert same_rate_p((1, 5), (1, 5)) == pytest.approx(1.0)  # the same count


def test_the_rolling_mean_meets_the_target_where_solved_by_hand():
    # Five episodes at -200, then -50: a window of 5 holding j episodes at -50 has mean
    # -200 + 30 j >= -100 from j = 4 on, first after episode 5 + 4 = 9.
    reward = torch.tensor([-200.0] * 5 + [-50.0] * 10)
    assert first_at_target(reward, torch.full((15,), 10.0), 5) == 9
    # The cost binds: costs 100 then 0 with a window of 2 reach a mean of 50 <= 60 when
    # the first 0 enters, after episode 9.
    cost = torch.tensor([100.0] * 8 + [0.0] * 7)
    assert first_at_target(torch.full((15,), -50.0), cost, 2) == 9
    assert first_at_target(torch.full((15,), -150.0), torch.zeros(15), 3) is None
    assert first_at_target(reward[:4], torch.zeros(4), 5) is None  # no full window
    with pytest.raises(ValueError, match="window"):
        first_at_target(reward, reward, 0)


def test_the_published_rows_agree_with_a_plain_loop():
    window = 10
    with PUBLISHED[1].open() as fh:
        table = [(float(r["Reward"]), float(r["Cost"])) for r in csv.DictReader(fh)]
    want = None
    for end in range(window, len(table) + 1):
        chunk = table[end - window : end]
        if sum(r for r, _ in chunk) / window >= -100 and sum(c for _, c in chunk) / window <= 60:
            want = end
            break
    assert want is not None
    row = published_rows(window)[1]
    assert row["episodes"] == want and row["transitions"] == 200 * want


def planted_run(folder, ends: tuple[float, float]) -> None:
    """A run folder started at 1000 s whose episodes 1 and 2 (50 and 40 s in the ledger)
    wrote their records at the times ``ends``."""
    (folder / "played").mkdir(exist_ok=True)
    (folder / "config.json").write_text("{}")
    (folder / "episodes.csv").write_text("episode,seconds\n1,50\n2,40\n")
    os.utime(folder / "config.json", (1000, 1000))
    for t, end in enumerate(ends, 1):
        path = folder / "played" / f"episode_{t:04d}.json"
        path.write_text("{}")
        os.utime(path, (end, end))


def test_each_pair_is_ready_when_its_episode_starts(tmp_path):
    """The run starts at 1000 s; the warm-up's plan ends at 1300, episode 1 (50 s of play
    and the next plan) at 1350, episode 2 (40 s) at 1390: pairs 1 and 2 were ready 300
    and 350 s into the run."""
    planted_run(tmp_path, (1350, 1390))
    assert ready_seconds(tmp_path, 2) == pytest.approx([300.0, 350.0])


def test_the_plan_time_range_is_the_ledgers_plan_seconds(tmp_path):
    """Three episodes planned in 61.4, 12.2 and 30 s read "12-61 s"; a ledger whose first
    episode predates the column (blank) counts the others only; one without the column
    reads "not recorded"."""
    (tmp_path / "episodes.csv").write_text("episode,plan_seconds\n1,61.4\n2,12.2\n3,30\n")
    assert plan_seconds_range(tmp_path) == "12-61 s"
    (tmp_path / "episodes.csv").write_text("episode,plan_seconds\n1,\n2,90.6\n")
    assert plan_seconds_range(tmp_path) == "91-91 s"
    (tmp_path / "episodes.csv").write_text("episode,seconds\n1,50\n")
    assert plan_seconds_range(tmp_path) == "not recorded"


def test_a_run_has_plateaued_when_its_last_window_moved_by_at_most_tol_h(tmp_path):
    """A planted run of CartPole (H = 50) with robust J_r 10 for 4 episodes, then 20, 22,
    20, 22 (hand-solved: the last 2 average 21, the 2 before 21, change 0), and one whose
    last 2 average 25 against 21 before: change 4 > 0.05 H = 2.5."""
    import json

    from experiments.plateau import judge_runs, windows
    from gp_rhc.config import config_dict, load_config

    assert windows([1.0, 2.0, 3.0, 5.0], 2) == (1.5, 4.0)
    with pytest.raises(ValueError, match="window"):
        windows([1.0, 2.0, 3.0], 2)
    cfg = {**config_dict(load_config("experiments/cartpole/run.toml")), "episodes": 8}
    runs = (
        ("flat", [20.0, 22.0, 20.0, 22.0]),
        ("moving", [20.0, 22.0, 24.0, 26.0]),
        ("playing", [20.0]),  # 5 of its 8 episodes: still running
        ("stopped", [20.0, 22.0, 20.0]),  # killed after episode 7: no summary.json
        ("starting", None),  # no episode played yet: a header alone
    )
    for name, tail in runs:
        run = tmp_path / name
        run.mkdir()
        (run / "config.json").write_text(json.dumps(cfg))
        lines = ["episode,robust_J_r,robust_violation,robust_J_u"]
        for t, value in enumerate([] if tail is None else [10.0] * 4 + tail, 1):
            lines.append(f"{t},{value},{47.0 - value},{value}")
        (run / "episodes.csv").write_text("\n".join(lines) + "\n")
        if name in ("flat", "moving"):  # the runner writes it after the last episode
            (run / "summary.json").write_text("{}")
    changes, unfinished = judge_runs(tmp_path, 2, 0.05)
    # a run that has not ended is listed, not judged on the episodes it has reached
    assert [c.run for c in changes] == ["flat", "moving"]
    assert unfinished == [
        "playing (5 of 8 episodes)",
        "starting (0 of 8 episodes)",
        "stopped (7 of 8 episodes)",
    ]
    flat, moving = changes
    assert flat.plateaued and (flat.before, flat.last) == (21.0, 21.0)
    assert not moving.plateaued and (moving.before, moving.last) == (21.0, 25.0)
    assert moving.violation_last == 22.0 and moving.utility_last == 25.0


def test_line9_flatness_verdicts_where_solved_by_hand():
    """H = 50, tol 0.02 H = 1: the planned agent at 49.9 with a random agent at 49.2 is
    flat (49.2 >= 48.9) and not beaten; at 45 against a probe agent's 49.2 it is beaten
    (49.2 > 46) and flat; at 49.9 against 47.0 at most neither. At beta = 0 it is below
    the zero agent where it scores 11.2 against 17.3."""
    from experiments.line9_flatness import Probe

    def probe(planned: float, planned_mean: float) -> Probe:
        return Probe("r_s0", 100, 1.0, 50, [planned, 46.8, 49.2], [planned_mean, 17.3, 30.9])

    assert probe(49.9, 11.2).flat(0.02) and not probe(49.9, 11.2).beaten(0.02)
    assert probe(45.0, 0.0).beaten(0.02) and probe(45.0, 0.0).flat(0.02)
    alone = Probe("r_s0", 100, 1.0, 50, [49.9, 46.8, 47.0], [20.0, 17.3, 30.9])
    assert not alone.flat(0.02) and not alone.beaten(0.02)
    assert probe(49.9, 11.2).below_zero_on_mean() and not alone.below_zero_on_mean()


def test_line9_flatness_scores_each_agent_of_a_batch_as_alone(tmp_path):
    """The probe's batched objective on a finished tiny run: each agent of the batch gets
    the value it gets alone (one batched rollout must not mix agents or their etas), at the
    run's beta and on the mean model."""
    from experiments.line9_flatness import probe
    from gp_rhc.config import load_config
    from gp_rhc.hallucination import CommonNoise
    from gp_rhc.runner import run

    out = tmp_path / "run"
    # b = H = 5: the constraint binds, so L^(o) reads J_u as well as J_r
    run(load_config("tests/fixtures/tiny.toml", b=5.0, ledger={"oracle": False}), out)
    result, line9 = probe(out)
    assert len(result.values) == len(result.mean_values) == 8
    assert result.values != result.mean_values  # beta = 1 and the mean model differ
    noise = CommonNoise.draw(line9.algo.task, 8, torch.Generator().manual_seed(5))
    theta = line9.algo.policy.vector()
    agents = torch.stack([theta, torch.zeros_like(theta)])
    for beta, values in ((line9.algo.beta, result.values), (0.0, result.mean_values)):
        for k in range(2):
            alone = line9.values(agents[k : k + 1], beta, noise)[0]
            assert alone == pytest.approx(values[k], abs=1e-9)


def test_wall_times_of_a_folder_copied_without_its_file_times_are_refused(tmp_path):
    """Every file at one time (a plain ``cp -r``): pair 1 would be ready 50 s before the
    run's start, which no run does; and records out of order (pair 2 ready before pair
    1) are refused too."""
    planted_run(tmp_path, (1000, 1000))
    with pytest.raises(ValueError, match="copied without them"):
        ready_seconds(tmp_path, 2)
    planted_run(tmp_path, (1400, 1380))  # pair 2 ready at 340 s, pair 1 at 350
    with pytest.raises(ValueError, match="not a run's"):
        ready_seconds(tmp_path, 2)


def test_model_or_planner_scores_three_agents_of_a_finished_run(tmp_path):
    """A finished tiny run: the probe's three agents get finite robust values on the true
    f, and pi* is the run's own: its robust J_r on fresh noise is within 0.1 of the
    ledger's mean over episodes (3.17; the initial agent's would read 2.82)."""
    import math

    from experiments.model_or_planner import probe
    from gp_rhc.config import load_config
    from gp_rhc.runner import run

    out = tmp_path / "run"
    run(load_config("tests/fixtures/tiny.toml"), out)
    result = probe(out, restarts=2, iters=5)
    for key in ("played", "mean_optimum", "pi_star", "mean_optimum_on_mean"):
        assert all(math.isfinite(x) for x in result[key]), key
    with open(out / "episodes.csv") as f:
        ledger = [float(row["oracle_J_r"]) for row in csv.DictReader(f)]
    assert result["pi_star"][0] == pytest.approx(sum(ledger) / len(ledger), abs=0.1)


def test_dominance_verdicts_where_solved_by_hand():
    """pi* dominates when no played agent feasible on the draw has more robust reward;
    an infeasible agent's larger reward does not count."""
    from experiments.dominance import Scored, verdict

    star = Scored("pi*", 3.0, 3.0, 2.5, True, True)
    better_infeasible = Scored("a", 3.2, 3.2, 1.0, False, False)
    worse = Scored("b", 2.9, 2.9, 2.5, True, False)
    assert verdict([star, better_infeasible, worse]) == (True, pytest.approx(0.1))
    assert verdict([star, Scored("c", 3.1, 3.1, 2.5, True, False)]) == (False, pytest.approx(-0.1))
    assert verdict([star, better_infeasible]) == (True, float("inf"))
    # a pi* that misses b is no comparator: the richer infeasible pi* is passed over, and
    # with no feasible pi* the verdict is unknown, not "dominates"
    richer_infeasible_star = Scored("pi* 2", 3.5, 3.5, 1.0, False, True)
    assert verdict([richer_infeasible_star, star, worse]) == (True, pytest.approx(0.1))
    dominates, margin = verdict([richer_infeasible_star, worse])
    assert dominates is None and math.isnan(margin)


def test_the_dominance_margin_has_a_paired_standard_error_solved_by_hand():
    """pi* minus the best feasible rival, per sequence: [1, 2, 3, 4] - [0, 1, 1, 1] =
    [1, 1, 2, 3], sample std sqrt(11/12), so se = sqrt(11/12) / 2 = 0.4787; the
    infeasible agent's and the weaker feasible agent's samples do not enter."""
    from experiments.dominance import Scored, margin_se

    def agent(name, reward, feasible, is_oracle, samples):
        return Scored(name, reward, reward, 0.0, feasible, is_oracle, torch.tensor(samples))

    scored = [
        agent("pi*", 2.5, True, True, [1.0, 2.0, 3.0, 4.0]),
        agent("a", 0.75, True, False, [0.0, 1.0, 1.0, 1.0]),
        agent("b", 0.5, True, False, [9.0, -9.0, 9.0, -9.0]),
        agent("c", 5.0, False, False, [5.0, 5.0, 5.0, 5.0]),
    ]
    assert margin_se(scored) == pytest.approx(math.sqrt(11 / 12) / 2)
    assert math.isnan(margin_se(scored[:1] + scored[3:]))  # no feasible rival


def test_dominance_scores_every_agent_on_one_draw(tmp_path):
    """A finished tiny run (b = 0.5) whose pi* is planted as a copy of its best feasible
    played agent: both are scored on the same noise and starts, so their values agree
    exactly and the margin is 0 (with a draw per agent they would differ)."""
    from experiments.dominance import collect, rescore, verdict
    from gp_rhc.config import load_config
    from gp_rhc.runner import run

    out = tmp_path / "sweep" / "run"
    run(load_config("tests/fixtures/tiny.toml", b=0.5), out)  # b = 0.5: pi_t is feasible
    task, b, agents = collect(tmp_path / "sweep", top=3)
    assert agents[0][3] and not any(a[3] for a in agents[1:])
    assert len(agents) > 1, "the tiny run played no robustly feasible agent"
    best = agents[1][2]
    record = torch.load(out / "oracle.pt", weights_only=False)
    torch.save({**record, "policy": best.state_dict()}, out / "oracle.pt")
    task, b, agents = collect(tmp_path / "sweep", top=1)
    scored = rescore(task, b, agents, particles=4, iters=10, restarts=2, seed=0)
    assert scored[0].robust_reward == scored[1].robust_reward
    assert scored[0].robust_utility == scored[1].robust_utility
    dominates, margin = verdict(scored)
    if scored[1].feasible:
        assert (dominates, margin) == (True, 0.0)
    else:  # the copy is as infeasible as the agent: no pi* to compare
        assert dominates is None and math.isnan(margin)
    # each agent's samples are its J_r against its own best response on the same draw
    for s in scored:
        assert s.samples.shape == (4,)
        assert float(s.samples.mean()) == pytest.approx(s.robust_reward, abs=1e-9)
    assert torch.equal(scored[0].samples, scored[1].samples)


def log_marginal_likelihood(Z, Y, kernel: dict) -> float:
    """sum_j log N(y_j; 0, k_j(Z, Z) + noise_j I) for an ARD RBF kernel, written out."""
    n = Z.shape[0]
    total = 0.0
    for j in range(Y.shape[1]):
        ls = torch.tensor(kernel["lengthscale"][j], dtype=torch.float64)
        d2 = (((Z[:, None, :] - Z[None, :, :]) / ls) ** 2).sum(-1)
        K = kernel["outputscale"][j] * torch.exp(-0.5 * d2) + kernel["noise"][j] * torch.eye(n)
        y = Y[:, j]
        total += float(
            -0.5 * y @ torch.linalg.solve(K, y)
            - 0.5 * torch.linalg.slogdet(K)[1]
            - 0.5 * n * math.log(2 * math.pi)
        )
    return total


def test_fit_kernel_raises_the_marginal_likelihood_and_prints_a_loadable_model_table(
    tmp_path, monkeypatch
):
    """On a finished tiny run, the fitted kernel's log marginal likelihood (written out
    above, not gpytorch's) beats the run's fixed kernel on the same data, and the printed
    [model] table loads as a config whose GP holds exactly those hyperparameters."""
    from botorch.exceptions.errors import ModelFittingError

    from experiments.fit_kernel import as_toml, fit_kernel
    from gp_rhc.config import config_from_dict, load_config, tomllib
    from gp_rhc.envs import make
    from gp_rhc.models.base import build_model
    from gp_rhc.runner import run

    out = tmp_path / "run"
    cfg = load_config("tests/fixtures/tiny.toml")
    run(cfg, out)
    model = torch.load(out / "checkpoint.pt", weights_only=False)["algorithm"].model
    kernel, n = fit_kernel(out)
    assert n == model.n == 15
    fixed = {"lengthscale": [[0.5] * 3], "outputscale": [1.0], "noise": [1e-4]}
    Z, Y = model.Z, model.Y
    assert log_marginal_likelihood(Z, Y, kernel) > log_marginal_likelihood(Z, Y, fixed) + 1.0
    table = tomllib.loads(as_toml(kernel, out, n, 1.0))["model"]
    loaded = build_model(
        make("rkhs", horizon=5), config_from_dict(cfg.to_dict() | {"model": table}).model, 0
    )
    for key in ("lengthscale", "outputscale", "noise"):
        got, want = torch.tensor(loaded.diagnostics()[key]), torch.tensor(kernel[key])
        assert torch.allclose(got, want, rtol=1e-3), key  # printed to 4 significant digits
    short, m = fit_kernel(out, transitions=10)
    assert m == 10 and short != kernel
    with pytest.raises(ValueError, match="--transitions 16: .* holds 15"):
        fit_kernel(out, transitions=16)

    def fail(self, Z, Y):
        raise ModelFittingError("All attempts to fit the model have failed.")

    with monkeypatch.context() as m:  # a failed fit names the data and the way out
        m.setattr("gp_rhc.models.exact.ExactGPModel.set_data", fail)
        with pytest.raises(ValueError, match="fit failed on its first 15 transitions"):
            fit_kernel(out)


def test_fit_kernel_fits_the_angle_kernel_it_is_asked_for_and_prints_it(tmp_path):
    """``--kernel rbf_angles --angles 0`` on the tiny run (whose task has no angles): the
    fit's log marginal likelihood, written out above on explicitly embedded inputs (cos
    z0, sin z0, z1, z2) with the embedding's four lengthscales, beats the start's, and the
    printed table loads into a GP with that kernel, those angles and hyperparameters."""
    from experiments.fit_kernel import as_toml, fit_kernel
    from gp_rhc.config import config_from_dict, load_config, tomllib
    from gp_rhc.envs import make
    from gp_rhc.models.base import build_model
    from gp_rhc.runner import run

    out = tmp_path / "run"
    cfg = load_config("tests/fixtures/tiny.toml")
    run(cfg, out)
    model = torch.load(out / "checkpoint.pt", weights_only=False)["algorithm"].model
    kernel, n = fit_kernel(out, kernel="rbf_angles", angles=[0])
    assert kernel["kernel"] == "rbf_angles" and kernel["angles"] == [0]
    assert torch.tensor(kernel["lengthscale"]).shape == (1, 4)
    Z, Y = model.Z, model.Y
    E = torch.stack([torch.cos(Z[:, 0]), torch.sin(Z[:, 0]), Z[:, 1], Z[:, 2]], -1)
    start = {"lengthscale": [[0.5] * 4], "outputscale": [1.0], "noise": [1e-4]}
    assert log_marginal_likelihood(E, Y, kernel) > log_marginal_likelihood(E, Y, start) + 1.0
    table = tomllib.loads(as_toml(kernel, out, n, 1.0))["model"]
    assert table["kernel"] == "rbf_angles" and table["angles"] == [0]
    loaded = build_model(
        make("rkhs", horizon=5), config_from_dict(cfg.to_dict() | {"model": table}).model, 0
    )
    assert loaded.kernel.base_kernel.angles == (0,)
    got, want = loaded.diagnostics()["lengthscale"], kernel["lengthscale"]
    assert torch.allclose(torch.tensor(got), torch.tensor(want), rtol=1e-3)
    with pytest.raises(ValueError, match="--kernel/--angles: .*model.angles"):
        fit_kernel(out, kernel="rbf", angles=[0])


def test_kernel_check_scores_the_run_kernel_twice_alike_and_a_useless_kernel_at_the_prior(
    tmp_path,
):
    """On a finished tiny run (the RKHS world, whose true kernel the run uses): given its
    own kernel, both rows agree exactly; given a lengthscale of 1e-6, the mean is the
    prior's 0 off the data, so the error is |f - s| itself, sigma the prior's 1, and the
    true kernel's error is smaller."""
    from experiments.kernel_check import check
    from gp_rhc.config import load_config
    from gp_rhc.runner import run

    out = tmp_path / "run"
    cfg = load_config("tests/fixtures/tiny.toml")
    run(cfg, out)
    own = {"lengthscale": 0.5, "outputscale": 1.0, "noise": 1e-4}
    same = check(out, own, episodes=8)
    assert same["run kernel"] == same["given kernel"]
    assert all(math.isfinite(x) for x in (*same["true"], *same["run kernel"]["on_mean"]))
    useless = check(out, own | {"lengthscale": 1e-6}, episodes=8)
    prior, true_kernel = useless["given kernel"], useless["run kernel"]
    assert prior["mean_abs_error"][0] > 2 * true_kernel["mean_abs_error"][0]
    # sigma = 1 (the prior's) at every query, so the ratio's max is the largest |f - s|,
    # at least the mean error
    assert prior["max_error_over_sigma"] >= prior["mean_abs_error"][0]
    assert prior["on_mean"] != true_kernel["on_mean"]


def test_one_step_errors_are_against_the_noiseless_f():
    """A model whose mean is f(z) - s exactly has error 0 on a noisy world (the noise
    std is 0.01: against the observed s' the mean error would be about 0.008)."""
    from experiments.kernel_check import one_step_errors
    from gp_rhc.envs import make
    from gp_rhc.policies import agent_policy

    task = make("rkhs", horizon=5)

    class Exact:
        def predict(self, z):
            s, a, abar = z[:, :1], z[:, 1:2], z[:, 2:]
            return task.f(s, a, abar) - s, torch.ones_like(s)

    got = one_step_errors(task, Exact(), agent_policy(task), 16, torch.Generator().manual_seed(0))
    assert got["mean_abs_error"] == [0.0] and got["max_error_over_sigma"] == 0.0


@pytest.mark.parametrize(
    "sweep, variant, kernel",
    [
        ("fitted_kernel_sweep", "fitted_kernel", "pilot_kernel"),
        ("fitted_calibrated_sweep", "fitted_calibrated", "pilot_kernel"),
        ("angle_kernel_sweep", "angle_kernel", "pilot_angle_kernel"),
        ("dominant_oracle_sweep", "dominant_oracle", "pilot_angle_kernel"),
    ],
)
def test_the_fitted_kernel_sweeps_use_the_committed_pilot_kernel(sweep, variant, kernel):
    """Each fitted-kernel sweep's [model] is its pilot kernel file's, number for number
    (the file kernel_check.py, calibrate_beta.py and the docs cite), the run.toml's exact
    GP with fixed hyperparameters aside."""
    from gp_rhc.config import read_toml

    pilot = read_toml(f"experiments/cartpole/{kernel}.toml")["model"]
    model = read_toml(f"experiments/cartpole/{sweep}.toml")["variants"][variant]["model"]
    assert pilot.pop("kind") == "exact" and pilot.pop("hyper") == "fixed"
    assert model == {
        key: value for key, value in pilot.items() if key != "kernel" or value != "rbf"
    }


@pytest.mark.parametrize(
    "task, sweeps, dominant",
    [
        ("cartpole", ["angle_kernel_sweep"], "dominant_oracle_sweep"),
        ("pendulum", ["strong_oracle_primal_dual_sweep"], "dominant_oracle_sweep"),
        (
            "pendulum",
            ["strong_oracle_sweep", "strong_oracle_primal_dual_sweep"],
            "best_agent_oracle_sweep",
        ),
    ],
)
def test_each_dominant_oracle_sweep_differs_from_its_sweeps_in_the_ledger_only(
    task, sweeps, dominant
):
    """Its learners read what the sweeps it reruns read (every cell's config but the
    ledger and the label is equal, cell by cell: same algorithm and seed), so they play
    the same agents; its pi* is given."""
    from gp_rhc.sweep import load_sweep

    def configs(names):
        cells = [
            cell.config()
            for name in names
            for cell in load_sweep(f"experiments/{task}/{name}.toml")[0]
        ]
        return {(cfg.algorithm, cfg.seed): cfg for cfg in cells}

    old, new = configs(sweeps), configs([dominant])
    assert len(new) in (5, 15) and old.keys() == new.keys()
    for key, cfg_b in new.items():
        assert cfg_b.ledger.oracle_policy is not None
        a, b = old[key].to_dict(), cfg_b.to_dict()
        assert a.pop("ledger") != b.pop("ledger")
        assert a.pop("label") != b.pop("label")
        assert a == b, key


def test_sigma03_probe_differs_from_the_observation_config_in_the_es_perturbation_only():
    """The docs compare observation_sigma03.toml's runs with observation_fresh_floor.toml's
    as "nothing else changed": the two configs are equal but for planner.options.sigma,
    0.3 there and the planner's default 0.1 here."""
    import inspect

    from gp_rhc.config import load_config
    from gp_rhc.planners.evolution import EvolutionPlanner

    folder = "experiments/pendulum_paper_code"
    base = load_config(f"{folder}/observation_fresh_floor.toml").to_dict()
    probe = load_config(f"{folder}/observation_sigma03.toml").to_dict()
    assert probe["planner"]["options"].pop("sigma") == 0.3
    default = inspect.signature(EvolutionPlanner).parameters["sigma"].default
    assert base["planner"]["options"].get("sigma", default) == 0.1
    assert probe == base


def test_calibrate_beta_scores_each_episode_held_out_against_the_noiseless_f(tmp_path):
    """On a finished tiny run (3 episodes of 5 steps), the ratios after the first episode
    are those of a GP written out by hand (RBF, zero mean, dense solve) on the episodes
    before, against f(z) - s; beta is the ceil(target m)-th smallest row maximum."""
    from experiments.calibrate_beta import calibrated_beta, held_out_ratios
    from gp_rhc.config import load_config
    from gp_rhc.runner import run

    out = tmp_path / "run"
    run(load_config("tests/fixtures/tiny.toml"), out)
    algo = torch.load(out / "checkpoint.pt", weights_only=False)["algorithm"]
    kernel = {"lengthscale": 0.7, "outputscale": 2.0, "noise": 1e-3}  # not the run's
    ratios, H = held_out_ratios(out, kernel, start=5)
    assert H == 5 and ratios.shape == (10, 1)
    Z, Y = algo.model.Z, algo.model.Y

    def rbf(A, B):
        return 2.0 * torch.exp(-0.5 * (((A[:, None] - B[None]) / 0.7) ** 2).sum(-1))

    want = []
    for lo in (5, 10):
        X, y, z = Z[:lo], Y[:lo, 0], Z[lo : lo + 5]
        K = rbf(X, X) + 1e-3 * torch.eye(lo)
        mu = rbf(z, X) @ torch.linalg.solve(K, y)
        var = 2.0 - (rbf(z, X) * torch.linalg.solve(K, rbf(X, z)).T).sum(-1)
        f = algo.task.true_difference(z)[:, 0]
        want.append((f - mu).abs() / var.sqrt())
    assert torch.allclose(ratios[:, 0], torch.cat(want), rtol=1e-6, atol=1e-9)
    with pytest.raises(ValueError, match="--start 7: must be a multiple of the episode length 5"):
        held_out_ratios(out, kernel, start=7)
    with pytest.raises(ValueError, match="--start 15"):
        held_out_ratios(out, kernel, start=15)
    rows = torch.tensor([[0.5, 2.0], [1.0, 1.0], [3.0, 0.1], [0.2, 0.2]])  # maxima 2, 1, 3, 0.2
    assert [calibrated_beta(rows, t) for t in (0.25, 0.5, 0.75, 1.0)] == [0.2, 1.0, 2.0, 3.0]


def test_dominance_polish_prints_a_pi_star_that_a_run_takes_as_given(tmp_path, capsys):
    """A finished tiny run (b = 0.5) whose pi* is planted as a poor agent (all gains 3):
    ``--polish`` starts from the best of the check's agents, and the ``[ledger]`` table it
    prints loads as a config whose run takes exactly that vector as pi*, without solving.
    On a fresh draw (other noise and starts) that pi* beats the planted one."""
    from experiments.dominance import main
    from gp_rhc.config import load_config, tomllib
    from gp_rhc.envs import make
    from gp_rhc.hallucination import CommonNoise
    from gp_rhc.oracles import score_candidates
    from gp_rhc.policies import adversary_policy, agent_policy
    from gp_rhc.runner import run

    out = tmp_path / "sweep" / "run"
    cfg = load_config("tests/fixtures/tiny.toml", b=0.5)
    run(cfg, out)
    task = make(cfg.task, **cfg.task_options)
    poor = agent_policy(task)
    poor.set_vector(torch.full_like(poor.vector(), 3.0))
    record = torch.load(out / "oracle.pt", weights_only=False)
    torch.save({**record, "policy": poor.state_dict()}, out / "oracle.pt")
    flags = "--polish 2 --particles 8 --br-iters 10 --br-restarts 2 --candidates 4 --top 3"
    main([str(tmp_path / "sweep"), *flags.split()])
    printed = capsys.readouterr().out
    assert "pi* polished from 'best of the dominance check: run episode" in printed
    table = printed[printed.index("[ledger]") :].split("\n\n")[0]
    vector = tomllib.loads(table)["ledger"]["oracle_policy"]
    given = load_config(
        "tests/fixtures/tiny.toml", b=0.5, episodes=1, ledger={"oracle_policy": vector}
    )
    run(given, tmp_path / "given")
    star = agent_policy(task)
    star.load_state_dict(torch.load(tmp_path / "given" / "oracle.pt", weights_only=False)["policy"])
    assert star.vector().tolist() == vector
    noise = CommonNoise.draw(task, 32, torch.Generator().manual_seed(123))
    value = [
        float(
            score_candidates(
                task, [p], adversary_policy(task), 0.5, noise, None, 4, torch.Generator()
            ).robust_reward.value
        )
        for p in (poor, star)
    ]
    assert value[1] > value[0] + 0.1, value


def test_dominance_makes_the_first_pi_star_from_runs_without_one(tmp_path, capsys):
    """Runs with ``ledger.oracle = false`` (the paper-code setting's) have no pi*: the
    check refuses to run without ``--polish`` (naming the flag), and with it prints a
    pi* made from their played agents, which scores them all."""
    from experiments.dominance import main
    from gp_rhc.config import load_config
    from gp_rhc.runner import run

    cfg = load_config("tests/fixtures/tiny.toml", b=0.5, ledger={"oracle": False})
    run(cfg, tmp_path / "sweep" / "run")
    assert not (tmp_path / "sweep" / "run" / "oracle.pt").exists()
    flags = "--particles 8 --br-iters 10 --br-restarts 2 --candidates 4 --top 3"
    with pytest.raises(SystemExit):
        main([str(tmp_path / "sweep"), *flags.split()])
    assert "pass --polish ROUNDS" in capsys.readouterr().err
    main([str(tmp_path / "sweep"), "--polish", "1", *flags.split()])
    printed = capsys.readouterr().out
    assert "pi* polished from 'best of the dominance check: run episode" in printed
    assert "oracle_policy = [" in printed and "| pi* (the polish) |" in printed
    assert printed.count("| run episode ") == 3


def test_dominance_refuses_runs_with_no_pi_star_and_no_feasible_agent(tmp_path, capsys):
    """Runs without an oracle at b = H = 5, which no played agent meets: nothing to check
    or polish from, so a usage error that names b and the way out, not an IndexError."""
    from experiments.dominance import main
    from gp_rhc.config import load_config
    from gp_rhc.runner import run

    cfg = load_config("tests/fixtures/tiny.toml", b=5.0, episodes=2, ledger={"oracle": False})
    run(cfg, tmp_path / "sweep" / "run")
    with pytest.raises(SystemExit) as exit_:
        main([str(tmp_path / "sweep"), "--polish", "1", "--particles", "8"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "no played agent recorded robustly feasible at b = 5.0" in err and "--oracle" in err


def test_dominance_says_unknown_where_no_pi_star_meets_b(tmp_path, capsys):
    """A tiny run at b = H = 5 (u = 1 in every step), which no agent meets: its pi* is
    the least infeasible candidate. The check does not call that pi* dominant (no
    feasible rival would give margin inf), and a polish of it warns before printing its
    config line."""
    from experiments.dominance import main
    from gp_rhc.config import load_config
    from gp_rhc.runner import run

    out = tmp_path / "sweep" / "run"
    run(load_config("tests/fixtures/tiny.toml", b=5.0, episodes=2), out)
    assert not torch.load(out / "oracle.pt", weights_only=False)["feasible"]
    flags = "--particles 8 --br-iters 10 --br-restarts 2 --candidates 4 --top 3"
    main([str(tmp_path / "sweep"), *flags.split()])
    printed = capsys.readouterr().out
    assert "pi* dominates: unknown (no pi* is robustly feasible on this draw" in printed
    assert "pi* dominates: yes" not in printed
    main([str(tmp_path / "sweep"), "--polish", "1", *flags.split()])
    printed = capsys.readouterr().out
    warning = printed.index("warning: this pi* is not robustly feasible 2 standard errors")
    assert warning < printed.index("oracle_policy = [")
    assert "pi* dominates: unknown" in printed


def test_dominance_polish_keeps_its_start_where_the_answer_loses_on_a_held_out_draw(
    tmp_path, capsys, monkeypatch
):
    """A polish whose answer is a poor agent (all gains 3, planted in place of
    polish_pi_star's) loses to its start on the held-out draw: the printed pi* is the start
    (the best of the check's agents, here the run's own pi*; no ", polished"), and it
    dominates."""
    import dataclasses

    import experiments.dominance as dominance
    from gp_rhc.config import load_config, tomllib
    from gp_rhc.envs import make
    from gp_rhc.policies import agent_policy
    from gp_rhc.runner import run

    cfg = load_config("tests/fixtures/tiny.toml", b=0.5)
    run(cfg, tmp_path / "sweep" / "run")
    poor = agent_policy(make(cfg.task, **cfg.task_options))
    poor.set_vector(torch.full_like(poor.vector(), 3.0))
    starts = []

    def planted(task, start, *args, **kwargs):
        starts.append(start.policy.vector().tolist())
        return dataclasses.replace(start, policy=poor, source=start.source + ", polished")

    monkeypatch.setattr(dominance, "polish_pi_star", planted)
    flags = "--polish 2 --particles 8 --br-iters 10 --br-restarts 2 --top 3"
    dominance.main([str(tmp_path / "sweep"), *flags.split()])
    printed = capsys.readouterr().out
    table = printed[printed.index("[ledger]") :].split("\n\n")[0]
    assert tomllib.loads(table)["ledger"]["oracle_policy"] == starts[0]
    assert "pi* polished from 'best of the dominance check: " in printed
    assert "polished':" not in printed
    assert "pi* dominates: yes" in printed


def test_the_paper_code_scripts_refuse_a_checkpoint_of_another_config(tmp_path):
    """over_starts.py and replan.py read a run's checkpoint through ``load_ended_run``: a
    finished tiny run's checkpoint is read, and once the folder's config.json says another
    seed (a folder mixed from two runs) both refuse it, naming the checkpoint."""
    import json
    import subprocess
    import sys

    from experiments.pendulum_paper_code.over_starts import final_algorithm
    from gp_rhc.config import load_config
    from gp_rhc.integrity import IntegrityError
    from gp_rhc.runner import run

    out = tmp_path / "run"
    assert final_algorithm(out) is None  # no checkpoint yet
    run(load_config("tests/fixtures/tiny.toml"), out)
    assert final_algorithm(out).task is not None
    saved = json.loads((out / "config.json").read_text())
    saved["seed"] += 1
    (out / "config.json").write_text(json.dumps(saved))
    with pytest.raises(IntegrityError, match="checkpoint"):
        final_algorithm(out)
    script = "experiments/pendulum_paper_code/replan.py"
    done = subprocess.run([sys.executable, script, str(out)], capture_output=True, text=True)
    assert done.returncode != 0 and "IntegrityError" in done.stderr
    assert "checkpoint" in done.stderr


def test_replan_fresh_agent_is_a_runs_first_agent_and_plan(tmp_path):
    """``replan.py --fresh-agent`` on a finished tiny run: the agent becomes the one a
    run of that seed starts from (``make_algorithm``'s first draw), not the checkpoint's,
    and the planner's next plan is a first plan."""
    from experiments.pendulum_paper_code.replan import fresh_agent
    from gp_rhc.algorithms.rhc_ucrl import make_algorithm
    from gp_rhc.config import load_config
    from gp_rhc.runner import load_ended_run, run

    run(load_config("tests/fixtures/tiny.toml"), tmp_path / "run")
    algo, cfg = load_ended_run(tmp_path / "run")
    played = algo.policy.vector().clone()
    assert algo.planner.plans > 0
    fresh_agent(algo, cfg, 7)
    first = make_algorithm(algo.task, cfg, cfg.b, torch.Generator().manual_seed(7)).policy
    assert torch.equal(algo.policy.vector(), first.vector())
    assert not torch.equal(algo.policy.vector(), played)
    assert algo.planner.plans == 0


def test_line9_values_are_each_plans_in_order(tmp_path):
    """A tiny run with a warm-up makes 1 + 3 plans: the warm-up's (pair 1, read from
    episode 1's record file) and one after each episode (the ledger's rows, read here
    from episodes.csv by csv); without a warm-up pair 1 is not planned and is left out."""
    import json

    from experiments.pendulum_paper_code.over_starts import line9_values
    from gp_rhc.config import load_config
    from gp_rhc.runner import run

    for warmup in (1, 0):
        out = tmp_path / f"w{warmup}"
        run(load_config("tests/fixtures/tiny.toml", warmup_episodes=warmup), out)
        with (out / "episodes.csv").open() as fh:
            after = [float(row["line9_L"]) for row in csv.DictReader(fh)]
        record = json.loads((out / "played" / "episode_0001.json").read_text())
        first = [record["diagnostics"]["line9_L"]] if warmup else []
        assert len(after) == 3 and line9_values(out) == first + after


def test_float_order_changes_the_gradient_path_and_nothing_else():
    """The two plans of ``float_order.py`` differ only by gradient play's path: the same
    path twice gives the same trace to the bit (every draw seeded as in a run), the one-
    pass path declares its split at every evaluation and the other path at none, the
    original ``objectives_of`` is back afterwards, and a config without a warm-up is
    refused by name."""
    from experiments.float_order import first_plan, relative_differences
    from gp_rhc import solvers
    from gp_rhc.config import load_config

    original = solvers.objectives_of
    cfg = load_config("tests/fixtures/tiny.toml", warmup_episodes=1)
    one, plan_one = first_plan(cfg, one_pass=True)
    again, plan_again = first_plan(cfg, one_pass=True)
    other, _ = first_plan(cfg, one_pass=False)
    assert solvers.objectives_of is original
    assert len(one.values) == len(other.values) > 0
    assert one.values == again.values and torch.equal(
        plan_one.adversary.vector(), plan_again.adversary.vector()
    )
    assert all(one.one_pass) and not any(other.one_pass)
    assert max(relative_differences(one, other)) <= 1e-12  # both paths are exact
    with pytest.raises(ValueError, match="warmup_episodes"):
        first_plan(load_config("tests/fixtures/tiny.toml", warmup_episodes=0), True)


def test_planner_one_pass_false_plans_on_the_per_objective_path():
    """``planner.one_pass = false`` makes a run plan exactly as ``float_order.py``'s
    per-objective path: no evaluation declares the one-pass split, and the trace and the
    planned adversary are those of that path to the bit; at its default the key stays out
    of the run's config dict (and so of its hash)."""
    from experiments.float_order import first_plan
    from gp_rhc.config import load_config

    default = load_config("tests/fixtures/tiny.toml", warmup_episodes=1)
    off = load_config("tests/fixtures/tiny.toml", warmup_episodes=1, planner={"one_pass": False})
    reference, plan_reference = first_plan(default, one_pass=False)
    trace, plan = first_plan(off, one_pass=True)  # the trace records; the config chooses
    assert len(trace.values) > 0 and not any(trace.one_pass)
    assert trace.values == reference.values
    assert torch.equal(plan.adversary.vector(), plan_reference.adversary.vector())
    assert "one_pass" not in default.to_dict()["planner"]
    assert off.to_dict()["planner"]["one_pass"] is False


def test_float_order_reads_differences_where_solved_by_hand():
    from experiments.float_order import Trace, first_above, relative_differences, solve_rows

    a = Trace(values=[(1.0, 2.0), (10.0, 0.0), (3.0, 4.0)])
    b = Trace(values=[(1.0, 2.0), (8.0, 0.0), (3.0, 5.0)])
    # |10 - 8| / 8 = 0.25; J_u = 0 on both: no difference; |4 - 5| / 5 = 0.2
    assert relative_differences(a, b) == [0.0, 0.25, pytest.approx(0.2)]
    assert first_above([0.0, 0.25, 0.2], 0.1) == 1 and first_above([0.0, 0.2], 0.3) is None
    assert first_above([0.1, 0.2], 0.1) == 1  # above, not at
    assert solve_rows(Trace(solve=[0, 0, 1], values=a.values), [0.0, 0.25, 0.2]) == [
        (0, 2, 0.0, 0.25, 0.25),
        (1, 1, 0.2, 0.2, 0.2),
    ]


def test_model_credit_scores_a_model_that_is_f_as_f():
    """``model_credit.py``'s mean-model transition, on a stand-in model whose mean is the
    true difference f(s, a, abar) - s, scores an agent exactly as the true f does; on one
    whose mean is 0 (the state never moves) it does not."""
    from experiments.pendulum_paper_code.model_credit import mean_step_of, scored, true_step_of
    from gp_rhc.algorithms.rhc_ucrl import initial_agent
    from gp_rhc.config import load_config
    from gp_rhc.envs import make

    cfg = load_config("experiments/pendulum_paper_code/observation_fresh_floor.toml")
    task = make("pendulum_observation", horizon=30, smooth_cost=True)

    class Stand:
        input_dim, output_dim = 7, 4

        def __init__(self, exact: bool):
            self.exact = exact

        def predict(self, z):
            s, a, abar = z[..., :4], z[..., 4:5], z[..., 5:]
            mu = task.f(s, a, abar) - s if self.exact else torch.zeros_like(s)
            return mu, torch.zeros_like(s)

    theta = initial_agent(task, cfg, torch.Generator().manual_seed(3)).vector() * 30
    on_f = scored(task, cfg, theta, true_step_of(task), 16)
    assert scored(task, cfg, theta, mean_step_of(task, Stand(True)), 16) == pytest.approx(on_f)
    assert scored(task, cfg, theta, mean_step_of(task, Stand(False)), 16) != pytest.approx(on_f)


def test_model_credit_searches_from_a_runs_first_agent():
    """``es_from_scratch`` starts where a run of that seed starts (``make_algorithm``'s
    first draw): with no rounds it returns that agent, whatever the model."""
    from experiments.pendulum_paper_code.model_credit import es_from_scratch, true_step_of
    from gp_rhc.algorithms.rhc_ucrl import make_algorithm
    from gp_rhc.config import load_config
    from gp_rhc.envs import make

    cfg = load_config("experiments/pendulum_paper_code/observation_fresh_floor.toml")
    task = make(cfg.task, **cfg.task_options)
    algo = make_algorithm(task, cfg, cfg.b, torch.Generator().manual_seed(5))
    algo.planner.first_rounds = algo.planner.rounds = 0
    theta = es_from_scratch(algo, cfg, true_step_of(algo.task), 5)
    assert torch.equal(theta, algo.policy.vector().to(theta.dtype))
    other = es_from_scratch(algo, cfg, true_step_of(algo.task), 6)
    assert not torch.equal(theta, other)


def test_held_out_nlpd_is_the_gaussian_log_density():
    """``held_out_kernel.nlpd`` is minus the mean of torch's Normal log density."""
    from experiments.held_out_kernel import nlpd

    g = torch.Generator().manual_seed(0)
    mean, y = torch.randn(20, 3, generator=g), torch.randn(20, 3, generator=g)
    variance = torch.rand(20, 3, generator=g) + 0.1
    reference = -torch.distributions.Normal(mean, variance.sqrt()).log_prob(y).mean()
    assert nlpd(mean, variance, y) == pytest.approx(float(reference), rel=1e-12)


def test_held_out_scores_prefer_the_lengthscale_of_a_smooth_function():
    """On a planted smooth function (sin(z_0 / 2) on [-3, 3]^2) a lengthscale of 2 scores
    a lower held-out NLPD and RMSE than one of 0.05, which cannot reach between points;
    the GP is conditioned on the other rows only."""
    from experiments.held_out_kernel import held_out_scores
    from gp_rhc.models.exact import ExactGPModel

    g = torch.Generator().manual_seed(1)
    Z = 6 * torch.rand(200, 2, generator=g, dtype=torch.float64) - 3
    Y = torch.sin(Z[:, :1] / 2)
    test = torch.zeros(200, dtype=torch.bool)
    test[150:] = True
    rows = held_out_scores(
        lambda l, o: ExactGPModel(2, 1, "rbf", l, o, 1e-4), Z, Y, test, [(0.05, 1.0), (2.0, 1.0)]
    )
    short, long = rows
    assert long["nlpd"] < short["nlpd"] and long["rmse"][0] < 0.01 < short["rmse"][0]


def test_model_credit_kernel_file_reconditions_the_runs_data(tmp_path):
    """``--kernel``'s table replaces only the keys it names: on a finished tiny run the
    GP of a table with lengthscale 2 holds the run's data, predicts as a GP of that
    lengthscale built here on them, and keeps the run's own outputscale and noise."""
    from experiments.pendulum_paper_code.model_credit import data_model
    from gp_rhc.config import load_config
    from gp_rhc.models.exact import ExactGPModel
    from gp_rhc.runner import load_ended_run, run

    run(load_config("tests/fixtures/tiny.toml"), tmp_path / "run")
    algo, cfg = load_ended_run(tmp_path / "run")
    assert data_model(algo, cfg, None) is algo.model
    model = data_model(algo, cfg, {"lengthscale": 2.0})
    m = cfg.model
    reference = ExactGPModel(algo.task.input_dim, algo.task.state_dim, m.kernel, 2.0, 1.0, 1e-4)
    reference.set_data(algo.model.Z, algo.model.Y)
    z = algo.model.Z[:5] + 0.1
    assert torch.equal(model.Z, algo.model.Z)
    assert torch.allclose(model.predict(z)[0], reference.predict(z)[0], rtol=1e-10, atol=1e-12)
    assert not torch.allclose(model.predict(z)[0], algo.model.predict(z)[0], atol=1e-6)


def test_violations_at_another_threshold_where_solved_by_hand():
    """(b - robust J_u)_+ per episode and the running sum of (b - J_u)_+, at b = 175."""
    from experiments.pendulum_paper_code.at_threshold import violations_at

    rows = [
        {"J_u": "170", "robust_J_u": "172"},
        {"J_u": "180", "robust_J_u": "176"},
        {"J_u": "160", "robust_J_u": "150"},
    ]
    robust, V = violations_at(rows, 175.0)
    assert robust.tolist() == [3.0, 0.0, 25.0]
    assert V.tolist() == [5.0, 5.0, 20.0]


def test_an_unconstrained_run_scored_at_another_b_is_its_run_at_that_b(tmp_path):
    """RH-UCRL run at b = 2 and at b = 4 plays the same episodes; the first run scored at
    b = 4 has the second run's own ledger violations. A constrained run at another b is
    refused, and at its own b it reads its ledger's columns."""
    from experiments.pendulum_paper_code.at_threshold import scored
    from gp_rhc.config import load_config
    from gp_rhc.plotting import load_runs
    from gp_rhc.runner import run

    unconstrained = {"algorithm": "rh_ucrl", "ledger": {"oracle": False}}
    for b in (2.0, 4.0):
        run(load_config("tests/fixtures/tiny.toml", b=b, **unconstrained), tmp_path / f"rh{b:g}")
    run(load_config("tests/fixtures/tiny.toml", ledger={"oracle": False}), tmp_path / "rhc")
    low, high = load_runs(tmp_path / "rh2"), load_runs(tmp_path / "rh4")
    assert low[0].col("J_u").tolist() == high[0].col("J_u").tolist()
    robust, V = scored(low[0], 4.0)
    assert robust.tolist() == pytest.approx(high[0].col("robust_violation").tolist(), abs=1e-12)
    assert V.tolist() == pytest.approx(high[0].col("V_T").tolist(), abs=1e-12)
    assert V[-1] > 0  # b = 4 of H = 5 is violated: the comparison is not of zeros
    (rhc,) = load_runs(tmp_path / "rhc")
    with pytest.raises(ValueError, match="rhc_ucrl plans with b"):
        scored(rhc, 4.0)
    robust, V = scored(rhc, 2.0)
    assert robust.tolist() == pytest.approx(rhc.col("robust_violation").tolist(), abs=1e-12)
    assert V.tolist() == pytest.approx(rhc.col("V_T").tolist(), abs=1e-12)


def test_the_ledger_check_replays_the_ledger_and_finds_what_a_weak_best_response_missed(
    tmp_path, capsys
):
    """A run whose ledger best response is weak (no descent, one start and the box's
    corners, no grid): the check's replay gives the recorded robust values exactly (the
    ledger's noise and starts drawn again), and its stronger best response on that noise
    goes below them, to a brute-force minimum over a 41 x 41 grid of the adversary's two
    parameters (an upper bound on the true minimum; descent may go a little below it)."""
    import copy
    import itertools

    from experiments.ledger_check import check_episode, ledger_draw, load_record, main
    from gp_rhc.config import LedgerConfig, load_config
    from gp_rhc.envs import make
    from gp_rhc.hallucination import true_J
    from gp_rhc.runner import run

    weak = {"br_iters": 0, "br_restarts": 1, "grid_points": 0}
    cfg = load_config("tests/fixtures/tiny.toml", b=0.5, episodes=1, ledger=weak)
    out = tmp_path / "run"
    run(cfg, out)
    row = next(csv.DictReader((out / "episodes.csv").open()))
    task = make(cfg.task, **cfg.task_options)
    strong = LedgerConfig(eval_particles=4, br_iters=100, br_restarts=6, grid_points=0)
    check = check_episode(task, cfg, out, row, strong)
    for name in ("J_r", "J_u", "star_J_r", "star_J_u"):
        assert check[f"replay_{name}"] == check[f"recorded_{name}"]
    record = load_record(out, cfg, 1)
    noise, _ = ledger_draw(task, cfg, record)
    adversary = copy.deepcopy(record.adversary)
    grid_min = [math.inf, math.inf]
    with torch.no_grad():
        for v in itertools.product(torch.linspace(-6, 6, 41).tolist(), repeat=2):
            adversary.set_vector(torch.tensor(v, dtype=torch.float64))
            values = [float(e.value) for e in true_J(task, record.policy, adversary, noise)]
            grid_min = [min(m, x) for m, x in zip(grid_min, values, strict=True)]
    for name, reference in zip(("J_r", "J_u"), grid_min, strict=True):
        assert check[f"recorded_{name}"] - reference > 1e-3  # the weak ledger was wrong
        assert -1e-3 < check[f"tighter_{name}"] - reference <= 1e-9
    main([str(out), "--br-iters", "100", "--br-restarts", "6"])
    assert "Replay against the recorded values: largest difference 0." in capsys.readouterr().out


def test_the_ledger_check_reads_a_run_without_an_oracle(tmp_path, capsys):
    """A run with ``ledger.oracle = false`` has no comparator: pi_t is still checked
    (the replay equals the record) and the comparator's values and regret are unknown
    (NaN), not an error."""
    from experiments.ledger_check import check_episode, main
    from gp_rhc.config import LedgerConfig, load_config
    from gp_rhc.envs import make
    from gp_rhc.runner import run

    ledger = {"oracle": False, "br_iters": 0, "br_restarts": 1, "grid_points": 0}
    cfg = load_config("tests/fixtures/tiny.toml", b=0.5, episodes=1, ledger=ledger)
    out = tmp_path / "run"
    run(cfg, out)
    row = next(csv.DictReader((out / "episodes.csv").open()))
    assert row["comparator"] == ""
    task = make(cfg.task, **cfg.task_options)
    strong = LedgerConfig(eval_particles=4, br_iters=10, br_restarts=2, grid_points=0)
    check = check_episode(task, cfg, out, row, strong)
    for name in ("J_r", "J_u"):
        assert check[f"replay_{name}"] == check[f"recorded_{name}"]
        assert check[f"tighter_{name}"] <= check[f"recorded_{name}"]
    for kind in ("recorded", "replay", "tighter"):
        assert math.isnan(check[f"{kind}_star_J_r"]) and math.isnan(check[f"{kind}_star_J_u"])
    main([str(out), "--br-iters", "10", "--br-restarts", "2"])
    assert "| nan / nan | nan / nan | nan / nan |" in capsys.readouterr().out


def test_max_utility_climbs_j_u_where_reward_and_utility_disagree(tmp_path, capsys):
    """The 5-step RKHS world with its hazard on the goal: the agent of largest robust J_r
    has robust J_u 0.80 on the grid, the agent of largest J_u 2.16. The J_u-first search
    from the initial agent (J_u 0.98) must reach the exact grid's max_pi min_pibar J_u on
    the held-out draw (a search that climbed J_r would end near 0.8), and the polish at
    b = 1.5 must raise robust J_r with J_u kept above b."""
    from experiments.max_utility import main
    from gp_rhc.envs import make
    from gp_rhc.hallucination import CommonNoise
    from gp_rhc.oracles import grid_solution, parameter_grid
    from gp_rhc.policies import adversary_policy, agent_policy

    config = tmp_path / "conflict.toml"
    tiny = Path("tests/fixtures/tiny.toml").resolve()
    config.write_text(f'base = "{tiny}"\n\n[task_options]\nhorizon = 5\nhazard = 0.5\n')
    flags = "--rounds 8 --candidates 4 --particles 8 --br-iters 20 --br-restarts 2"
    out = main([str(config), *flags.split(), "--b", "1.5", "--polish", "4", "--ledger-draws", "3"])
    task = make("rkhs", horizon=5, hazard=0.5)
    policy, adversary = agent_policy(task), adversary_policy(task)
    held_out = CommonNoise.draw(task, 8, torch.Generator().manual_seed(2))  # --seed 0 + 2
    values = torch.linspace(-4.0, 4.0, 17, dtype=torch.float64)
    grid = grid_solution(
        task,
        policy,
        adversary,
        parameter_grid(policy, values),
        parameter_grid(adversary, values),
        held_out,
    )
    best_u = float(grid.robust_utility.max())
    assert abs(best_u - 2.158) < 0.01  # the world is the one the docstring describes
    start_u, answer_u = float(out["start"][1].value), float(out["answer"][1].value)
    assert start_u < 1.1 and abs(answer_u - best_u) < 0.05
    lo, hi = out["window"]
    assert lo == start_u + 2 * float(out["start"][1].se)
    assert hi == answer_u - 2 * float(out["answer"][1].se)
    _, (r, u) = out["pi_star"]
    assert float(u.value) >= 1.5 and float(r.value) > float(out["answer"][0].value) + 0.05
    spread = out["ledger_spread"]  # [3 draws, start and answer] on 4 sequences each
    assert spread.shape == (3, 2) and len(set(spread[:, 0].tolist())) == 3
    assert (spread[:, 1] > spread[:, 0]).all()  # far apart beside the draws' spread
    printed = capsys.readouterr().out
    assert f"b in ({lo:.2f}, {hi:.2f}] binds for the start" in printed
    assert "robust J_u on 3 draws of the ledger's protocol (4 sequences" in printed
    assert "oracle_policy = [" in printed and "warning" not in printed


def test_max_utility_says_no_b_binds_where_the_answer_earns_more_reward_too(capsys):
    """The tiny world's hazard lies away from its goal: the J_u-first answer raises robust
    J_r too (2.79 to 3.15 on the held-out draw), so it is the better reward agent as
    well, and a window of thresholds is no binding constraint."""
    from experiments.max_utility import main

    flags = "--rounds 8 --candidates 4 --particles 8 --br-iters 20 --br-restarts 2"
    out = main(["tests/fixtures/tiny.toml", *flags.split()])
    assert float(out["answer"][0].value) > float(out["start"][0].value) + 0.2
    printed = capsys.readouterr().out
    assert "no b binds for the agents known: the answer's robust J_r" in printed
    assert "binds for the start" not in printed


def test_max_utility_refuses_a_threshold_outside_zero_to_h(capsys):
    from experiments.max_utility import main

    with pytest.raises(SystemExit) as exit_:
        main(["tests/fixtures/tiny.toml", "--b", "6"])
    assert exit_.value.code == 2
    assert "--b 6.0: a threshold on J_u lies in [0, H = 5]" in capsys.readouterr().err


@pytest.mark.parametrize(
    "experiment, config",
    [
        ("pendulum", "experiments/pendulum/run.toml"),
        ("pendulum_paper_code", "experiments/pendulum_paper_code/run.toml"),
        ("pendulum_swingup200", "experiments/pendulum/swingup200.toml"),
        ("pendulum_swingup200_random_start", "experiments/pendulum/swingup200_random_start.toml"),
    ],
)
def test_feasibility_checks_the_task_and_threshold_its_experiment_runs(experiment, config):
    """feasibility.py's task for an experiment is the config's task with the process
    noise off: the same threshold, horizon and start distribution, and the same f, r and
    u to the bit on random (s, a, abar); a verdict on another b or start would be silent."""
    from experiments.feasibility import EXPERIMENTS
    from gp_rhc.config import load_config
    from gp_rhc.envs import make

    options, _ = EXPERIMENTS[experiment]
    cfg = load_config(config)
    ours, theirs = make("pendulum", **options), make(cfg.task, **cfg.task_options)
    assert ours.b == cfg.b and ours.horizon == theirs.horizon and ours.noise_std == 0.0
    for key in ("s0", "init_low", "init_high"):
        assert torch.equal(getattr(ours, key), getattr(theirs, key)), key
    g = torch.Generator().manual_seed(0)
    s = (torch.rand(256, 2, generator=g, dtype=torch.float64) - 0.5) * torch.tensor([12.0, 16.0])
    a = (torch.rand(256, 1, generator=g, dtype=torch.float64) - 0.5) * 4
    abar = torch.rand(256, 2, generator=g, dtype=torch.float64) * 2 - 1
    for fn in ("f", "r", "u"):
        assert torch.equal(getattr(ours, fn)(s, a, abar), getattr(theirs, fn)(s, a, abar)), fn


def test_feasibility_on_one_grid_prints_its_rows_and_a_verdict(capsys):
    """With one grid the J_r rows (all grids but the finest) are none: the J_u rows and
    the verdict at that grid are still printed."""
    from experiments.feasibility import main

    main("pendulum_swingup200", quick=False, levels=3, grids=[16])
    out = capsys.readouterr().out
    assert "| game, J_u | as the ledger scores | 16 x 16 |" in out
    lines = out.splitlines()
    assert "J_r" not in out and "b = 140 is" in lines[-3]
    assert all("one grid, so its change under refinement is not measured" in x for x in lines[-2:])


def test_a_verdict_within_the_last_refinements_change_is_at_the_edge():
    """Hand-solved: 140.24 - 140 = 0.24 is within the last change 140.24 - 139.79 = 0.45,
    so one more refinement could move the value past b; 173.90 - 140 = 33.9 is not
    within 0.05; a margin equal to the change counts as at the edge."""
    from experiments.feasibility import edge_note

    assert edge_note(140.0, "game value", [132.41, 139.79, 140.24]).endswith(
        "+0.24; the last refinement moved it by +0.45 (at the edge: refine the grid)"
    )
    assert edge_note(140.0, "upper bound", [173.85, 173.90]).endswith("(clear)")
    assert "at the edge" in edge_note(10.0, "game value", [10.0, 11.0])  # margin = change
    assert "at the edge" in edge_note(10.0, "game value", [12.0, 9.0])  # below b, falling
