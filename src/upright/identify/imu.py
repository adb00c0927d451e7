r"""The IMU at rest: each axis's white noise, bias random walk, bias instability and bias from
a stationary log, by its Allan deviation (IEEE Std 952; allantools' overlapping ADEV).

For a channel sampled at f_s while the robot stands still, the overlapping Allan variance at
cluster time τ = n / f_s of the white noise and the bias random walk that upright's sensors
model (:class:`~upright.sense.sensors.Axis`) is

    σ²(τ) = N² / τ + K² τ / 3

— N the white noise's coefficient (angle or velocity random walk, unit·√s: σ² falls as 1/τ),
K the bias random walk (unit/√s: σ² rises as τ). Both terms are linear in (N², K²), so they are
fitted together by weighted least squares over every octave-spaced τ, each point weighted by
the variance its number of clusters leaves it (the χ² of :func:`allantools.edf_greenhall`).
Their 95% intervals come from the fit's covariance, scaled by the residuals when those are
larger than the weights predict, and never narrower than the best single point's (the points
are correlated: overlapping clusters share samples).

What the datasheet calls the noise density, and what upright's sensor model draws, is the
white noise's per-sample σ over the part's low-pass bandwidth: σ = density · √bandwidth,
independent samples. Their Allan variance at the sample period is σ², so N = σ / √f_s and
density = N · √(f_s / bandwidth) (the bandwidth is the DLPF setting the log was taken with).

A term the log cannot see is said, not guessed: the bias walk needs clusters long enough for
K² τ / 3 to stand out of N² / τ (τ well past √3 N / K), and the fit reports K as not
identifiable when its interval includes 0. The bias instability is the Allan deviation's
minimum over 0.664 (the flicker floor's IEEE estimate), reported with the τ it is at, and only
when the curve turns up after it (else the log ended before it).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray, positive
from upright.errors import ConfigError, ParameterError

__all__ = ["AllanFit", "fit_allan", "identify_imu"]

Z95 = 1.959963984540054
"""The normal distribution's 97.5% quantile: a 95% interval is ± Z95 σ."""
MIN_CLUSTERS = 4
"""Clusters a τ must have to enter the fit (fewer: its σ² is too uncertain to weigh)."""


