"""What every identification returns: a parameter's value with its 95% interval, or the reason
the log cannot give it; and the covariance of a least-squares fit, from which the intervals
come (the delta method carries them to derived quantities)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from upright._checks import FloatArray

__all__ = ["Estimate", "covariance", "derived", "unseen"]

Z95 = 1.959963984540054
"""The normal distribution's 97.5% quantile: a 95% interval is ± Z95 σ."""


@dataclass(frozen=True)
class Estimate:
    """One identified parameter: ``value`` (SI, ``unit``) and its 95% interval ``ci``; or
    ``value`` None and ``why`` saying what the log lacks. ``config`` names the config key it
    sets (``table.key``), if any."""

    name: str
    value: float | None
    ci: tuple[float, float] | None
    unit: str
    why: str = ""
    config: str = ""

    @classmethod
    def normal(cls, name: str, value: float, sigma: float, unit: str, *, config: str = "",
               positive: bool = False) -> Estimate:
        """value ± Z95 σ; ``positive``: a quantity that cannot be ≤ 0 is not identified when
        its interval reaches 0 (the log cannot tell it from nothing)."""
        if not (math.isfinite(value) and math.isfinite(sigma)):
            return cls(name, None, None, unit, "the fit did not determine it", config)
        lo, hi = value - Z95 * sigma, value + Z95 * sigma
        if positive and hi <= 0.0:  # all of it below 0: no bound to give, only the sign
            return cls(name, None, None, unit, f"the fit gives {value:.3g} {unit}, ± "
                       f"{Z95 * sigma:.2g}: below 0, which it cannot be (the log cannot give "
                       "it)", config)
        if positive and lo <= 0.0:
            return cls(name, None, (max(lo, 0.0), hi), unit,
                       f"its 95% interval reaches 0 (at most {hi:.3g} {unit})", config)
        return cls(name, value, (lo, hi), unit, "", config)

    @property
    def identified(self) -> bool:
        """Whether the log gives a number."""
        return self.value is not None

    def covers(self, truth: float) -> bool:
        """Whether the 95% interval holds ``truth``."""
        return self.ci is not None and self.ci[0] <= truth <= self.ci[1]

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly."""
        return {"value": self.value, "ci": None if self.ci is None else list(self.ci),
                "unit": self.unit, "why": self.why or None, "config": self.config or None}


def covariance(jacobian: FloatArray, residuals: FloatArray, lags: int = 0, *,
               priors: int = 0) -> FloatArray:
    """The parameters' covariance of a least-squares fit. ``lags`` = 0: white residuals,
    s² (JᵀJ)⁻¹ with s² = |r|² / (n − p). ``lags`` > 0: Newey and West's (1987) estimate, robust
    to residuals correlated over up to that many samples (what a model's small error leaves):
    (JᵀJ)⁻¹ S (JᵀJ)⁻¹ with S = Σ_l w_l Σ_t g_t g_{t−l}ᵀ, g_t = J_t r_t, Bartlett weights
    w_l = 1 − |l| / (lags + 1). Directions the data cannot see are left out (the
    pseudo-inverse): a combination it determines keeps its variance, :func:`unseen` says which
    parameters are not determined one by one.

    The last ``priors`` rows are priors (residuals (θ − θ₀) / σ₀), not data: their part of S
    is their expected one, JₚᵀJₚ, not their residuals' (a fit that lands near its prior has
    a residual near 0 there, which counted as data said the prior was known exactly: the
    balance fit's gyro scale then left the centre of mass's interval, which it moves 3×)."""
    n, p = jacobian.shape
    _, singular, Vt = np.linalg.svd(jacobian, full_matrices=False)
    tiny = singular < 1e-10 * singular[0]
    inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, singular) ** 2)
    bread = (Vt.T * inv) @ Vt
    if lags <= 0:
        cov = bread * float(residuals @ residuals) / max(n - p, 1)
    else:
        data = n - priors
        g = jacobian[:data] * residuals[:data, None]
        S = g.T @ g
        for lag in range(1, min(lags, data - 1) + 1):
            G = g[lag:].T @ g[:-lag]
            S += (1.0 - lag / (lags + 1.0)) * (G + G.T)
        S = S * data / max(data - p, 1)
        if priors:
            S += jacobian[data:].T @ jacobian[data:]
        cov = bread @ S @ bread
    return np.asarray(cov)


def jackknife(jacobian: FloatArray, residuals: FloatArray, groups: FloatArray
              ) -> FloatArray | None:
    """Each parameter's jackknife standard deviation over the residuals' ``groups`` (one label
    a residual; negative: never left out, e.g. a prior's row): each group left out in turn,
    one Gauss–Newton step from the whole fit. What a model leaves out varies along a log, and
    shows here where the covariance, from the residuals' size alone, does not. None with
    fewer than 3 groups.

    The spread of n pieces is known to n − 1 degrees of freedom: the σ returned is scaled by
    t₀.₉₇₅(n − 1) / z₀.₉₇₅, so that ± :data:`Z95` σ is the jackknife's Student-t interval
    (7 one-second pieces of a swing: 1.25× the normal one; 15 of a balancing log: 1.09×). With
    the normal quantile the swing's I held the truth on 42 of 50 random robots, the balance's
    I on 43 (``benchmarks/study_identify.py``)."""
    from scipy.special import stdtrit

    pieces = np.unique(groups[groups >= 0])
    if pieces.size < 3:
        return None
    steps = np.array([np.linalg.lstsq(jacobian[groups != g], residuals[groups != g],
                                      rcond=None)[0] for g in pieces])
    n = pieces.size
    spread = np.sqrt((n - 1) / n * np.sum((steps - steps.mean(axis=0)) ** 2, axis=0))
    return np.asarray(spread * float(stdtrit(n - 1, 0.975)) / Z95)


def unseen(jacobian: FloatArray, tolerance: float = 1e-8) -> FloatArray:
    """Which parameters the fit cannot determine on their own: those with a part in a
    direction whose singular value is below ``tolerance`` × the largest (columns scaled to
    unit norm first, so units do not matter)."""
    norms = np.linalg.norm(jacobian, axis=0)
    scaled = jacobian / np.where(norms > 0, norms, 1.0)
    _, singular, Vt = np.linalg.svd(scaled, full_matrices=False)
    weak = singular < tolerance * singular[0]
    hidden = np.any(np.abs(Vt[weak]) > 1e-3, axis=0) if np.any(weak) else np.zeros(
        jacobian.shape[1], dtype=bool)
    return np.asarray(hidden | (norms == 0))


def derived(gradient: FloatArray, cov: FloatArray) -> float:
    """σ of a function of the parameters with the given gradient (the delta method)."""
    var = float(gradient @ cov @ gradient)
    return math.sqrt(var) if var >= 0 else math.nan
