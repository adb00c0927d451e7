r"""The IMU's digital low-pass filter as its noise sees it. The MPU-6050 samples at 1 kHz with its
DLPF on (Register Map rev 4.2, register 25), filters each axis through the DLPF, and a loop (or a
log) reads the latest sample at its own rate. Here the white noise of one-sided density ρ (unit/
√Hz, the datasheet's "noise spectral density") is sampled at 1 kHz (σ = ρ √500 Hz a sample),
filtered by a second-order Butterworth low-pass of the DLPF setting's bandwidth B at 1 kHz, and
read every s = 1 kHz / f samples. (A rate that does not divide 1 kHz, which the part cannot
output, reads the continuous second-order Butterworth at its period instead.)

Reading a filtered process does not give independent samples: at a period short against the
filter (a 500 Hz loop behind a 94 Hz DLPF) neighbouring readings share most of their noise, and
at one long against it (a 50 Hz log behind the same filter) the noise above the log's Nyquist
frequency folds down. Both are exact here: the filter is a state-space model x' = Φx + Γw,
n = Cx + Dw, whose read-out has the autocovariance :func:`autocovariance`; the simulator draws
the same read-out one normal a tick from its innovations form (:func:`innovations`: the
stationary Kalman predictor of the filter's state from its own read-outs),

    n_k = C x̂_k + e_k,    x̂_{k+1} = Φ_s x̂_k + K e_k,    e_k ~ N(0, σ_e²).

The per-sample variance is ρ² times the filter's equivalent noise bandwidth, about 1.1 B (the
datasheet's "total RMS noise" quotes ρ√B, a brick wall's). The identifier fits the Allan variance
of :func:`autocovariance` (:mod:`upright.identify.imu`).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.linalg import (
    expm,
    solve_continuous_lyapunov,
    solve_discrete_are,
    solve_discrete_lyapunov,
)

from upright._checks import FloatArray, positive

__all__ = ["ENBW", "INTERNAL", "autocovariance", "innovations"]

INTERNAL = 1000.0
"""The part's internal sampling rate with the DLPF on (Hz)."""
ENBW = math.pi / (2.0 * math.sqrt(2.0))
"""The equivalent noise bandwidth of a (continuous) second-order Butterworth over its cut-off;
the 1 kHz filter's is within a few percent of it below 100 Hz."""


def steps(dt: float) -> int:
    """The part's samples in a read period, or 0 when the period is no whole number of them."""
    s = round(positive("dt", dt, "s") * INTERNAL)
    return s if s >= 1 and abs(s / INTERNAL - dt) <= 1e-9 * max(dt, 1e-3) else 0


@functools.lru_cache(maxsize=64)
def _model(bandwidth: float, dt: float) -> tuple[FloatArray, FloatArray, FloatArray, float,
                                                  FloatArray, int]:
    """(Φ, Γ, C, D, P, s) of the filter for a unit density: Φ, Γ, C, D at the 1 kHz step (s
    steps a read) or at the read period (s = 0, the continuous filter); P the state's
    stationary covariance. The input w is a unit normal a step."""
    positive("bandwidth", bandwidth, "Hz")
    s = steps(dt)
    if s:
        A, B, C, D = _butterworth(min(bandwidth, 0.49 * INTERNAL), INTERNAL)
        sigma = math.sqrt(INTERNAL / 2.0)  # ρ = 1 over the 500 Hz the 1 kHz sampling sees
        Gamma = B * sigma
        P = solve_discrete_lyapunov(A, Gamma @ Gamma.T)
        return A, Gamma, C.reshape(1, -1), float(D.item()) * sigma, P, s
    w = 2.0 * math.pi * bandwidth
    A = np.array([[0.0, 1.0], [-w * w, -math.sqrt(2.0) * w]])
    Bc = np.array([[0.0], [w * w]])
    Pc = solve_continuous_lyapunov(A, -0.5 * (Bc @ Bc.T))  # two-sided density ρ² / 2
    Phi = expm(A * dt)
    Q = Pc - Phi @ Pc @ Phi.T  # what a period adds: the stationary covariance is kept
    Gamma = np.linalg.cholesky(Q + 1e-300 * np.eye(2))
    return Phi, Gamma, np.array([[1.0, 0.0]]), 0.0, Pc, 0


def _butterworth(cutoff: float, rate: float) -> tuple[FloatArray, FloatArray, FloatArray,
                                                      FloatArray]:
    """The second-order digital Butterworth low-pass at ``cutoff`` Hz sampled at ``rate`` (the
    bilinear transform, prewarped: scipy.signal.butter(2, cutoff, fs=rate)'s coefficients,
    written out so a simulation does not import scipy.signal, a second of start-up) in
    controllable canonical form (scipy.signal.tf2ss's): A, B, C, D."""
    k = math.tan(math.pi * cutoff / rate)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    b1, b2 = 2.0 * b0, b0
    a1, a2 = 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm
    return (np.array([[-a1, -a2], [1.0, 0.0]]), np.array([[1.0], [0.0]]),
            np.array([[b1 - a1 * b0, b2 - a2 * b0]]), np.array([[b0]]))


