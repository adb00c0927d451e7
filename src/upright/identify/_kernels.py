"""The identifier's models of the bench experiments, compiled: a least-squares fit runs them
hundreds of times. Written from the experiments' equations in :mod:`upright.identify.swing`
and :mod:`upright.identify.wheels`, not from the simulator."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

import upright._cache  # noqa: F401  (numba's stamps: before the kernels below)
from upright._checks import FloatArray

__all__ = ["swing_rates", "wheel_angles"]


@njit(cache=True)
def _swing_accel(W2: float, gamma: float, kappa: float, phi: float, rate: float) -> float:
    drive = -W2 * math.sin(phi) - gamma * rate
    if rate == 0.0:
        left = abs(drive) - kappa
        return math.copysign(left if left > 0.0 else 0.0, drive)
    return drive - math.copysign(kappa, rate)


@njit(cache=True)
def swing_rates(W2: float, gamma: float, kappa: float, phi0: float, rate0: float, n: int,
                 dt: float, substeps: int) -> FloatArray:
    """φ̇ at n samples dt apart of φ̈ = −Ω² sin φ − γ φ̇ − κ sgn φ̇ from (φ0, φ̇0), RK4; it
    sticks at a turning point where |Ω² sin φ| ≤ κ."""
    out = np.empty(n)
    phi, rate = phi0, rate0
    h = dt / substeps
    moving = True
    for k in range(n):
        out[k] = rate
        if not moving:
            continue
        for _ in range(substeps):
            k1a, k1b = rate, _swing_accel(W2, gamma, kappa, phi, rate)
            k2a = rate + 0.5 * h * k1b
            k2b = _swing_accel(W2, gamma, kappa, phi + 0.5 * h * k1a, k2a)
            k3a = rate + 0.5 * h * k2b
            k3b = _swing_accel(W2, gamma, kappa, phi + 0.5 * h * k2a, k3a)
            k4a = rate + h * k3b
            k4b = _swing_accel(W2, gamma, kappa, phi + h * k3a, k4a)
            new = rate + h * (k1b + 2.0 * k2b + 2.0 * k3b + k4b) / 6.0
            phi += h * (k1a + 2.0 * k2a + 2.0 * k3a + k4a) / 6.0
            if rate != 0.0 and new * rate < 0.0 and abs(W2 * math.sin(phi)) <= kappa:
                rate, moving = 0.0, False
                break
            rate = new
    return out


@njit(cache=True)
def _wheel_span(psi: float, w: float, d: float, span: float, kA: float, kV: float, kS: float,
                deadband: float, Voc: float, rho: float, viscous: float) -> tuple[float, float]:
    """ψ and ψ̇ after ``span`` s at duty d (no voltage inside the deadband), exactly."""
    if abs(d) < deadband:
        d = 0.0
    a = d * Voc / (1.0 + rho * d * d)
    damping = kV * ((1.0 - viscous) / (1.0 + rho * d * d) + viscous)
    T = kA / damping
    left = span
    while left > 0.0:
        if w == 0.0:
            if abs(a) <= kS:
                break
            s = math.copysign(1.0, a)
        else:
            s = math.copysign(1.0, w)
        w_inf = (a - kS * s) / damping
        # does the speed reach 0 within what is left of the span?
        t_zero = math.inf
        if w != 0.0 and w_inf * s < 0.0:
            t_zero = T * math.log((w - w_inf) / (0.0 - w_inf))
        h = left if t_zero >= left else t_zero
        decay = math.exp(-h / T)
        psi += w_inf * h + (w - w_inf) * T * (1.0 - decay)
        w = w_inf + (w - w_inf) * decay
        left -= h
        if t_zero < math.inf and h == t_zero:
            w = 0.0
    return psi, w


@njit(cache=True)
def wheel_angles(kA: float, kV: float, kS: float, deadband: float, duty: FloatArray,
                 Voc: float, rho: float, dt: float, viscous: float = 0.0,
                 latency: float = 0.0) -> FloatArray:
    """ψ at each sample of d V_oc − kV ψ̇ = (1 + ρ d²)(kA ψ̈ + kS sgn ψ̇) from rest — the motor's
    circuit through the battery's share ρ = n R_b / R of the resistance, at duty d held over
    each sample (no voltage inside the deadband), the viscous friction taken with the
    back-EMF (what the gear train's adds is ρ d² of it at most) — kA ψ̈ = a − kV ψ̇ / (1 + ρ d²)
    − kS sgn ψ̇ with a = d V_oc / (1 + ρ d²): linear, solved exactly (exponentials) piece by
    piece; a speed that reaches 0 where |a| ≤ kS sticks there. A sample's duty reaches the
    PWM ``latency`` s after the sample (the loop's time between reading the encoder and
    writing the duty): the one before holds until then."""
    n = duty.size
    out = np.empty(n)
    psi, w = 0.0, 0.0
    before = 0.0
    for k in range(n):
        out[k] = psi
        if latency > 0.0:
            psi, w = _wheel_span(psi, w, before, latency, kA, kV, kS, deadband, Voc, rho,
                                 viscous)
        psi, w = _wheel_span(psi, w, duty[k], dt - latency, kA, kV, kS, deadband, Voc, rho,
                             viscous)
        before = duty[k]
    return out
