"""The extended Kalman filter's step, compiled: one implementation for every filter model.

A model is five module-level functions of (z, u, dt or nothing, prm) — :func:`model_f`,
:func:`model_F`, :func:`model_h`, :func:`model_H` and :func:`model_impulse` — that branch on the
model's kind, ``prm[0]`` (:data:`ROBOT_MODEL`: the plant's own ``accel``, RK4 and closed-form
Jacobian, so the EKF, the simulator and ``Robot.dynamics`` share one source of physics;
:data:`LINEAR_MODEL`: z' = Ad z + Bd u). Every function is cached on disk (``cache=True``): no
process after the first compiles them. ``prm`` is one tuple type for both kinds
(:func:`robot_prm`, :func:`linear_prm`), so one compiled step serves every filter.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

import upright._cache  # noqa: F401  (numba's stamps: before the kernels below)
from upright._codes import (
    CARTPOLE,
    ENC_MOTOR,
    ENC_NONE,
    ENC_RAIL,
    LINEAR_MODEL,
    ROBOT_MODEL,
)
from upright.estimate._kf import solve_in_place
from upright.plants.integrate import (
    _cartpole_pass,
    _wheeled_pass,
    plant_accel,
    plant_jacobian,
)

__all__ = ["KIND", "ekf_step", "linear_prm", "model_F", "model_H", "model_f", "model_h",
           "model_impulse", "robot_prm"]

NZ = 6
KIND = -1
"""The plant kind of the copies :func:`upright.estimate._ekf_kinds.kernels` makes for one (a
constant there: numba compiles that kind's physics alone); −1 in the functions below, where
``prm[1]`` chooses at run time."""

# Small dense algebra written as loops: numba compiles these in a fraction of the time its
# numpy.linalg and @ support takes (seconds each), and at n = 6 they are as fast.


@numba.njit(cache=True)
def _matmul(A: Any, B: Any) -> Any:
    n, k, m = A.shape[0], A.shape[1], B.shape[1]
    C = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for r in range(k):
                acc += A[i, r] * B[r, j]
            C[i, j] = acc
    return C


@numba.njit(cache=True)
def _matvec(A: Any, x: Any) -> Any:
    n, k = A.shape
    y = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for r in range(k):
            acc += A[i, r] * x[r]
        y[i] = acc
    return y


@numba.njit(cache=True)
def _sandwich(A: Any, P: Any) -> Any:
    """A P Aᵀ, symmetrised."""
    AP = _matmul(A, P)
    n = A.shape[0]
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            acc = 0.0
            for r in range(P.shape[0]):
                acc += AP[i, r] * A[j, r]
            out[i, j] = acc
            out[j, i] = acc
    return out


@numba.njit(cache=True)
def _quad(h: Any, P: Any) -> float:
    """hᵀ P h."""
    acc = 0.0
    for i in range(h.shape[0]):
        for j in range(h.shape[0]):
            acc += h[i] * P[i, j] * h[j]
    return acc


@numba.njit(cache=True)
def _solve_quadratic_form(S: Any, v: Any) -> float:
    """vᵀ S⁻¹ v by Gaussian elimination with partial pivoting (S small, symmetric PD)."""
    x = v.copy().reshape(-1, 1)
    solve_in_place(S.copy(), x)
    out = 0.0
    for i in range(v.shape[0]):
        out += v[i] * x[i, 0]
    return out


@numba.njit(cache=True)
def _is_positive_definite(P: Any) -> bool:
    """A Cholesky factorisation succeeds (with a relative floor on the pivots)."""
    n = P.shape[0]
    L = np.zeros((n, n))
    scale = 0.0
    for i in range(n):
        scale = max(scale, P[i, i])
    floor = 1e-15 * max(1.0, scale)
    for j in range(n):
        acc = P[j, j]
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        if not acc > floor:
            return False
        L[j, j] = math.sqrt(acc)
        for i in range(j + 1, n):
            acc = P[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    return True


def robot_prm(plant_kind: int, p: Any, meas: Any, substeps: int) -> tuple[Any, ...]:
    """The parameters of the robot's model with an IMU (+ encoder): meas = [imu height, g,
    encoder kind, wheel radius, centre-of-mass height]; f integrates over ``substeps``."""
    none2 = np.zeros((1, 1))
    return (ROBOT_MODEL, int(plant_kind), np.ascontiguousarray(p, dtype=np.float64),
            np.ascontiguousarray(meas, dtype=np.float64), int(substeps), none2, none2, none2,
            none2, np.zeros(1), _NO_DISTURBANCE, np.zeros((1, 1, 4)), np.zeros(1))


def linear_prm(Ad: Any, Bd: Any, C: Any, D: Any, y0: Any) -> tuple[Any, ...]:
    """The parameters of z' = Ad z + Bd u, y = C z + D u + y0."""
    def a(M: Any) -> Any:
        return np.ascontiguousarray(M, dtype=np.float64)

    return (LINEAR_MODEL, 0, np.zeros(1), np.zeros(5), 1, a(Ad), a(Bd), a(C), a(D), a(y0),
            _NO_DISTURBANCE, np.zeros((1, 1, 4)), np.zeros(1))