def _at_read(bandwidth: float, dt: float) -> tuple[FloatArray, FloatArray, FloatArray, float,
                                                    FloatArray]:
    """The filter from one read to the next: Φ_s, the covariance Q_s of what the steps add,
    the cross-covariance S of that with the read's own input (D w at the read), C and the
    read's own noise variance R = D²."""
    Phi, Gamma, C, D, _, s = _model(float(bandwidth), float(dt))
    if not s:
        return Phi, Gamma @ Gamma.T, np.zeros((2, 1)), 0.0, C
    Phi_s = np.linalg.matrix_power(Phi, s)
    Q = np.zeros((2, 2))
    power = np.eye(2)
    for _ in range(s):  # Σ_{i<s} Φ^i Γ Γ' Φ'^i
        Q += power @ Gamma @ Gamma.T @ power.T
        power = Phi @ power
    # the read at step ks is n = C x + D w_ks, and w_ks enters x_{(k+1)s} through Φ^{s−1} Γ
    S = np.linalg.matrix_power(Phi, s - 1) @ Gamma * D
    return Phi_s, Q, S, D * D, C


def autocovariance(bandwidth: float, dt: float, lags: int) -> FloatArray:
    """r[0 .. lags−1] of the read-out noise for a unit density (multiply by ρ²): exact, and 0
    once it has decayed below 1e-18 of r[0]. Computed once for each filter and period (the
    Allan fit asks for it twice an axis); read-only."""
    return _autocovariance(float(bandwidth), float(dt), int(lags))


@functools.lru_cache(maxsize=64)
def _autocovariance(bandwidth: float, dt: float, lags: int) -> FloatArray:
    Phi_s, _, S, R, C = _at_read(bandwidth, dt)
    _, _, _, _, P, _ = _model(bandwidth, dt)
    r = np.zeros(int(lags))
    if r.size == 0:
        return r
    r[0] = float((C @ P @ C.T).item()) + R
    cross = P @ C.T  # Cov(x_k, n_k) = P C' (x_k does not hold w_ks)
    # Cov(n_{k+j}, n_k) = C Φ_s^{j−1} (Φ_s P C' + S) for j ≥ 1
    state = Phi_s @ cross + S
    for k in range(1, r.size):
        r[k] = float((C @ state).item())
        if abs(r[k]) < 1e-18 * r[0] and float(np.max(np.abs(state))) < 1e-18 * r[0] + 1e-300:
            r[k] = 0.0
            break
        state = Phi_s @ state
    r.flags.writeable = False
    return r


@functools.lru_cache(maxsize=64)
def innovations(bandwidth: float, dt: float) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """(Φ_s, K, C, σ_e) of the read-out noise's innovations form for a unit density (σ_e and
    the predicted state scale with ρ): one normal a read draws the exact process."""
    Phi, Gamma, C1, D, _, s = _model(float(bandwidth), float(dt))
    if s == 1:  # read every sample: the filter itself, driven by e = D w
        return Phi, (Gamma / D).reshape(-1), C1.reshape(-1), abs(D)
    if s == 0:  # the continuous filter read at its period: an ARMA(2, 1) sequence
        a1, a2 = float(np.trace(Phi)), -float(np.linalg.det(Phi))
        r = autocovariance(bandwidth, dt, 4)
        c = np.array([1.0, -a1, -a2])  # what the AR part leaves is a moving average of order 1
        gamma = [sum(c[i] * c[j] * r[abs(lag + j - i)] for i in range(3) for j in range(3))
                 for lag in (0, 1)]
        rho1 = gamma[1] / gamma[0]
        b1 = (0.0 if abs(rho1) < 1e-15 else
              (1.0 - math.sqrt(max(1.0 - 4.0 * rho1 * rho1, 0.0))) / (2.0 * rho1))
        # its observer form: n = x₁ + e, x₁' = a₁x₁ + x₂ + (a₁ + b₁)e, x₂' = a₂x₁ + a₂e
        return (np.array([[a1, 1.0], [a2, 0.0]]), np.array([a1 + b1, a2]), np.array([1.0, 0.0]),
                math.sqrt(gamma[0] / (1.0 + b1 * b1)))
    Phi_s, Q, S, R, C = _at_read(float(bandwidth), float(dt))
    P = solve_discrete_are(Phi_s.T, C.T, Q, np.array([[R]]), s=S)
    innovation = float((C @ P @ C.T).item()) + R
    K = (Phi_s @ P @ C.T + S) / innovation
    return Phi_s, K.reshape(-1), C.reshape(-1), math.sqrt(innovation)
