"""The extended Kalman filter's step, compiled: one implementation for every filter model.

A model is five plain functions of (z, u, dt or nothing, prm) — f, F, h, H and impulse — that
numba compiles; :func:`ekf_kernel` closes the step over them (closures keep the call cheap:
passing functions as arguments costs ~10 µs a call). The robot's model uses the plant's own
``accel`` and closed-form Jacobian, so the EKF, the simulator and ``Robot.dynamics`` share one
source of physics.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache
from typing import Any

import numba
import numpy as np

from upright._kf import solve_in_place

__all__ = ["ekf_kernel", "linear_model_kernels", "robot_model_kernels"]

NZ = 6
ENC_NONE, ENC_MOTOR, ENC_RAIL = 0, 1, 2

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


@cache
def robot_model_kernels(accel: Callable[..., Any], jacobian: Callable[..., Any]
                        ) -> tuple[Callable[..., Any], ...]:
    """f, F, h, H, impulse of the robot with an IMU (+ encoder); prm = (p, meas, substeps) with
    meas = [imu height, g, encoder kind, wheel radius, centre-of-mass height]."""
    acc = numba.njit(accel)
    jac = numba.njit(jacobian)

    @numba.njit
    def deriv(p: Any, v: float, th: float, om: float, F: float) -> tuple[float, float]:
        return acc(p, v, th, om, F, 0.0, 0.0)  # type: ignore[no-any-return]

    @numba.njit
    def f(z: Any, u: float, dt: float, prm: Any) -> Any:
        p, _, substeps = prm
        x, v, th, om = z[0], z[1], z[2], z[3]
        h = dt / substeps
        for _ in range(substeps):
            a1, b1 = deriv(p, v, th, om, u)
            v2, th2, om2 = v + 0.5 * h * a1, th + 0.5 * h * om, om + 0.5 * h * b1
            a2, b2 = deriv(p, v2, th2, om2, u)
            v3, th3, om3 = v + 0.5 * h * a2, th + 0.5 * h * om2, om + 0.5 * h * b2
            a3, b3 = deriv(p, v3, th3, om3, u)
            v4, th4, om4 = v + h * a3, th + h * om3, om + h * b3
            a4, b4 = deriv(p, v4, th4, om4, u)
            x = x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
            th = th + h / 6.0 * (om + 2.0 * om2 + 2.0 * om3 + om4)
            v = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            om = om + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        out = np.empty(NZ)
        out[0], out[1], out[2], out[3], out[4], out[5] = x, v, th, om, z[4], 0.0
        return out

    @numba.njit
    def F(z: Any, u: float, dt: float, prm: Any) -> Any:
        p = prm[0]
        A = np.zeros((4, 4))
        B = np.zeros((4, 1))
        jac(p, z[1], z[2], z[3], u, A, B)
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

    @numba.njit
    def h(z: Any, u: float, prm: Any) -> Any:
        p, meas, _ = prm
        height, g, kind, r = meas[0], meas[1], int(meas[2]), meas[3]
        xdd, thdd = deriv(p, z[1], z[2], z[3], u + z[5])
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

    @numba.njit
    def H(z: Any, u: float, prm: Any) -> Any:
        p, meas, _ = prm
        height, g, kind, r = meas[0], meas[1], int(meas[2]), meas[3]
        force = u + z[5]
        xdd, _ = deriv(p, z[1], z[2], z[3], force)
        A = np.zeros((4, 4))
        B = np.zeros((4, 1))
        jac(p, z[1], z[2], z[3], force, A, B)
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

    @numba.njit
    def impulse(z: Any, prm: Any) -> Any:
        p, meas = prm[0], prm[1]
        l = meas[4]
        a0, b0 = acc(p, z[1], z[2], z[3], 0.0, 0.0, 0.0)
        a1, b1 = acc(p, z[1], z[2], z[3], 0.0, 1.0, -l * math.cos(z[2]))
        out = np.zeros(NZ)
        out[1], out[3] = a1 - a0, b1 - b0
        return out

    return f, F, h, H, impulse


@cache
def linear_model_kernels() -> tuple[Callable[..., Any], ...]:
    """f, F, h, H, impulse of z' = Ad z + Bd u, y = C z + D u + y0; prm = (Ad, Bd, C, D, y0)."""

    @numba.njit
    def f(z: Any, u: float, dt: float, prm: Any) -> Any:
        out = _matvec(prm[0], z)
        for i in range(out.shape[0]):
            out[i] += prm[1][i, 0] * u
        return out

    @numba.njit
    def F(z: Any, u: float, dt: float, prm: Any) -> Any:
        return prm[0].copy()

    @numba.njit
    def h(z: Any, u: float, prm: Any) -> Any:
        out = _matvec(prm[2], z)
        for i in range(out.shape[0]):
            out[i] += prm[3][i, 0] * u + prm[4][i]
        return out

    @numba.njit
    def H(z: Any, u: float, prm: Any) -> Any:
        return prm[2].copy()

    @numba.njit
    def impulse(z: Any, prm: Any) -> Any:
        return np.zeros(NZ)

    return f, F, h, H, impulse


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


@numba.njit(cache=True)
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


@numba.njit(cache=True)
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


@cache
def ekf_kernel(model: tuple[Callable[..., Any], ...]) -> Callable[..., float]:
    """The compiled EKF step over a model's five functions (see ExtendedKalmanFilter)."""
    f, F, h, H, impulse = model

    @numba.njit
    def step(prm: Any, z: Any, P: Any, y: Any, u: float, dt: float, Q: Any, Rd: Any,
             threshold: float, max_rejections: int, push_var: float, rejections: Any,
             repeats: Any, previous: Any, stuck_mask: Any, stuck_samples: int,
             innovation: Any, counts: Any) -> float:
        """One predict + update; z, P and the bookkeeping arrays change in place. Returns the
        joint NIS (nan when no channel was usable); counts[3, 1] counts the times P lost
        positive definiteness and was repaired (its diagonal raised until it is again)."""
        Fz = F(z, u, dt, prm)
        z_pred = f(z, u, dt, prm)
        Pp = _sandwich(Fz, P)
        _add_into(Pp, Q)
        Hz = H(z_pred, u, prm)
        nu_pred = h(z_pred, u, prm)
        for i in range(y.shape[0]):
            nu_pred[i] = y[i] - nu_pred[i]
        idx = _usable(y, previous, repeats, stuck_mask, stuck_samples, counts)
        nis = _joint_nis(Hz, Pp, Rd, nu_pred, idx)
        outlier, model_wrong = _gate(Hz, Pp, Rd, nu_pred, idx, threshold, rejections,
                                     max_rejections)
        if model_wrong:
            _widen(Pp, impulse(z_pred, prm), dt, push_var)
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

    return step  # type: ignore[no-any-return]