_NO_DISTURBANCE = (np.zeros((0, 2)), np.zeros((0, 1)), np.zeros((0, 1)), np.zeros((0, 2)),
                   np.zeros((0, 1)), np.zeros(0, dtype=np.int64), np.zeros((0, 1)),
                   np.zeros((0, 1)))


@numba.njit(cache=True)
def _deriv(pk: int, p: Any, v: float, th: float, om: float, F: float) -> tuple[float, float]:
    return plant_accel(pk, p, v, th, om, F, 0.0, 0.0)


@numba.njit(cache=True)
def model_f(z: Any, u: float, dt: float, prm: Any) -> Any:
    """z one period later: Ad z + Bd u, or the plant's RK4 (the simulator's own
    :func:`~upright.plants.integrate.substeps`) under the held force u; the bias carries over and
    the new period's disturbance has mean 0."""
    if prm[0] == LINEAR_MODEL:
        out = _matvec(prm[5], z)
        for i in range(out.shape[0]):
            out[i] += prm[6][i, 0] * u
        return out
    pk, p, n = prm[1], prm[2], prm[4]
    s = z[:4].copy()
    zero: Any = np.int64(0)  # typed as every kernel passes it (a literal compiles anew)
    if KIND == CARTPOLE or (KIND < 0 and pk == CARTPOLE):  # the plant's own physics
        _cartpole_pass(p, s, u, zero, n, dt / n, math.inf, zero, prm[10], prm[11], prm[12])
    else:
        _wheeled_pass(p, s, u, zero, n, dt / n, math.inf, zero, prm[10], prm[11], prm[12])
    out = np.empty(NZ)
    out[0], out[1], out[2], out[3], out[4], out[5] = s[0], s[1], s[2], s[3], z[4], 0.0
    return out


@numba.njit(cache=True)
def model_F(z: Any, u: float, dt: float, prm: Any) -> Any:
    """∂f/∂z: Ad, or I + A dt + (A dt)²/2 with the closed-form A at z (the last period's
    disturbance does not carry over)."""
    if prm[0] == LINEAR_MODEL:
        return prm[5].copy()
    A = np.zeros((4, 4))
    B = np.zeros((4, 1))
    plant_jacobian(prm[1], prm[2], z[1], z[2], z[3], u, A, B)
    for i in range(4):
        for j in range(4):
            A[i, j] *= dt
    Ad = A
    Ad2 = _matmul(Ad, Ad)
    out = np.eye(NZ)
    for i in range(4):
        for j in range(4):
            out[i, j] += Ad[i, j] + 0.5 * Ad2[i, j]
    out[5, 5] = 0.0
    return out


@numba.njit(cache=True)
def model_h(z: Any, u: float, prm: Any) -> Any:
    """The measurement at z: C z + D u + y0, or the accelerometer (with ẍ, θ̈ under u + d),
    the gyro + bias and the encoder."""
    if prm[0] == LINEAR_MODEL:
        out = _matvec(prm[7], z)
        for i in range(out.shape[0]):
            out[i] += prm[8][i, 0] * u + prm[9][i]
        return out
    pk, p, meas = prm[1], prm[2], prm[3]
    height, g, kind, r = meas[0], meas[1], int(meas[2]), meas[3]
    xdd, thdd = _deriv(pk, p, z[1], z[2], z[3], u + z[5])
    s, c = math.sin(z[2]), math.cos(z[2])
    out = np.empty(3 if kind == ENC_NONE else 4)
    out[0] = xdd * c - height * thdd + g * s
    out[1] = -xdd * s - height * z[3] * z[3] + g * c
    out[2] = z[3] + z[4]
    if kind == ENC_MOTOR:
        out[3] = z[0] / r + z[2]
    elif kind == ENC_RAIL:
        out[3] = z[0]
    return out


