"""A Monte Carlo study's results from its columns: the survival rate with its Wilson interval,
the outcomes' percentiles, each drawn parameter's rank correlation with survival and tilt, and
the worst robots."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from upright.errors import ParameterError

if TYPE_CHECKING:
    from upright.robust.monte_carlo import Study

__all__ = ["Z95", "ran", "summarize", "wilson"]

Z95 = 1.959963984540054
"""The normal distribution's 97.5% quantile: a 95% interval is ± Z95 σ."""


def ran(status: Any) -> Any:
    """Which rows have an outcome: not a drawn robot refused ("invalid: …"), not a run that
    raised ("error: …")."""
    text = np.asarray(status).astype(str)
    return ~np.char.startswith(text, "invalid") & ~np.char.startswith(text, "error")


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95% by default): ``successes`` of
    ``n`` trials (0 ≤ successes ≤ n; n = 0 gives the whole [0, 1])."""
    for name, value in (("successes", successes), ("n", n)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
            raise ParameterError(name, value, "an integer >= 0")
    if successes > n:
        raise ParameterError("successes", successes, f"at most n = {n}")
    if not (isinstance(z, int | float) and math.isfinite(z) and z > 0):
        raise ParameterError("z", z, "a number of standard deviations > 0")
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    if successes in (0, n):  # the interval's closed end, exactly
        bound = z * z / (n + z * z)
        return (0.0, bound) if successes == 0 else (1.0 - bound, 1.0)
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(columns: dict[str, Any], study: Study) -> dict[str, Any]:
    """The study's results from its columns (arrays, one entry a sample)."""
    from scipy.stats import spearmanr

    status = np.asarray(columns["status"]).astype(str)
    errors = np.char.startswith(status, "error")
    valid = ran(status)
    survived = np.asarray(columns["survived"], dtype=bool) & valid
    n, k = int(valid.sum()), int(survived.sum())
    low, high = wilson(k, n)
    out: dict[str, Any] = {
        "samples": int(status.size), "valid": n, "survived": k,
        "survival": k / n if n else math.nan, "survival_ci95": [low, high],
        "invalid": int((~valid & ~errors).sum()),
        "first_invalid": (str(status[~valid & ~errors][0]) if (~valid & ~errors).any()
                          else None),
        "errors": [int(i) for i in np.asarray(columns["index"])[errors]],
        "first_error": str(status[errors][0]) if errors.any() else None,
        "statuses": {s: int((status == s).sum()) for s in sorted(set(status[valid]))},
    }
    for name in ("peak_tilt_deg", "drift_m", "effort_rms", "effort_peak"):
        values = np.asarray(columns[name], dtype=np.float64)[valid]
        out[name] = None if values.size == 0 else {
            "mean": float(np.mean(values)), "p5": float(np.percentile(values, 5)),
            "p50": float(np.percentile(values, 50)), "p95": float(np.percentile(values, 95)),
            "max": float(np.max(values))}
    ranks = []
    tilt = np.asarray(columns["peak_tilt_deg"], dtype=np.float64)[valid]
    for p in study.parameters:
        drawn = np.asarray(columns[p.key], dtype=np.float64)[valid]
        row: dict[str, Any] = {"parameter": p.key}
        for name, target in (("survival", survived[valid].astype(float)),
                             ("peak_tilt", tilt)):
            constant = drawn.size < 3 or np.ptp(drawn) == 0 or np.ptp(target) == 0
            row[f"rho_{name}"] = (None if constant
                                  else float(spearmanr(drawn, target).statistic))
        ranks.append(row)
    out["sensitivity"] = sorted(
        ranks, key=lambda r: -max(abs(r["rho_survival"] or 0.0), abs(r["rho_peak_tilt"] or 0.0)))
    order = np.lexsort((-np.nan_to_num(np.asarray(columns["peak_tilt_deg"], dtype=float),
                                       nan=-1.0), survived))
    worst = [int(np.asarray(columns["index"])[i]) for i in order if valid[i]]
    out["worst"] = worst[:study.settings.worst]
    return out

