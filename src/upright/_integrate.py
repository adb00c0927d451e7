"""The compiled physics: fixed-step RK4 on a batch of robots under a held command.

A plant supplies its acceleration function ``accel(p, v, θ, θ̇, F, Q_x, Q_θ) -> (ẍ, θ̈)`` (plain
Python over floats or arrays, e.g. :func:`~upright.plants.robot.cartpole_accel`); numba compiles
that same function into the integrators here, so the simulator and ``Robot.dynamics`` share one
source of physics. Kernels compile on first use in a process (a second or two); numba's disk
cache cannot hold them, because each is a closure over its plant's function.

Disturbances are passed as small tables (DESIGN.md's generalised forces):

- forces ``f_on (nF, 2)`` [start, end) in s, ``f_mag (nF, B)`` N, ``f_arm (nF, B)`` m: on the
  substeps that begin inside [start, end), Q_x += P and Q_θ −= P·h·cos θ;
- torques ``q_on (nT, 2)``, ``q_mag (nT, B)`` N·m: Q_θ += τ;
- impulses ``j_at (nJ,)`` physics index g, ``j_mag (nJ, B)`` N·s, ``j_arm (nJ, B)`` m: before
  substep g the velocities jump by M(θ)⁻¹(J, −J h cos θ). Because ẍ, θ̈ = M⁻¹(Q − C − G) is linear
  in Q, that jump is accel(…, J, −J h cos θ) − accel(…, 0, 0): no mass matrix needed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import cache
from typing import Any

import numba
import numpy as np

__all__ = ["FELL", "NONFINITE", "OK", "Kernels", "kernels"]

OK, FELL, NONFINITE = 0, 1, 2
"""Status codes of one robot in the batch."""


class Kernels:
    """The compiled pieces for one plant: ``advance`` (one tick, serial and parallel) and
    ``feedback`` (a whole run under u = u_eq − K(x − x_ref), serial and parallel)."""

    def __init__(self, accel: Callable[..., tuple[Any, Any]],
                 drive: Callable[..., float] | None = None) -> None:
        accel_c = numba.njit(inline="always")(accel)
        drive_c = numba.njit(inline="always")(drive or pass_through)
        self.accel = numba.njit(accel)  # callable from Python on floats: (ẍ, θ̈)
        self.drive = numba.njit(drive or pass_through)  # (q, u, v, θ, θ̇) -> the plant's input

        @numba.njit(inline="always")
        def substeps(p: Any, s: Any, held: float, g0: int, g1: int, h: float, floor: float,
                     i: int, dist: Any, rec: Any, q: Any) -> tuple[int, int]:
            """Advance robot i's state s (4,) in place over physics steps g0 … g1−1 under the
            held command, which the actuator's drive law turns into the plant's input at every
            RK4 stage (a static limit: the command itself; a DC motor: its torque at that
            stage's speed).

            Returns (status, g) with g the step at which it stopped (FELL/NONFINITE)."""
            f_on, f_mag, f_arm, q_on, q_mag, j_at, j_mag, j_arm = dist
            x, v, th, om = s[0], s[1], s[2], s[3]
            record = rec.shape[1] > 1
            for g in range(g0, g1):
                for n in range(j_at.shape[0]):
                    if j_at[n] == g:
                        J = j_mag[n, i]
                        c = math.cos(th)
                        f = drive_c(q, held, v, th, om)
                        a0, b0 = accel_c(p, v, th, om, f, 0.0, 0.0)
                        aj, bj = accel_c(p, v, th, om, f, J, -J * j_arm[n, i] * c)
                        v += aj - a0
                        om += bj - b0
                        if record:
                            rec[i, g, 1] = v
                            rec[i, g, 3] = om
                t = g * h
                qx = 0.0
                qh = 0.0
                tau = 0.0
                for n in range(f_on.shape[0]):
                    if f_on[n, 0] <= t < f_on[n, 1]:
                        qx += f_mag[n, i]
                        qh += f_mag[n, i] * f_arm[n, i]
                for n in range(q_on.shape[0]):
                    if q_on[n, 0] <= t < q_on[n, 1]:
                        tau += q_mag[n, i]
                f1 = drive_c(q, held, v, th, om)
                a1, b1 = accel_c(p, v, th, om, f1, qx, tau - qh * math.cos(th))
                v2, th2, om2 = v + 0.5 * h * a1, th + 0.5 * h * om, om + 0.5 * h * b1
                f2 = drive_c(q, held, v2, th2, om2)
                a2, b2 = accel_c(p, v2, th2, om2, f2, qx, tau - qh * math.cos(th2))
                v3, th3, om3 = v + 0.5 * h * a2, th + 0.5 * h * om2, om + 0.5 * h * b2
                f3 = drive_c(q, held, v3, th3, om3)
                a3, b3 = accel_c(p, v3, th3, om3, f3, qx, tau - qh * math.cos(th3))
                v4, th4, om4 = v + h * a3, th + h * om3, om + h * b3
                f4 = drive_c(q, held, v4, th4, om4)
                a4, b4 = accel_c(p, v4, th4, om4, f4, qx, tau - qh * math.cos(th4))
                x = x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
                th = th + h / 6.0 * (om + 2.0 * om2 + 2.0 * om3 + om4)
                v = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
                om = om + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                if not (math.isfinite(x) and math.isfinite(v) and math.isfinite(th)
                        and math.isfinite(om)):
                    return NONFINITE, g
                s[0], s[1], s[2], s[3] = x, v, th, om
                if record:
                    rec[i, g + 1, 0] = x
                    rec[i, g + 1, 1] = v
                    rec[i, g + 1, 2] = th
                    rec[i, g + 1, 3] = om
                if abs(th) >= floor:
                    return FELL, g
            return OK, g1

        def advance(P: Any, X: Any, F: Any, g0: int, S: int, h: float, floor: float,
                    alive: Any, status: Any, event: Any, dist: Any, rec: Any, q: Any) -> None:
            """One tick for every live robot: physics steps g0 … g0+S−1 under held command F."""
            for i in numba.prange(X.shape[0]):
                if alive[i]:
                    code, g = substeps(P[i], X[i], F[i], g0, g0 + S, h, floor, i, dist, rec, q)
                    if code != OK:
                        alive[i] = False
                        status[i] = code
                        event[i] = g

        def feedback(P: Any, X: Any, K: Any, offset: float, lo: float, hi: float,
                     N: int, S: int, h: float, floor: float, delay: int, alive: Any,
                     status: Any, event: Any, dist: Any, rec: Any, u_rec: Any, xhat_rec: Any,
                     ucmd_rec: Any, uheld_rec: Any, q: Any) -> None:
            """A whole run of each robot under u = offset − K x (offset = u_eq + K x_ref, as
            StateFeedback computes it), clipped to [lo, hi], delayed by ``delay`` ticks: the
            same steps as the Python loop, compiled."""
            keep_ticks = xhat_rec.shape[1] > 0
            record = rec.shape[1] > 1
            for i in numba.prange(X.shape[0]):
                queue = np.zeros(delay + 1)
                s = X[i]
                for k in range(N):
                    acc = 0.0  # the sum in StateFeedback.step's order
                    for n in range(4):
                        acc += s[n] * K[n]
                    u = offset - acc
                    if not math.isfinite(u):
                        alive[i] = False
                        status[i] = NONFINITE
                        event[i] = -1 - k
                        break
                    queue[k % (delay + 1)] = u
                    held = queue[(k + 1) % (delay + 1)] if k >= delay else 0.0  # u_{k−delay}
                    applied = min(max(held, lo), hi)
                    if keep_ticks:
                        for n in range(4):
                            xhat_rec[i, k, n] = s[n]
                        ucmd_rec[i, k, 0] = u
                        uheld_rec[i, k, 0] = applied
                    if record:
                        for g in range(k * S, (k + 1) * S):
                            u_rec[i, g, 0] = applied
                    code, g = substeps(P[i], s, applied, k * S, (k + 1) * S, h, floor, i,
                                       dist, rec, q)
                    if k % 1000 == 999:  # subnormal floats slow everything (DESIGN.md)
                        for n in range(4):
                            if abs(s[n]) < 1e-300:
                                s[n] = 0.0
                    if code != OK:
                        alive[i] = False
                        status[i] = code
                        event[i] = g
                        break

        self.substeps = substeps  # for the other compiled loops (the full-stack one)
        self.advance = numba.njit(parallel=False, nogil=True)(advance)
        self.advance_parallel = numba.njit(parallel=True, nogil=True)(advance)
        self.feedback = numba.njit(parallel=False, nogil=True)(feedback)
        self.feedback_parallel = numba.njit(parallel=True, nogil=True)(feedback)


def pass_through(q: Any, u: float, v: float, theta: float, omega: float) -> float:
    """The drive law of a static actuator: the held command is the plant's input."""
    return u


@cache
def kernels(accel: Callable[..., tuple[Any, Any]],
            drive: Callable[..., float] | None = None) -> Kernels:
    """The kernels for a plant's ``accel`` and an actuator's drive law (numba compiles each on
    its first call)."""
    return Kernels(accel, drive)


def flush_subnormal(X: np.ndarray) -> None:
    """Set subnormal state entries to 0 (they slow the arithmetic by 2–30×; DESIGN.md)."""
    tiny = np.abs(X) < 1e-300
    if tiny.any():
        X[tiny] = 0.0