@numba.njit(cache=True)
def model_H(z: Any, u: float, prm: Any) -> Any:
    """∂h/∂z: C, or by the chain rule through ẍ(x, u + d) and θ̈(x, u + d)."""
    if prm[0] == LINEAR_MODEL:
        return prm[7].copy()
    pk, p, meas = prm[1], prm[2], prm[3]
    height, g, kind, r = meas[0], meas[1], int(meas[2]), meas[3]
    force = u + z[5]
    xdd, _ = _deriv(pk, p, z[1], z[2], z[3], force)
    A = np.zeros((4, 4))
    B = np.zeros((4, 1))
    plant_jacobian(pk, p, z[1], z[2], z[3], force, A, B)
    s, c = math.sin(z[2]), math.cos(z[2])
    out = np.zeros((3 if kind == ENC_NONE else 4, NZ))
    for j in range(4):
        out[0, j] = A[1, j] * c - height * A[3, j]
        out[1, j] = -A[1, j] * s
    out[0, 2] += -xdd * s + g * c
    out[1, 2] += -xdd * c - g * s
    out[1, 3] += -2.0 * height * z[3]
    out[0, 5] = B[1, 0] * c - height * B[3, 0]
    out[1, 5] = -B[1, 0] * s
    out[2, 3] = 1.0
    out[2, 4] = 1.0
    if kind == ENC_MOTOR:
        out[3, 0] = 1.0 / r
        out[3, 2] = 1.0
    elif kind == ENC_RAIL:
        out[3, 0] = 1.0
    return out


@numba.njit(cache=True)
def model_impulse(z: Any, prm: Any) -> Any:
    """dz per N·s of a horizontal impulse at the centre of mass: M(θ)⁻¹(1, −l cos θ) (zero for
    the linear model)."""
    out = np.zeros(NZ)
    if prm[0] == LINEAR_MODEL:
        return out
    pk, p, l = prm[1], prm[2], prm[3][4]
    a0, b0 = plant_accel(pk, p, z[1], z[2], z[3], 0.0, 0.0, 0.0)
    a1, b1 = plant_accel(pk, p, z[1], z[2], z[3], 0.0, 1.0, -l * math.cos(z[2]))
    out[1], out[3] = a1 - a0, b1 - b0
    return out


@numba.njit(cache=True)
def _add_into(A: Any, B: Any) -> None:
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            A[i, j] += B[i, j]


@numba.njit(cache=True)
def _copy_into(A: Any, B: Any) -> None:
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            A[i, j] = B[i, j]


@numba.njit(cache=True)
def _usable(y: Any, previous: Any, repeats: Any, stuck_mask: Any, stuck_samples: int,
            counts: Any) -> Any:
    """The channel indices to use: finite, and not a stuck IMU axis (counted)."""
    ny = y.shape[0]
    use = np.zeros(ny, dtype=np.bool_)
    n_use = 0
    for i in range(ny):
        if math.isfinite(y[i]):
            use[i] = True
            repeats[i] = repeats[i] + 1 if y[i] == previous[i] else 0
            previous[i] = y[i]
            if stuck_mask[i] and repeats[i] >= stuck_samples - 1:
                use[i] = False
                counts[2, i] += 1
        else:
            counts[0, i] += 1
        if use[i]:
            n_use += 1
    idx = np.zeros(n_use, dtype=np.int64)
    n = 0
    for i in range(ny):
        if use[i]:
            idx[n] = i
            n += 1
    return idx


@numba.njit(cache=True)
def _joint_nis(Hz: Any, Pp: Any, Rd: Any, nu_pred: Any, idx: Any) -> float:
    """νᵀS⁻¹ν over the channels idx, S = H P Hᵀ + R."""
    m = idx.shape[0]
    if m == 0:
        return math.nan
    S = np.zeros((m, m))
    nu = np.zeros(m)
    for a in range(m):
        nu[a] = nu_pred[idx[a]]
        for b in range(m):
            acc = 0.0
            for r in range(Pp.shape[0]):
                for c in range(Pp.shape[0]):
                    acc += Hz[idx[a], r] * Pp[r, c] * Hz[idx[b], c]
            S[a, b] = acc
        S[a, a] += Rd[idx[a]]
    return _solve_quadratic_form(S, nu)


@numba.njit(cache=True, error_model="numpy")  # IEEE division, as solve_in_place
def _gate(Hz: Any, Pp: Any, Rd: Any, nu_pred: Any, idx: Any, threshold: float,
          rejections: Any, max_rejections: int) -> tuple[Any, bool]:
    """Which channels fail the gate, and whether the model (not a sensor) is wrong."""
    outlier = np.zeros(nu_pred.shape[0], dtype=np.bool_)
    n_out = 0
    again = False
    for a in range(idx.shape[0]):
        i = idx[a]
        if nu_pred[i] * nu_pred[i] / (_quad(Hz[i], Pp) + Rd[i]) > threshold:
            outlier[i] = True
            n_out += 1
            again = again or rejections[i] >= max_rejections
    return outlier, n_out >= 2 or again


