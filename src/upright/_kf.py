"""The linear Kalman filter's step as plain loops, compiled: the reference arithmetic that the
exported C (:mod:`upright.export.c`) repeats operation for operation, so that the two agree to
the last bit (BLAS's blocked and fused sums would not)."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

__all__ = ["kf_step"]


@numba.njit(cache=True)
def _solve(A: Any, b: Any) -> None:
    """b ← A⁻¹ b for a small A (Gaussian elimination with partial pivoting), in place."""
    n, m = A.shape[0], b.shape[1]
    for k in range(n):
        pivot = k
        for i in range(k + 1, n):
            if abs(A[i, k]) > abs(A[pivot, k]):
                pivot = i
        if pivot != k:
            for j in range(n):
                A[k, j], A[pivot, j] = A[pivot, j], A[k, j]
            for c in range(m):
                b[k, c], b[pivot, c] = b[pivot, c], b[k, c]
        for i in range(k + 1, n):
            f = A[i, k] / A[k, k]
            for j in range(k, n):
                A[i, j] -= f * A[k, j]
            for c in range(m):
                b[i, c] -= f * b[k, c]
    for k in range(n - 1, -1, -1):
        for c in range(m):
            v = b[k, c]
            for j in range(k + 1, n):
                v -= A[k, j] * b[j, c]
            b[k, c] = v / A[k, k]


@numba.njit(cache=True)
def _predict(zs: Any, u: float, Ad: Any, Bd: Any) -> Any:
    """Ad z + Bd u."""
    n = zs.shape[0]
    z = np.empty(n)
    for i in range(n):
        v = 0.0
        for j in range(n):
            v += Ad[i, j] * zs[j]
        z[i] = v + Bd[i] * u
    return z


@numba.njit(cache=True)
def _innovation(z: Any, y: Any, u: float, C: Any, D: Any, y0: Any) -> Any:
    """y − (C z + D u + y0)."""
    ny, n = y.shape[0], z.shape[0]
    nu = np.empty(ny)
    for i in range(ny):
        v = 0.0
        for j in range(n):
            v += C[i, j] * z[j]
        nu[i] = y[i] - (v + D[i] * u + y0[i])
    return nu


@numba.njit(cache=True)
def kf_step(zs: Any, Ps: Any, y: Any, u: float, Ad: Any, Bd: Any, C: Any, D: Any, y0: Any,
            Q: Any, R: Any) -> None:
    """One predict + Joseph-form update of z (in place) and P (in place)."""
    n, ny = zs.shape[0], y.shape[0]
    z = _predict(zs, u, Ad, Bd)
    T = np.empty((n, n))
    P = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            v = 0.0
            for k in range(n):
                v += Ad[i, k] * Ps[k, j]
            T[i, j] = v
    for i in range(n):
        for j in range(n):
            v = 0.0
            for k in range(n):
                v += T[i, k] * Ad[j, k]
            P[i, j] = v + Q[i, j]
    for i in range(n):
        for j in range(i):
            P[i, j] = P[j, i] = 0.5 * (P[i, j] + P[j, i])
    nu = _innovation(z, y, u, C, D, y0)
    PCt = np.empty((n, ny))
    for i in range(n):
        for j in range(ny):
            v = 0.0
            for k in range(n):
                v += P[i, k] * C[j, k]
            PCt[i, j] = v
    S = np.empty((ny, ny))
    for i in range(ny):
        for j in range(ny):
            v = 0.0
            for k in range(n):
                v += C[i, k] * PCt[k, j]
            S[i, j] = v + R[i, j]
    Kt = np.empty((ny, n))
    for i in range(ny):
        for j in range(n):
            Kt[i, j] = PCt[j, i]
    _solve(S, Kt)  # Kᵀ = S⁻¹ (P Cᵀ)ᵀ
    K = np.empty((n, ny))
    for i in range(n):
        for j in range(ny):
            K[i, j] = Kt[j, i]
    IKH = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            v = 0.0
            for k in range(ny):
                v += K[i, k] * C[k, j]
            IKH[i, j] = (1.0 if i == j else 0.0) - v
    for i in range(n):
        for j in range(n):
            v = 0.0
            for k in range(n):
                v += IKH[i, k] * P[k, j]
            T[i, j] = v
    for i in range(n):
        for j in range(n):
            a = 0.0
            b = 0.0
            for k in range(n):
                a += T[i, k] * IKH[j, k]
            for k in range(ny):
                kr = 0.0
                for m in range(ny):
                    kr += K[i, m] * R[m, k]
                b += kr * K[j, k]
            Ps[i, j] = a + b
    for i in range(n):
        for j in range(i):
            Ps[i, j] = Ps[j, i] = 0.5 * (Ps[i, j] + Ps[j, i])
    for i in range(n):
        v = 0.0
        for j in range(ny):
            v += K[i, j] * nu[j]
        zs[i] = z[i] + v


@numba.njit(cache=True)
def steady_step(zs: Any, y: Any, u: float, Ad: Any, Bd: Any, C: Any, D: Any, y0: Any,
                K: Any) -> None:
    """z ← Ad z + Bd u, then z += K (y − C z − D u − y0): the steady-state filter, in place."""
    n, ny = zs.shape[0], y.shape[0]
    z = _predict(zs, u, Ad, Bd)
    nu = _innovation(z, y, u, C, D, y0)
    for i in range(n):
        v = 0.0
        for j in range(ny):
            v += K[i, j] * nu[j]
        zs[i] = z[i] + v
