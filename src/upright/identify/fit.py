"""What every identification returns: a parameter's value with its 95% interval, or the reason
the log cannot give it; and the covariance of a least-squares fit, from which the intervals
come (the delta method carries them to derived quantities)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from upright._checks import FloatArray

__all__ = ["Estimate", "covariance", "derived"]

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


def covariance(jacobian: FloatArray, residuals: FloatArray) -> FloatArray:
    """The parameters' covariance s² (JᵀJ)⁻¹ of a least-squares fit with white residuals,
    s² = |r|² / (n − p). Parameters the data cannot tell apart get an infinite variance."""
    n, p = jacobian.shape
    s2 = float(residuals @ residuals) / max(n - p, 1)
    _, singular, Vt = np.linalg.svd(jacobian, full_matrices=False)
    tiny = singular < 1e-10 * singular[0]
    inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, singular) ** 2)
    cov = (Vt.T * inv) @ Vt * s2
    if np.any(tiny):
        for j in range(p):
            if np.any(np.abs(Vt[tiny, j]) > 1e-6):
                cov[j, j] = math.inf
    return np.asarray(cov)


def derived(gradient: FloatArray, cov: FloatArray) -> float:
    """σ of a function of the parameters with the given gradient (the delta method)."""
    var = float(gradient @ cov @ gradient)
    return math.sqrt(var) if var >= 0 else math.nan