@numba.njit(cache=True)
def _widen(Pp: Any, G: Any, dt: float, push_var: float) -> None:
    """Add an impulse G (per N·s) of variance push_var that came some time in the last
    period: the velocities jumped, the positions moved by up to G·dt."""
    mid = G.copy()
    mid[0], mid[2] = 0.5 * dt * G[1], 0.5 * dt * G[3]
    n = Pp.shape[0]
    for r in range(n):
        for c in range(n):
            both = mid[r] * mid[c]
            if (r == 0 or r == 2) and (c == 0 or c == 2):
                both += mid[r] * mid[c]  # the unknown moment within the period
            Pp[r, c] += both * push_var


@numba.njit(cache=True, error_model="numpy")  # IEEE division, as solve_in_place
def _sequential_update(z: Any, z_pred: Any, Pp: Any, Hz: Any, nu_pred: Any, Rd: Any,
                       idx: Any, outlier: Any) -> Any:
    """Scalar Joseph updates channel by channel, linearised about the prediction."""
    n = z.shape[0]
    for a in range(idx.shape[0]):
        i = idx[a]
        if outlier[i]:
            continue
        hi = Hz[i]
        nu_i = nu_pred[i]
        for r in range(n):
            nu_i -= hi[r] * (z[r] - z_pred[r])
        K = _matvec(Pp, hi)
        S_i = _quad(hi, Pp) + Rd[i]
        for r in range(n):
            K[r] /= S_i
        for r in range(n):
            z[r] += K[r] * nu_i
        IKH = np.eye(n)
        for r in range(n):
            for c in range(n):
                IKH[r, c] -= K[r] * hi[c]
        Pp = _sandwich(IKH, Pp)
        for r in range(n):
            for c in range(n):
                Pp[r, c] += K[r] * K[c] * Rd[i]
    return Pp


@numba.njit(cache=True)
def ekf_step(prm: Any, z: Any, P: Any, y: Any, u: float, dt: float, Q: Any, Rd: Any,
             threshold: float, max_rejections: int, push_var: float, rejections: Any,
             repeats: Any, previous: Any, stuck_mask: Any, stuck_samples: int,
             innovation: Any, counts: Any) -> float:
    """One predict + update; z, P and the bookkeeping arrays change in place. Returns the
    joint NIS (nan when no channel was usable); counts[3, 1] counts the times P lost
    positive definiteness and was repaired (its diagonal raised until it is again)."""
    Fz = model_F(z, u, dt, prm)
    z_pred = model_f(z, u, dt, prm)
    Pp = _sandwich(Fz, P)
    _add_into(Pp, Q)
    Hz = model_H(z_pred, u, prm)
    nu_pred = model_h(z_pred, u, prm)
    for i in range(y.shape[0]):
        nu_pred[i] = y[i] - nu_pred[i]
    idx = _usable(y, previous, repeats, stuck_mask, stuck_samples, counts)
    nis = _joint_nis(Hz, Pp, Rd, nu_pred, idx)
    outlier, model_wrong = _gate(Hz, Pp, Rd, nu_pred, idx, threshold, rejections,
                                 max_rejections)
    if model_wrong:
        _widen(Pp, model_impulse(z_pred, prm), dt, push_var)
        counts[3, 0] += 1
        for i in range(y.shape[0]):
            outlier[i] = False
    used = np.zeros(y.shape[0], dtype=np.bool_)
    for a in range(idx.shape[0]):
        used[idx[a]] = True
    for i in range(y.shape[0]):
        innovation[i] = nu_pred[i] if used[i] and not outlier[i] else math.nan
        if outlier[i]:
            rejections[i] += 1
            counts[1, i] += 1
        elif used[i]:
            rejections[i] = 0
    for i in range(z.shape[0]):
        z[i] = z_pred[i]
    _copy_into(P, _sequential_update(z, z_pred, Pp, Hz, nu_pred, Rd, idx, outlier))
    if not _is_positive_definite(P):  # add to the diagonal until it is again
        counts[3, 1] += 1
        bump = 1e-12
        for i in range(P.shape[0]):
            bump = max(bump, 1e-12 * P[i, i])
        for _ in range(40):  # a non-finite P can never be repaired: give up on it
            finite = True
            for i in range(P.shape[0]):
                finite = finite and math.isfinite(P[i, i])
            if not finite or _is_positive_definite(P):
                break
            for i in range(P.shape[0]):
                P[i, i] += bump
            bump *= 10.0
    return nis
