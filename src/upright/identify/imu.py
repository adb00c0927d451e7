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
one-sided density ρ of the white noise in front of the part's low-pass filter (the DLPF: a
second-order low-pass of the bandwidth the log was taken with, :mod:`upright.sense.dlpf`). The
log's samples are that filtered noise read every 1/f_s: correlated when f_s is high against the
filter, folded down when it is low (an Arduino's 50 Hz log behind a 94 Hz DLPF). So the white
term is not N² / τ of independent samples but ρ² g(τ), g the exact Allan variance of the
sampled filter for a unit density (from its autocovariance), which tends to S / (f_s τ) at
long clusters, S the read-out's autocovariance summed over all lags (1/2 f_s when the log is
fast against the filter, more when noise folded into it: N = ρ √(S / f_s) is the log's angle
random walk); and each point's equivalent degrees of
freedom, for the white part, are those of the correlated differences it averages
(M c(0)² / Σ_k c(k)², Bartlett's), which Greenhall's white-noise formula overstates behind a
filter. (Fitting N² / τ to a 200 Hz log behind a 44 Hz DLPF gave densities 9–12% high with
±1.5% intervals: issue 26.)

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
from numpy.typing import ArrayLike, NDArray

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
    # the white term of each point for a unit density, and its equivalent degrees of freedom
    # behind the DLPF; Greenhall's edf for a random walk (α = −2) where that dominates
    # the register's rounding is white noise of its own, step² / 12 a sample (1 / m of it
    # left in a cluster's mean): behind a narrow DLPF it is most of the short clusters'
    # variance (gyro at ±250 °/s behind 5 Hz: a count is 65% of the noise's σ)
    a, b, sa, sb = _white_and_walk(y, adev, taus, m, fs, bw)
    why: list[str] = []
    if not a > 0:
        raise ParameterError(name, "no white noise in the Allan curve", "a log whose short "
                             "clusters show the noise (a quantised, near-constant reading?)")
    density = math.sqrt(a)
    density_ci = (math.sqrt(max(a - Z95 * sa, 0.0)), math.sqrt(a + Z95 * sa))
    K: float | None = None
    K_ci: tuple[float, float] | None = None
    if b - Z95 * sb > 0:
        K = math.sqrt(3.0 * b)
        K_ci = (math.sqrt(3.0 * (b - Z95 * sb)), math.sqrt(3.0 * (b + Z95 * sb)))
    else:
        why.append(f"{name}: the bias random walk is not identifiable: the log's longest "
                   f"cluster ({taus[-1]:.3g} s) does not show σ rising with τ beyond the "
                   "white noise; a longer log would")
    # the log's angle (velocity) random walk: its white term's 1 / τ asymptote, ρ² S / f_s
    # for S the unit density's read-out summed over every lag (1/2 f_s when the log is fast
    # against the filter; more when noise folded down into it)
    from upright.sense.dlpf import autocovariance

    r = autocovariance(bw, 1.0 / fs, 4096)
    arw = math.sqrt((r[0] + 2.0 * float(np.sum(r[1:]))) / fs)
    N, N_ci = density * arw, (density_ci[0] * arw, density_ci[1] * arw)
    # the mean's interval: the white noise over the log, and the walk's drift over its length
    # (as large as the walk can be: its upper bound, identified or not)
    length = y.size / fs
    walk_hi = 3.0 * max(b + Z95 * sb, 0.0)  # K² at its upper bound (all the log allows)
    drift = math.sqrt(N * N / length + walk_hi * length / 3.0)
    mean = float(np.mean(y))
    bias = mean - truth
    lowest = int(np.argmin(adev))
    turned = lowest < len(adev) - 1
    if not turned:
        why.append(f"{name}: the bias instability is not identifiable: the Allan deviation "
                   f"is still falling at the log's longest cluster ({taus[-1]:.3g} s)")
    return AllanFit(
        N=N, N_ci=N_ci, K=K, K_ci=K_ci, density=density, density_ci=density_ci, bias=bias,
        bias_ci=(bias - Z95 * drift, bias + Z95 * drift),
        instability=float(adev[lowest] / 0.664) if turned else None,
        instability_tau=float(taus[lowest]) if turned else None,
        taus=taus, adev=adev, why=tuple(why))


def _white_and_walk(y: FloatArray, adev: FloatArray, taus: FloatArray, m: Any, fs: float,
                    bw: float) -> tuple[float, float, float, float]:
    """The Allan variance's white term a (ρ²) and random walk's b (K²/3), and their σ: a
    weighted least-squares fit of σ² = a g(τ) + b τ behind the DLPF, iteratively reweighted,
    the register's rounding taken off."""
    # the white term of each point for a unit density, and its equivalent degrees of freedom
    # behind the DLPF; Greenhall's edf for a random walk (α = −2) where that dominates
    # the register's rounding is white noise of its own, step² / 12 a sample (1 / m of it
    # left in a cluster's mean): behind a narrow DLPF it is most of the short clusters'
    # variance (gyro at ±250 °/s behind 5 Hz: a count is 65% of the noise's σ)
    step = quantum(y)
    avar = adev**2 - step * step / 12.0 / m
    unit, white = _white_terms(bw, fs, m, y.size)
    walk = np.array([_edf(-2, int(k), y.size) for k in m])
    dominant = np.zeros(len(taus), dtype=bool)  # where the walk dominates: its own edf
    expected = avar  # the σ² each point's spread is taken from: the fit's, after the first
    for _ in range(4):  # iteratively reweighted: weights from the measured σ² would favour
        # the points that came out low (a long cluster's few samples scatter by ±100%)
        weight_sd = expected * np.sqrt(2.0 / np.where(dominant, walk, white))
        # σ² = a g(τ) + b τ,  a = ρ², b = K² / 3: weighted least squares
        X = np.column_stack([unit, taus]) / weight_sd[:, None]
        target = avar / weight_sd
        coef, *_ = np.linalg.lstsq(X, target, rcond=None)
        model = coef[0] * unit + coef[1] * taus
        expected = np.where(model > 0, model, avar)
        dominant = coef[1] * taus > coef[0] * unit
    cov = np.linalg.inv(X.T @ X)
    dof = max(len(taus) - 2, 1)
    chi2 = float(np.sum((X @ coef - target) ** 2)) / dof
    cov = cov * max(chi2, 1.0)  # correlated points: widen by the residuals, never narrow
    a, b = float(coef[0]), float(coef[1])
    sa, sb = (float(math.sqrt(cov[i, i])) for i in range(2))
    # the points are not independent (overlapping clusters share samples), so the fit is no
    # surer of a term than its best single point is: the best-measured white-dominated τ for
    # the white noise, the best-measured τ where the walk dominates for the walk
    spread = expected * np.sqrt(2.0 / np.where(dominant, walk, white))
    if (~dominant).any():
        sa = max(sa, float(np.min(spread[~dominant] / unit[~dominant])))
    if dominant.any():
        sb = max(sb, float(np.min(spread[dominant] / taus[dominant])))
    return a, b, sa, sb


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


def quantum(y: FloatArray) -> float:
    """The step of a quantised reading (a register's count, in the log's units), or 0 when
    the readings are not on a grid (a filtered or averaged log)."""
    distinct = np.unique(y)
    if distinct.size < 3 or distinct.size > y.size // 4:
        return 0.0
    step = float(np.median(np.diff(distinct)))
    if not step > 0:
        return 0.0
    off = (distinct - distinct[0]) / step
    return step if float(np.max(np.abs(off - np.round(off)))) < 0.02 else 0.0


def _white_terms(bandwidth: float, rate: float, m: NDArray[np.int_], size: int
                 ) -> tuple[FloatArray, FloatArray]:
    """For clusters of m samples of the DLPF's noise at a unit density: the Allan variance
    g(m) (:mod:`upright.sense.dlpf`'s autocovariance r, exactly), and the equivalent degrees of
    freedom of the overlapping estimate from ``size`` samples, M c(0)² / Σ_k c(k)² for the
    autocovariance c of the differences of cluster means it averages (Bartlett's)."""
    from upright.sense.dlpf import autocovariance

    r = autocovariance(bandwidth, 1.0 / rate, 4096)
    last = int(np.flatnonzero(r)[-1]) if np.any(r) else 0
    r = r[: last + 1]
    both = np.concatenate([r[:0:-1], r])  # lags −last .. last
    g = np.empty(m.size)
    edf = np.empty(m.size)
    for i, k in enumerate(int(v) for v in m):
        j = np.arange(-(k - 1), k)
        tri = (k - np.abs(j)).astype(np.float64)
        at = np.abs(j)
        var = float(np.sum(tri[at <= last] * r[at[at <= last]]))
        shifted = np.abs(k + j)
        cov = float(np.sum(tri[shifted <= last] * r[shifted[shifted <= last]]))
        g[i] = (var - cov) / (k * k)
        kernel = np.zeros(4 * k - 1)  # 2 tri(l) − tri(l − k) − tri(l + k), l = −(2k−1)..2k−1
        kernel[k:3 * k - 1] += 2.0 * tri
        kernel[2 * k:] -= tri
        kernel[: 2 * k - 1] -= tri
        c = _convolve(both, kernel)
        c0 = float(c[last + 2 * k - 1])
        edf[i] = (size - 2 * k + 1) * c0 * c0 / float(np.sum(c * c))
    return g, edf


def _convolve(a: FloatArray, b: FloatArray) -> FloatArray:
    """a * b, by numpy's FFT when long (scipy.signal's would cost its import)."""
    if min(a.size, b.size) <= 64:
        return np.convolve(a, b)
    n = a.size + b.size - 1
    return np.fft.irfft(np.fft.rfft(a, n) * np.fft.rfft(b, n), n)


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
