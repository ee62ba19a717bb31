"""beta_t schedules. Width convention: |f_j(z) - mu_{t-1,j}(z)| <= beta_t sigma_{t-1,j}(z).

beta multiplies the latent std sigma (Chowdhury-Gopalan 2017 / Curi et al. 2020); a
Srinivas-style beta is the square of ours. Every schedule returns beta_t = max_j beta_{t,j}
for the model as it stands after episode t-1 (Assumption assume2).
"""

from __future__ import annotations

import math

import torch

from gp_rhc.validation import require_float, require_int

SCHEDULES = ("rkhs", "igp_ucb", "constant", "recalibrated")


def rkhs_beta(
    B: torch.Tensor, R: torch.Tensor, lam: torch.Tensor, info_gain: torch.Tensor, delta: float
) -> torch.Tensor:
    """Data-dependent RKHS bound per output (Abbasi-Yadkori 2013; Chowdhury-Gopalan 2017, Thm 1).

    beta_{t,j} = B_j + (R_j / sqrt(lam_j)) sqrt(2 I_{t,j} + 2 ln(p / delta)), with
    ||f_j||_k <= B_j, R_j-sub-Gaussian noise, the GP's noise variance lam_j as regulariser
    and I_{t,j} = 1/2 log det(I + K_t / lam_j) the realized information gain. The union
    bound over the p outputs gives ln(p / delta). Holds uniformly in t and z, needs no T.
    """
    p = info_gain.shape[-1]
    return B + R / lam.sqrt() * torch.sqrt(2 * info_gain + 2 * math.log(p / delta))


def igp_ucb_beta(
    B: torch.Tensor, R: torch.Tensor, gamma: torch.Tensor, delta: float
) -> torch.Tensor:
    """IGP-UCB (Chowdhury-Gopalan 2017, Thm 2): B + R sqrt(2 (gamma_{t-1} + 1 + ln(p / delta))).

    Valid for a posterior computed with regulariser lam = 1 + 2/T (see
    [`igp_ucb_regulariser`][gp_rhc.confidence.igp_ucb_regulariser]); ``gamma`` is the information
    gain of the data so far
    under that regulariser, a plug-in for (and lower than) the maximum gamma_{t-1}. The
    union bound over the p outputs replaces ln(1/delta) by ln(p/delta).
    """
    p = gamma.shape[-1]
    return B + R * torch.sqrt(2 * (gamma + 1 + math.log(p / delta)))


def igp_ucb_regulariser(T: int) -> float:
    """The posterior regulariser lam = 1 + eta, eta = 2/T, that IGP-UCB's bound requires."""
    return 1.0 + 2.0 / require_int("T", T)


class BetaSchedule:
    """beta_t as a function of the model; ``per_output`` gives beta_{t,j}."""

    name = "schedule"

    def per_output(self, model) -> torch.Tensor:  # pragma: no cover - abstract
        """beta_{t,j} for each output j of ``model``, shape [p]."""
        raise NotImplementedError

    def __call__(self, model) -> float:
        return float(self.per_output(model).max())


class RKHSBeta(BetaSchedule):
    """[`rkhs_beta`][gp_rhc.confidence.rkhs_beta] with the model's noise variance and realized
    information gain."""

    name = "rkhs"

    def __init__(self, B, R, delta: float = 0.05) -> None:
        self.B = _positive("B", B)
        self.R = _positive("R", R)
        self.delta = require_float("delta", delta, low=0.0, high=1.0, low_open=True)

    def per_output(self, model) -> torch.Tensor:
        return rkhs_beta(self.B, self.R, model.noise, _known_gain(model), self.delta)


