"""Information gain: realized I_T, the paper's Gamma_T, the variance-sum bound, gamma_T rates.

Conventions: lam is the GP noise variance (the regulariser), kappa = sup_z k(z, z).
"""

from __future__ import annotations

import math

import torch


def information_gain_direct(K: torch.Tensor, lam: torch.Tensor | float) -> torch.Tensor:
    """I = 1/2 log det(I + K / lam) computed directly from the kernel matrix [..., n, n].

    The reference for the Cholesky-based ``ExactGPModel.information_gain`` (Srinivas et
    al. 2010, Lemma 5.3: I = sum_i 1/2 log(1 + sigma_{i-1}^2(x_i) / lam)).
    """
    lam = torch.as_tensor(lam, dtype=K.dtype)
    eye = torch.eye(K.shape[-1], dtype=K.dtype)
    return 0.5 * torch.logdet(eye + K / lam.reshape(*lam.shape, 1, 1))


def sigma_norm_sq(std: torch.Tensor) -> torch.Tensor:
    """||sigma_{t-1}(z)||_2^2 over the outputs, [...]: one summand of the paper's Gamma_T."""
    return std.pow(2).sum(-1)


def gamma_paper_increment(std_along_episode: torch.Tensor) -> torch.Tensor:
    """The paper's per-episode summand of Gamma_T (thm:1, eqn:70).

    ``std_along_episode`` is sigma_{t-1}(s_{h,t}, a_{h,t}, abar_{h,t}) [H, p] along the
    executed trajectory of episode t (the model frozen during the episode);
    Gamma_T = sum_t sum_h ||sigma_{t-1}(z_{h,t})||_2^2 accumulates these.
    """
    return sigma_norm_sq(std_along_episode).sum()


def variance_sum_bound(
    info_gain: torch.Tensor, kappa: torch.Tensor | float, lam: torch.Tensor | float, H: int = 1
) -> torch.Tensor:
    """Upper bound on sum of sigma_{t-1}^2 over T episodes of H points, per output.

    sum_t sum_h sigma_{t-1}^2(z_{h,t}) <= (2 H kappa / log(1 + H kappa / lam)) * I_{TH},
    with the model updated once per episode (frozen for its H steps); H = 1 is the
    sequential form (Srinivas et al. 2010, Lemma 5.4, with x <= C log(1 + x) on [0, C]).
    ``info_gain`` is the realized I_{TH} of all T*H points.
    """
    kappa = torch.as_tensor(kappa, dtype=torch.float64)
    lam = torch.as_tensor(lam, dtype=torch.float64)
    return 2 * H * kappa / torch.log1p(H * kappa / lam) * info_gain


def greedy_information_gain(
    model_factory, candidates: torch.Tensor, T: int
) -> tuple[float, float, torch.Tensor]:
    """Greedy max-variance estimate of gamma_T on a candidate set, as an interval.

    Picks T candidates one at a time, each the one of largest posterior variance given
    those already picked (summed over outputs), and returns [I_greedy, I_greedy / (1 -
    1/e)] for the largest information gain of any T candidates (Nemhauser et al. 1978:
    the information gain is monotone submodular; Srinivas et al. 2010, sec. 5), plus the
    picked indices. ``model_factory()`` returns a fresh, empty model with fixed
    hyperparameters; the targets are irrelevant to variances, so zeros are used.
    """
    model = model_factory()
    p = model.output_dim
    picked: list[int] = []
    with torch.no_grad():
        for _ in range(T):
            _, std = model.predict(candidates)
            score = std.pow(2).sum(-1)
            if picked:
                score[picked] = -math.inf
            i = int(score.argmax())
            picked.append(i)
            model.add_data(candidates[i : i + 1], torch.zeros(1, p, dtype=torch.float64))
    gain = float(model.information_gain.sum())
    return gain, gain / (1 - 1 / math.e), torch.tensor(picked)


def gamma_rate(
    kernel: str, T: torch.Tensor | float, d: int, nu: float | None = None
) -> torch.Tensor:
    """Asymptotic order of gamma_T (constants dropped), for overlays.

    linear: d log T; SE: (log T)^{d+1}; Matern-nu: T^{d/(2nu+d)} (log T)^{2nu/(2nu+d)}
    (Srinivas et al. 2010; Vakili et al. 2021). ``rbf_angles`` is the SE kernel on the
    embedded inputs (each angle as cos, sin), so ``d`` is the embedding's dimension, d + k
    for k angles: the inputs lie on a compact subset of R^(d + k), where the SE rate
    bounds gamma_T (theory/README.md choice 68).
    """
    T = torch.as_tensor(T, dtype=torch.float64)
    logT = torch.log(T.clamp_min(math.e))
    if kernel == "linear":
        return d * logT
    if kernel in ("rbf", "rbf_angles"):
        return logT ** (d + 1)
    if kernel.startswith("matern"):
        nu = {"matern12": 0.5, "matern32": 1.5, "matern52": 2.5}.get(kernel, nu)
        if nu is None:
            raise ValueError(f"unknown Matern kernel {kernel!r}: pass `nu`")
        return T ** (d / (2 * nu + d)) * logT ** (2 * nu / (2 * nu + d))
    raise ValueError(f"`kernel` must be linear, rbf, rbf_angles or matern*, got {kernel!r}")