@dataclass(frozen=True)
class AllanFit:
    """One channel's Allan-deviation fit (the module docstring's quantities, SI).

    ``N`` and ``K`` with their 95% intervals ``N_ci``, ``K_ci`` (``K`` None when the log
    cannot identify it, ``why`` says so); ``density`` = N √(f_s / bandwidth) and its interval;
    ``bias`` the mean (less the at-rest truth given) and its interval; ``instability`` the
    Allan minimum / 0.664 at ``instability_tau`` (None when the curve has not turned up yet);
    ``taus`` and ``adev`` the curve itself."""

    N: float
    N_ci: tuple[float, float]
    K: float | None
    K_ci: tuple[float, float] | None
    density: float
    density_ci: tuple[float, float]
    bias: float
    bias_ci: tuple[float, float]
    instability: float | None
    instability_tau: float | None
    taus: FloatArray
    adev: FloatArray
    why: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly: the numbers, their intervals, the curve and what could not be
        identified."""
        return {"N": self.N, "N_ci": list(self.N_ci), "K": self.K,
                "K_ci": None if self.K_ci is None else list(self.K_ci),
                "density": self.density, "density_ci": list(self.density_ci),
                "bias": self.bias, "bias_ci": list(self.bias_ci),
                "instability": self.instability, "instability_tau": self.instability_tau,
                "taus": self.taus.tolist(), "adev": self.adev.tolist(), "why": list(self.why)}


def fit_allan(samples: ArrayLike, rate: float, bandwidth: float, *, truth: float = 0.0,
              name: str = "samples") -> AllanFit:
    """Fit one channel's stationary ``samples`` (taken at ``rate`` Hz through a low-pass of
    ``bandwidth`` Hz); ``truth`` is what the channel reads at rest (0 for a gyro, g for an
    upward accelerometer), so that ``bias`` is the reading's offset from it."""
    allantools = _allantools()

    y = np.asarray(samples, dtype=np.float64).reshape(-1)
    fs = positive("rate", rate, "Hz")
    bw = positive("bandwidth", bandwidth, "Hz")
    if y.size < 8 * MIN_CLUSTERS:
        raise ParameterError(name, f"{y.size} samples", f"at least {8 * MIN_CLUSTERS} "
                             "samples of a stationary log")
    if not np.all(np.isfinite(y)):
        raise ParameterError(name, "non-finite samples", "finite readings (drop the missing "
                             "ones, or take another log)")
    if np.ptp(y) == 0.0:
        raise ParameterError(name, "a constant reading", "a channel that moves: a stuck or "
                             "clipped axis has no noise to measure")
    taus, adev, _, clusters = allantools.oadev(y, rate=fs, data_type="freq", taus="octave")
    taus, adev, clusters = (np.asarray(a, dtype=np.float64) for a in (taus, adev, clusters))
    keep = (clusters >= MIN_CLUSTERS) & (adev > 0)
    taus, adev, clusters = taus[keep], adev[keep], clusters[keep]
    m = np.round(taus * fs).astype(int)
    # each σ²'s relative variance: 2 / edf (χ² with edf degrees of freedom), Greenhall's edf
    # for white rate noise (α = 0) where it dominates and for a random walk (α = −2) where
    # that does
    avar = adev**2

    white = np.array([_edf(0, int(k), y.size) for k in m])
    walk = np.array([_edf(-2, int(k), y.size) for k in m])
    dominant = np.zeros(len(taus), dtype=bool)  # where the walk dominates: its own edf
    expected = avar  # the σ² each point's spread is taken from: the fit's, after the first
    for _ in range(4):  # iteratively reweighted: weights from the measured σ² would favour
        # the points that came out low (a long cluster's few samples scatter by ±100%)
        weight_sd = expected * np.sqrt(2.0 / np.where(dominant, walk, white))
        # σ² = a / τ + b τ,  a = N², b = K² / 3: weighted least squares
        X = np.column_stack([1.0 / taus, taus]) / weight_sd[:, None]
        target = avar / weight_sd
        coef, *_ = np.linalg.lstsq(X, target, rcond=None)
        model = coef[0] / taus + coef[1] * taus
        expected = np.where(model > 0, model, avar)
        dominant = coef[1] * taus > coef[0] / taus
    cov = np.linalg.inv(X.T @ X)
    dof = max(len(taus) - 2, 1)
    chi2 = float(np.sum((X @ coef - target) ** 2)) / dof
    cov = cov * max(chi2, 1.0)  # correlated points: widen by the residuals, never narrow
    a, b = float(coef[0]), float(coef[1])
    sa, sb = (float(math.sqrt(cov[i, i])) for i in range(2))
    # the points are not independent (overlapping clusters share samples), so the fit is no
    # surer of a term than its best single point is: the shortest τ for the white noise, the
    # best-measured τ where the walk dominates for the walk
    spread = expected * np.sqrt(2.0 / np.where(dominant, walk, white))
    sa = max(sa, float(spread[0] * taus[0]))
    if dominant.any():
        sb = max(sb, float(np.min(spread[dominant] / taus[dominant])))
    why: list[str] = []
    if not a > 0:
        raise ParameterError(name, "no white noise in the Allan curve", "a log whose short "
                             "clusters show the noise (a quantised, near-constant reading?)")
    N = math.sqrt(a)
    N_ci = (math.sqrt(max(a - Z95 * sa, 0.0)), math.sqrt(a + Z95 * sa))
    K: float | None = None
    K_ci: tuple[float, float] | None = None
    if b - Z95 * sb > 0:
        K = math.sqrt(3.0 * b)
        K_ci = (math.sqrt(3.0 * (b - Z95 * sb)), math.sqrt(3.0 * (b + Z95 * sb)))
    else:
        why.append(f"{name}: the bias random walk is not identifiable: the log's longest "
                   f"cluster ({taus[-1]:.3g} s) does not show σ rising with τ beyond the "
                   "white noise; a longer log would")
    scale = math.sqrt(fs / bw)
    # the mean's interval: the white noise over the log, and the walk's drift over its length
    # (as large as the walk can be: its upper bound, identified or not)
    length = y.size / fs
    walk_hi = 3.0 * max(b + Z95 * sb, 0.0)  # K² at its upper bound (all the log allows)
    drift = math.sqrt(a / length + walk_hi * length / 3.0)
    mean = float(np.mean(y))
    bias = mean - truth
    lowest = int(np.argmin(adev))
    turned = lowest < len(adev) - 1
    if not turned:
        why.append(f"{name}: the bias instability is not identifiable: the Allan deviation "
                   f"is still falling at the log's longest cluster ({taus[-1]:.3g} s)")
    return AllanFit(
        N=N, N_ci=N_ci, K=K, K_ci=K_ci, density=N * scale,
        density_ci=(N_ci[0] * scale, N_ci[1] * scale), bias=bias,
        bias_ci=(bias - Z95 * drift, bias + Z95 * drift),
        instability=float(adev[lowest] / 0.664) if turned else None,
        instability_tau=float(taus[lowest]) if turned else None,
        taus=taus, adev=adev, why=tuple(why))


@functools.lru_cache(maxsize=4096)
def _allantools() -> Any:
    """allantools, or a one-line error naming the extra that installs it: it is not in the
    base install (its own requirements, numpydoc and pytest, pull in sphinx and docutils:
    `pip install .` resolved 52 packages with it, 27 without, measured with pip's report)."""
    try:
        import allantools
    except ImportError:
        raise ConfigError("identify imu computes the Allan deviation with allantools, which is "
                          "not installed: pip install 'upright[identify]'") from None
    return allantools


def _edf(alpha: int, m: int, N: int) -> float:
    """Greenhall's equivalent degrees of freedom of the overlapping Allan variance (slow to
    compute, and the same for every log of the same length)."""
    allantools = _allantools()

    return float(allantools.edf_greenhall(alpha=alpha, d=2, m=m, N=N, overlapping=True))


def identify_imu(y: ArrayLike, rate: float, bandwidth: float, *, gravity: float = 9.81,
                 channels: tuple[str, ...] = ("accel_fwd", "accel_up", "gyro")
                 ) -> dict[str, AllanFit]:
    """Each IMU channel of a stationary log ``y`` (rows of readings in ``channels`` order;
    the robot upright and still, so a_fwd reads 0, a_up reads g and every gyro 0): its
    :class:`AllanFit`, keyed by channel. Other columns (an encoder) are ignored."""
    table = np.asarray(y, dtype=np.float64)
    if table.ndim != 2 or table.shape[1] != len(channels):
        raise ParameterError("y", table.shape, f"rows of the {len(channels)} channels "
                             f"{channels}")
    truth = {"accel_fwd": 0.0, "accel_up": gravity, "gyro": 0.0, "gyro_z": 0.0}
    return {name: fit_allan(table[:, i], rate, bandwidth, truth=truth[name], name=name)
            for i, name in enumerate(channels) if name in truth}