class IGPUCBBeta(BetaSchedule):
    """[`igp_ucb_beta`][gp_rhc.confidence.igp_ucb_beta]; refuses a model whose noise variance is
    not 1 + 2/T."""

    name = "igp_ucb"

    def __init__(self, B, R, T: int, delta: float = 0.05) -> None:
        self.B = _positive("B", B)
        self.R = _positive("R", R)
        self.T = require_int("T", T)
        self.delta = require_float("delta", delta, low=0.0, high=1.0, low_open=True)

    def per_output(self, model) -> torch.Tensor:
        lam = igp_ucb_regulariser(self.T)
        if not torch.allclose(model.noise, torch.full_like(model.noise, lam), rtol=1e-9):
            raise ValueError(
                f"IGP-UCB needs the model's noise variance (regulariser) to be 1 + 2/T = {lam:g} "
                f"for T = {self.T}, got {model.noise.tolist()}; build the model with noise={lam}"
            )
        return igp_ucb_beta(self.B, self.R, _known_gain(model), self.delta)


class ConstantBeta(BetaSchedule):
    """A fixed beta, what practice uses (0.1 to 3); it carries no guarantee."""

    name = "constant"

    def __init__(self, value: float) -> None:
        self.value = require_float("value", value, low=0.0, low_open=True)

    def per_output(self, model) -> torch.Tensor:
        return torch.full((model.output_dim,), self.value, dtype=torch.float64)


class RecalibratedBeta(BetaSchedule):
    """The smallest beta reaching ``target`` joint coverage on held-out transitions.

    Call `fit` with held-out inputs and their true state
    differences; until then
    ``value`` (default 1) is used. See [`recalibrate_beta`][gp_rhc.calibration.recalibrate_beta].
    """

    name = "recalibrated"

    def __init__(self, target: float = 0.95, value: float = 1.0) -> None:
        self.target = require_float("target", target, low=0.0, high=1.0, low_open=True)
        self.value = require_float("value", value, low=0.0, low_open=True)

    def fit(self, model, Z: torch.Tensor, F: torch.Tensor) -> float:
        """Recalibrate on held-out transitions (inputs Z [n, d], targets F [n, p]) not yet
        in ``model``; returns the new beta."""
        from gp_rhc.calibration import recalibrate_beta

        with torch.no_grad():
            mu, sigma = model.predict(Z)
        self.value = recalibrate_beta(F, mu, sigma, self.target)
        return self.value

    def per_output(self, model) -> torch.Tensor:
        return torch.full((model.output_dim,), self.value, dtype=torch.float64)


class ScaledBeta(BetaSchedule):
    """``scale`` times another schedule's beta: a deliberately miscalibrated confidence
    set (``scale < 1``: a negative control whose coverage should fail), or an inflated one.
    """

    def __init__(self, schedule: BetaSchedule, scale: float) -> None:
        self.schedule = schedule
        self.scale = require_float("scale", scale, low=0.0, low_open=True)
        self.name = f"{schedule.name} x {scale:g}"

    def per_output(self, model) -> torch.Tensor:
        return self.scale * self.schedule.per_output(model)


def make_schedule(name: str, **kw) -> BetaSchedule:
    """Build a schedule by name: rkhs(B, R, delta), igp_ucb(B, R, T, delta), constant(value),
    recalibrated(target, value)."""
    classes = {
        "rkhs": RKHSBeta,
        "igp_ucb": IGPUCBBeta,
        "constant": ConstantBeta,
        "recalibrated": RecalibratedBeta,
    }
    if name not in classes:
        raise ValueError(f"unknown beta schedule {name!r}; expected one of {SCHEDULES}")
    try:
        return classes[name](**kw)
    except TypeError as err:
        raise TypeError(f"beta schedule {name!r}: {err}") from None


def _known_gain(model) -> torch.Tensor:
    gain = model.information_gain
    if not torch.isfinite(gain).all():
        raise ValueError(
            f"this beta schedule needs the realized information gain, which is unknown for "
            f"{type(model).__name__}; use an exact GP, or a constant or recalibrated beta"
        )
    return gain


def _positive(name: str, value) -> torch.Tensor:
    t = torch.as_tensor(value, dtype=torch.float64)
    if not (torch.isfinite(t).all() and (t >= 0).all()):
        raise ValueError(f"`{name}` must be finite and >= 0, got {value!r}")
    return t
