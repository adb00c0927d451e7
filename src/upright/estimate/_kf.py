"""The linear Kalman filter's step as plain loops, compiled: the reference arithmetic that the
exported C (:mod:`upright.export.c`) repeats operation for operation, so that the two agree to
the last bit (BLAS's blocked and fused sums would not)."""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

import upright._cache  # noqa: F401  (numba's stamps: before the kernels below)

__all__ = ["gate", "kf_step", "solve_in_place", "steady_step"]


@numba.njit(cache=True, error_model="numpy")
def solve_in_place(A: Any, b: Any) -> None:
    """b ← A⁻¹ b for a small A (Gaussian elimination with partial pivoting), in place. A
    singular A divides by zero as IEEE 754 does (inf, nan), as the exported C does: a filter
    that has diverged gives a non-finite estimate, which stops the run, rather than raising."""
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
def _mul(A: Any, B: Any, transpose_b: bool) -> Any:
    """A B (or A Bᵀ), each element summed over k in order from 0.0, as the C sums it."""
    n, m = A.shape[0], (B.shape[0] if transpose_b else B.shape[1])
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            v = 0.0
            for k in range(A.shape[1]):
                v += A[i, k] * (B[j, k] if transpose_b else B[k, j])
            out[i, j] = v
    return out


@numba.njit(cache=True)
def _symmetrise(P: Any) -> None:
    for i in range(P.shape[0]):
        for j in range(i):
            P[i, j] = P[j, i] = 0.5 * (P[i, j] + P[j, i])


@numba.njit(cache=True)
def kf_step(zs: Any, Ps: Any, y: Any, u: float, Ad: Any, Bd: Any, C: Any, D: Any, y0: Any,
            Q: Any, R: Any, threshold: float, max_rejections: int, rejections: Any) -> None:
    """One predict + Joseph-form update of z (in place) and P (in place), through the gate
    (:func:`gate`: a wild or missing channel takes no part in the update)."""
    z = _predict(zs, u, Ad, Bd)
    P = _mul(_mul(Ad, Ps, False), Ad, True)
    _add_into(P, Q)  # Ad P Adᵀ + Q
    _symmetrise(P)
    nu = _innovation(z, y, u, C, D, y0)
    PCt = _mul(P, C, True)
    S = _mul(C, PCt, False)
    _add_into(S, R)
    gate(nu, S, PCt, threshold, max_rejections, rejections)
    Kt = PCt.T.copy()
    solve_in_place(S, Kt)  # Kᵀ = S⁻¹ (P Cᵀ)ᵀ
    K = Kt.T.copy()
    IKH = _mul(K, C, False)
    n = zs.shape[0]
    for i in range(n):  # I − KC
        for j in range(n):
            IKH[i, j] = (1.0 if i == j else 0.0) - IKH[i, j]
    joseph = _mul(_mul(IKH, P, False), IKH, True)
    _add_into(joseph, _mul(_mul(K, R, False), K, True))  # (I − KC) P (I − KC)ᵀ + K R Kᵀ
    for i in range(n):
        for j in range(n):
            Ps[i, j] = joseph[i, j]
    _symmetrise(Ps)
    for i in range(n):
        v = 0.0
        for j in range(nu.shape[0]):
            v += K[i, j] * nu[j]
        zs[i] = z[i] + v


@numba.njit(cache=True)
def _add_into(A: Any, B: Any) -> None:
    """A += B, element by element (numba's array expressions cost seconds of compile each)."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            A[i, j] += B[i, j]


@numba.njit(cache=True)
def gate(nu: Any, S: Any, PCt: Any, threshold: float, max_rejections: int,
         rejections: Any) -> None:
    """The EKF's outlier gate, for the linear filter: channel i fails it when its innovation
    is not finite or ν_i²/S_ii > ``threshold``. One failing channel is a wild sample and is
    left out; two at once, or one failing again after ``max_rejections`` rejections, is the
    model (a push), not a sensor, and every finite channel is used. A channel left out has
    its row and column of S made the identity's, its column of P Cᵀ and its innovation zero:
    the update is then exactly the one without that channel."""
    ny = nu.shape[0]
    failing, again = 0, False
    for i in range(ny):
        if not (math.isfinite(nu[i]) and nu[i] * nu[i] <= threshold * S[i, i]):
            failing += 1
            again = again or rejections[i] >= max_rejections
    model_wrong = failing >= 2 or again
    for i in range(ny):
        wild = not (nu[i] * nu[i] <= threshold * S[i, i])
        if not math.isfinite(nu[i]) or (wild and not model_wrong):
            for j in range(ny):
                S[i, j] = 0.0
                S[j, i] = 0.0
            S[i, i] = 1.0
            for j in range(PCt.shape[0]):
                PCt[j, i] = 0.0
            nu[i] = 0.0
            rejections[i] += 1
        else:
            rejections[i] = 0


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
