"""Theorem 1 and its lemmas' constants, explicitly and in log space (log10).

beta^H C^H overflows float64 for modest H (C >= 1 + L_f >= 2 on every task), so every
bound is computed as a log10 and only exponentiated by the caller where it fits. The
symbols follow the paper: L_{r,lam,u} = L_r + lam L_u; C = (1 + L_f + 2 L_sigma)
sqrt(1 + L_pi^2 + L_pibar^2) (thm:1); ``sigma_sum`` is sum_h E ||sigma_{t-1}(z_{h,t})||_2
along episode t; Gamma_T is the paper's sum of squared stds (gp_rhc.information).
"""

from __future__ import annotations

import math

import torch

from gp_rhc.jacobian import max_jacobian_norm

LOG10 = math.log(10.0)


def L_rlu(L_r: float, L_u: float, lam: float) -> float:
    """L_{r,lam,u} = L_r + lam L_u (lem:opt_pes_rew_util); with lam = T^kappa it grows in T."""
    return L_r + lam * L_u


def lam_schedule(T: int, kappa: float) -> float:
    """lam = T^kappa with kappa in (0, 1/2) (thm:1)."""
    if not 0.0 < kappa < 0.5:
        raise ValueError(f"`kappa` must be in (0, 1/2), got {kappa}")
    return float(T) ** kappa


def C_constant(L_f: float, L_sigma: float, L_pi: float, L_pibar: float) -> float:
    """C = (1 + L_f + 2 L_sigma) sqrt(1 + L_pi^2 + L_pibar^2) as Theorem 1 states it.

    (lem:state_bind's recursion has 2 beta_{t-1} L_sigma where the theorem has 2 L_sigma;
    see theory/README.md.)
    """
    return (1.0 + L_f + 2.0 * L_sigma) * math.sqrt(1.0 + L_pi**2 + L_pibar**2)


def log10_power_term(beta: float, C: float, H: int) -> float:
    """log10(max(beta, 1)^H C^H), without forming the power.

    The lemma chain (lem:state_bind summed over h in lem:robust_viol_bound and
    lem:opt_pes_rew_util) bounds sum_{h <= H} (beta C)^{h-1} by H (beta C)^H, which
    needs beta C >= 1 at every step; with beta < 1 (the RKHS beta of a small norm bound)
    the product can fall below 1 and beta^H C^H would understate the sum. The bounds
    therefore use max(beta, 1) (theory/README.md, "Choices in the bounds").
    """
    return H * (math.log10(max(beta, 1.0)) + math.log10(C))


def log10_regret_episode(L: float, beta: float, C: float, H: int, sigma_sum: float) -> float:
    """log10 of the per-episode regret bound 4 L beta^H C^H H sum_h E||sigma|| (eq:65)."""
    return math.log10(4.0 * L * H * sigma_sum) + log10_power_term(beta, C, H)


def log10_alpha(
    c: float, R_max: float, lam: float, L_u: float, H: int, beta: float, C: float, sigma_sum: float
) -> float:
    """log10 alpha, alpha = c R_max / (lam 2 L_u H beta^H C^H sum_h E||sigma||)
    (lem:robust_viol_bound). It carries 1 / sum E||sigma||, so (1 + alpha) sum E||sigma||
    keeps a c R_max / lam term however small sigma gets."""
    return (
        math.log10(c * R_max)
        - math.log10(lam * 2.0 * L_u * H * sigma_sum)
        - log10_power_term(beta, C, H)
    )


def log10_violation_episode(
    L_u: float, beta: float, C: float, H: int, sigma_sum: float, c: float, R_max: float, lam: float
) -> float:
    """log10 of the per-episode violation bound 2 L_u H beta^H C^H (1 + alpha) sum E||sigma||
    = 2 L_u H beta^H C^H sum E||sigma|| + c R_max / lam (lem:robust_viol_bound, eq:47)."""
    a = math.log10(2.0 * L_u * H * sigma_sum) + log10_power_term(beta, C, H)
    return _log10_add(a, math.log10(c * R_max / lam))


def log10_regret_bound(L: float, beta_T: float, C: float, H: int, T: int, Gamma_T: float) -> float:
    """log10 of R_T <= 4 L beta_T^H C^H H^{3/2} sqrt(T Gamma_T) (thm:1, explicit).

    From the per-episode bound and Cauchy-Schwarz, sum_t sum_h E||sigma|| <= sqrt(T H
    Gamma_T) (eqn:67-eqn:70).
    """
    return (
        math.log10(4.0 * L)
        + 1.5 * math.log10(H)
        + 0.5 * math.log10(T * Gamma_T)
        + log10_power_term(beta_T, C, H)
    )


def log10_violation_bound(
    L_u: float,
    beta_T: float,
    C: float,
    H: int,
    T: int,
    Gamma_T: float,
    c: float,
    R_max: float,
    lam: float,
) -> float:
    """log10 of V_T <= 2 L_u beta_T^H C^H H^{3/2} sqrt(T Gamma_T) + T c R_max / lam.

    The explicit form of thm:1's violation bound: the alpha term of every episode adds
    c R_max / lam, so V_T keeps a T c R_max / lam part, sub-linear only because lam grows
    (lam = T^kappa gives T^{1 - kappa}).
    """
    return _log10_add(
        log10_violation_sqrt_term(L_u, beta_T, C, H, T, Gamma_T),
        log10_violation_lam_term(T, c, R_max, lam),
    )


def log10_violation_sqrt_term(
    L_u: float, beta_T: float, C: float, H: int, T: int, Gamma_T: float
) -> float:
    """log10 of the first term of the V_T bound, 2 L_u beta_T^H C^H H^{3/2} sqrt(T Gamma_T)."""
    return (
        math.log10(2.0 * L_u)
        + 1.5 * math.log10(H)
        + 0.5 * math.log10(T * Gamma_T)
        + log10_power_term(beta_T, C, H)
    )


def log10_violation_lam_term(T: int, c: float, R_max: float, lam: float) -> float:
    """log10 of the second term of the V_T bound, T c R_max / lam (linear in T at fixed lam)."""
    return math.log10(T * c * R_max / lam)


def _log10_add(a: float, b: float) -> float:
    """log10(10^a + 10^b) without overflow."""
    hi, lo = max(a, b), min(a, b)
    return hi + math.log1p(10.0 ** (lo - hi)) / LOG10


def estimate_L_sigma(model, z: torch.Tensor) -> float:
    """Estimate of L_sigma: the largest spectral norm of the Jacobian of the std vector
    sigma_{t-1}(z) [p] w.r.t. z over the points ``z`` [n, d] (pass a dense sample of the
    operating box plus the visited inputs). An estimate, not a bound: a steeper point
    between the samples is missed."""
    return max_jacobian_norm(lambda x: model.predict(x)[1], z)
