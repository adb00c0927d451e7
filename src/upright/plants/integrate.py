"""The compiled physics: fixed-step RK4 on a batch of robots under a held command.

Every function here is a module-level numba function cached on disk (``cache=True``): a second
process loads the machine code instead of compiling it. A plant is named by an integer kind
(:data:`CARTPOLE`, :data:`WHEELED`: the plant class's ``kernel_kind``) and its parameter vector
``p``; an actuator's drive law by :data:`PASS` (the held command is the plant's input) or
:data:`MOTOR` (DC motors on a battery, :func:`~upright.actuate.motors.motor_torque`) and its vector
``q``. :func:`plant_accel` calls the plant's own ``accel`` (the function ``Robot.dynamics``
evaluates on arrays), compiled: the simulator, the EKF and the plant share one source of
physics.

Disturbances are passed as small tables (DESIGN.md's generalised forces):

- forces ``f_on (nF, 2)`` [start, end) in s, ``f_mag (nF, B)`` N, ``f_arm (nF, B)`` m: on the
  substeps that begin inside [start, end), Q_x += P and Q_θ −= P·h·cos θ;
- torques ``q_on (nT, 2)``, ``q_mag (nT, B)`` N·m: Q_θ += τ;
- impulses ``j_at (nJ,)`` physics index g, ``j_mag (nJ, B)`` N·s, ``j_arm (nJ, B)`` m: before
  substep g the velocities jump by M(θ)⁻¹(J, −J h cos θ). Because ẍ, θ̈ = M⁻¹(Q − C − G) is linear
  in Q, that jump is accel(…, J, −J h cos θ) − accel(…, 0, 0): no mass matrix needed.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

import upright._cache  # noqa: F401  (numba's stamps: before the kernels below)
from upright._codes import (
    CARTPOLE,
    DIFFDRIVE,
    DRIVE_LAWS,
    FELL,
    MOTOR,
    NONFINITE,
    OK,
    PASS,
    WHEELED,
)
from upright._specialise import specialised
from upright.actuate.motors import motor_torque, motor_torques
from upright.plants.diffdrive import turn_forces, yaw_accel
from upright.plants.robot import cartpole_accel, cartpole_jacobian
from upright.plants.wheeled import wheeled_accel, wheeled_jacobian

__all__ = ["CARTPOLE", "DIFFDRIVE", "FELL", "MOTOR", "NONFINITE", "OK", "PASS", "WHEELED",
           "accel_now", "advance", "advance_diffdrive", "advance_parallel", "drive_input",
           "flush_subnormal", "generalised_forces", "plant_accel", "plant_jacobian", "rk4_step",
           "substeps"]

_motor_torque = numba.njit(cache=True)(motor_torque)
_motor_torques = numba.njit(cache=True)(motor_torques)
_cartpole_accel = numba.njit(cache=True)(cartpole_accel)
_wheeled_accel = numba.njit(cache=True)(wheeled_accel)
_cartpole_jacobian = numba.njit(cache=True)(cartpole_jacobian)
_wheeled_jacobian = numba.njit(cache=True)(wheeled_jacobian)
_turn_forces = numba.njit(cache=True)(turn_forces)
_yaw_accel = numba.njit(cache=True)(yaw_accel)


@numba.njit(cache=True, inline="always")
def _diffdrive_accel(p: Any, yp: Any, v: float, th: float, om: float, r_: float, tl: float,
                     tr: float, Qx: float, Qth: float, Qpsi: float) -> tuple[float, float, float]:
    """:func:`upright.plants.diffdrive.diffdrive_accel`, composed of the compiled parts."""
    qx, qt = _turn_forces(p, yp, th, r_)
    xdd, thdd = _wheeled_accel(p, v, th, om, tl + tr, Qx + qx, Qth + qt)
    return xdd, thdd, _yaw_accel(p, yp, v, th, om, r_, tl, tr, Qpsi)


@numba.njit(cache=True, inline="always")
def plant_accel(kind: int, p: Any, v: float, th: float, om: float, u: float, Qx: float,
                Qth: float) -> tuple[float, float]:
    """(ẍ, θ̈) of plant ``kind`` with parameters p under input u and generalised forces."""
    if kind == WHEELED:
        return _wheeled_accel(p, v, th, om, u, Qx, Qth)
    return _cartpole_accel(p, v, th, om, u, Qx, Qth)


@numba.njit(cache=True)
def plant_jacobian(kind: int, p: Any, v: float, th: float, om: float, u: float, A: Any,
                   B: Any) -> None:
    """∂f/∂x into A (4 × 4), ∂f/∂u into B (4 × 1), in closed form."""
    if kind == WHEELED:
        _wheeled_jacobian(p, v, th, om, u, A, B)
    else:
        _cartpole_jacobian(p, v, th, om, u, A, B)


MADE: dict[str, Any] = {}  # the kernels the factories below compiled, by name
KIND_NAMES = {CARTPOLE: "cartpole", WHEELED: "wheeled"}
DRIVE_NAMES = {kind: row[0] for kind, row in DRIVE_LAWS.items()}
"""The kinds' words in the names of their compiled copies (numba's cache tells copies apart
by name)."""
kind_accel: Any = None  # each copy of the two below calls its own kind's (for_kind)
kind_jacobian: Any = None


def _one_kind_accel(kind: int, p: Any, v: float, th: float, om: float, u: float, Qx: float,
                    Qth: float) -> tuple[float, float]:
    """:func:`plant_accel` for the one plant kind of its copy (``kind`` ignored)."""
    return kind_accel(p, v, th, om, u, Qx, Qth)  # type: ignore[no-any-return]  # a copy's


def _one_kind_jacobian(kind: int, p: Any, v: float, th: float, om: float, u: float, A: Any,
                       B: Any) -> None:
    """:func:`plant_jacobian` for the one plant kind of its copy (``kind`` ignored)."""
    kind_jacobian(p, v, th, om, u, A, B)


@functools.cache
def for_kind(kind: int) -> tuple[Any, Any]:
    """(plant_accel, plant_jacobian) for plant ``kind`` alone, with their signatures (the kind
    argument ignored): a kernel that runs one kind compiles one kind's physics (−1: the two,
    chosen at run time)."""
    if kind < 0:
        return plant_accel, plant_jacobian
    name = KIND_NAMES[kind]
    wheeled = kind == WHEELED
    accel = numba.njit(cache=True, inline="always")(specialised(
        _one_kind_accel, f"plant_accel_{name}",
        kind_accel=_wheeled_accel if wheeled else _cartpole_accel))
    jacobian = numba.njit(cache=True)(specialised(
        _one_kind_jacobian, f"plant_jacobian_{name}",
        kind_jacobian=_wheeled_jacobian if wheeled else _cartpole_jacobian))
    for kernel in (accel, jacobian):
        MADE[kernel.py_func.__name__] = kernel
    return accel, jacobian


@numba.njit(cache=True, inline="always")
def drive_input(kind: int, q: Any, u: float, v: float, th: float, om: float) -> float:
    """The plant's input under the held command u at this state: u itself (PASS), or the
    wheels' torque of DC motors at duty u and the wheels' speed relative to the body (MOTOR;
    q[9] is the wheel radius)."""
    if kind == MOTOR:
        return _motor_torque(q, u, v / q[9] + om)
    return u


@numba.njit(cache=True, inline="always")
def generalised_forces(dist: Any, i: int, t: float) -> tuple[float, float, float]:
    """(ΣP, Στ, ΣP·h) of the constant forces and torques acting on robot i at time t: its
    generalised forces at tilt θ are Q_x = ΣP, Q_θ = Στ − ΣP·h·cos θ. The one generalised-force
    function of the integrator, the sensor model and the runtime."""
    f_on, f_mag, f_arm, q_on, q_mag = dist[0], dist[1], dist[2], dist[3], dist[4]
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
    return qx, tau, qh


@numba.njit(cache=True, inline="always")
def _rates(pk: int, dk: int, p: Any, q: Any, held: float, v: float, th: float, om: float,
           qx: float, tau: float, qh: float) -> tuple[float, float]:
    f = drive_input(dk, q, held, v, th, om)
    return plant_accel(pk, p, v, th, om, f, qx, tau - qh * math.cos(th))


@numba.njit(cache=True, inline="always")
def accel_now(pk: int, dk: int, p: Any, q: Any, held: float, s: Any, dist: Any, i: int,
              t: float) -> tuple[float, float]:
    """(ẍ, θ̈) of robot i at state s and time t under the held command and the constant
    forces acting then: what its IMU feels at a tick."""
    qx, tau, qh = generalised_forces(dist, i, t)
    return _rates(pk, dk, p, q, held, s[1], s[2], s[3], qx, tau, qh)


@numba.njit(cache=True, inline="always")
def _stage(pk: int, dk: int, p: Any, q: Any, held: float, v: float, th: float, om: float,
           qx: float, tau: float, qh: float, forced: bool) -> tuple[float, float]:
    """(ẍ, θ̈) at one RK4 stage; without ``forced`` (a constant at each call site) the
    generalised forces are 0.0, taken as 0.0 rather than computed (no cos θ)."""
    if forced:
        return _rates(pk, dk, p, q, held, v, th, om, qx, tau, qh)
    return plant_accel(pk, p, v, th, om, drive_input(dk, q, held, v, th, om), 0.0, 0.0)


@numba.njit(cache=True, inline="always")
def rk4_step(pk: int, dk: int, p: Any, q: Any, held: float, x: float, v: float, th: float,
             om: float, h: float, qx: float, tau: float, qh: float,
             forced: bool) -> tuple[float, float, float, float]:
    """One RK4 step of h under the held command and the generalised forces (``forced``; else
    none): the new (x, ẋ, θ, θ̇). The one RK4 of every compiled loop."""
    a1, b1 = _stage(pk, dk, p, q, held, v, th, om, qx, tau, qh, forced)
    v2, th2, om2 = v + 0.5 * h * a1, th + 0.5 * h * om, om + 0.5 * h * b1
    a2, b2 = _stage(pk, dk, p, q, held, v2, th2, om2, qx, tau, qh, forced)
    v3, th3, om3 = v + 0.5 * h * a2, th + 0.5 * h * om2, om + 0.5 * h * b2
    a3, b3 = _stage(pk, dk, p, q, held, v3, th3, om3, qx, tau, qh, forced)
    v4, th4, om4 = v + h * a3, th + h * om3, om + h * b3
    a4, b4 = _stage(pk, dk, p, q, held, v4, th4, om4, qx, tau, qh, forced)
    return (x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4),
            v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            th + h / 6.0 * (om + 2.0 * om2 + 2.0 * om3 + om4),
            om + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4))


@numba.njit(cache=True, inline="always")
def substeps(pk: int, dk: int, p: Any, s: Any, held: float, g0: int, g1: int, h: float,
             floor: float, i: int, dist: Any, rec: Any, q: Any) -> tuple[int, int]:
    """Advance robot i's state s (4,) in place over physics steps g0 … g1−1 under the held
    command (:func:`_substeps`), with the plant's and the drive law's kinds made constants
    (the innermost loop then has no branch on them: 1.7× faster).

    Each of the four is its own compiled function, called (not inlined): every kernel that
    advances the plant shares them, so a process compiles the physics once per signature
    rather than once in every kernel (inlined, the physics was most of a cold start). This
    branch itself is inlined: one call a tick, not two."""
    if pk == CARTPOLE:
        if dk == PASS:
            return _cartpole_pass(p, s, held, g0, g1, h, floor, i, dist, rec, q)
        return _cartpole_motor(p, s, held, g0, g1, h, floor, i, dist, rec, q)
    if dk == PASS:
        return _wheeled_pass(p, s, held, g0, g1, h, floor, i, dist, rec, q)
    return _wheeled_motor(p, s, held, g0, g1, h, floor, i, dist, rec, q)


@numba.njit(cache=True, inline="always")
def _substeps(pk: int, dk: int, p: Any, s: Any, held: float, g0: int, g1: int, h: float,
              floor: float, i: int, dist: Any, rec: Any, q: Any) -> tuple[int, int]:
    """Advance robot i's state s (4,) in place over physics steps g0 … g1−1 under the held
    command, which the drive law turns into the plant's input at every RK4 stage (a static
    limit: the command itself; a DC motor: its torque at that stage's speed).

    Returns (status, g) with g the step at which it stopped (FELL/NONFINITE)."""
    j_at, j_mag, j_arm = dist[5], dist[6], dist[7]
    x, v, th, om = s[0], s[1], s[2], s[3]
    record = rec.shape[1] > 1
    for g in range(g0, g1):
        for n in range(j_at.shape[0]):
            if j_at[n] == g:
                J = j_mag[n, i]
                c = math.cos(th)
                f = drive_input(dk, q, held, v, th, om)
                a0, b0 = plant_accel(pk, p, v, th, om, f, 0.0, 0.0)
                aj, bj = plant_accel(pk, p, v, th, om, f, J, -J * j_arm[n, i] * c)
                v += aj - a0
                om += bj - b0
                if record:
                    rec[i, g, 1] = v
                    rec[i, g, 3] = om
        qx, tau, qh = generalised_forces(dist, i, g * h)
        x, v, th, om = rk4_step(pk, dk, p, q, held, x, v, th, om, h, qx, tau, qh, True)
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


PK, DK = CARTPOLE, PASS  # each copy of _kinded has its own (specialised below)


def _kinded(p: Any, s: Any, held: float, g0: int, g1: int, h: float, floor: float, i: int,
            dist: Any, rec: Any, q: Any) -> tuple[int, int]:
    """:func:`_substeps` for the plant kind PK and the drive law DK of its copy."""
    return _substeps(PK, DK, p, s, held, g0, g1, h, floor, i, dist, rec, q)


def _physics(pk: int, dk: int, name: str) -> Callable[..., tuple[int, int]]:
    """:func:`_kinded` compiled for one plant kind and drive law, under its own name."""
    kernel: Callable[..., tuple[int, int]] = numba.njit(cache=True)(
        specialised(_kinded, name, PK=pk, DK=dk))
    return kernel


PHYSICS = {(pk, dk): _physics(pk, dk, f"_{KIND_NAMES[pk]}_{DRIVE_NAMES[dk]}")
           for pk in KIND_NAMES for dk in DRIVE_NAMES}
"""Each plant kind and drive law's compiled substeps, by (kind, law)."""
_cartpole_pass, _cartpole_motor = PHYSICS[CARTPOLE, PASS], PHYSICS[CARTPOLE, MOTOR]
_wheeled_pass, _wheeled_motor = PHYSICS[WHEELED, PASS], PHYSICS[WHEELED, MOTOR]


@numba.njit(cache=True)
def _advance_one(pk: int, dk: int, P: Any, X: Any, F: Any, g0: int, S: int, h: float,
                 floor: float, alive: Any, status: Any, event: Any, dist: Any, rec: Any,
                 q: Any, i: int) -> None:
    if alive[i]:
        code, g = substeps(pk, dk, P[i], X[i], F[i], g0, g0 + S, h, floor, i, dist, rec, q)
        if code != OK:
            alive[i] = False
            status[i] = code
            event[i] = g


@numba.njit(cache=True, nogil=True)
def advance(pk: int, dk: int, P: Any, X: Any, F: Any, g0: int, S: int, h: float,
            floor: float, alive: Any, status: Any, event: Any, dist: Any, rec: Any,
            q: Any) -> None:
    """One tick for every live robot: physics steps g0 … g0+S−1 under held command F."""
    for i in range(X.shape[0]):
        _advance_one(pk, dk, P, X, F, g0, S, h, floor, alive, status, event, dist, rec, q, i)


@numba.njit(cache=True, nogil=True, parallel=True)
def advance_parallel(pk: int, dk: int, P: Any, X: Any, F: Any, g0: int, S: int, h: float,
                     floor: float, alive: Any, status: Any, event: Any, dist: Any, rec: Any,
                     q: Any) -> None:
    """:func:`advance` with the robots spread over the cores."""
    for i in numba.prange(X.shape[0]):
        _advance_one(pk, dk, P, X, F, g0, S, h, floor, alive, status, event, dist, rec, q, i)


one: Any = None  # each copy of the template below has its kinds' physics (advance_for)


def _one_kind_substeps(pk: int, dk: int, p: Any, s: Any, held: float, g0: int, g1: int,
                       h: float, floor: float, i: int, dist: Any, rec: Any,
                       q: Any) -> tuple[int, int]:
    """:func:`substeps` for the one plant kind and drive law of its copy (their physics,
    ``one``; pk and dk ignored)."""
    return one(p, s, held, g0, g1, h, floor, i, dist, rec, q)  # type: ignore[no-any-return]  # the copy's physics, set per kind


@functools.cache
def advance_for(pk: int, dk: int, parallel: bool) -> Any:
    """:func:`advance` (or :func:`advance_parallel`) compiled for plant kind pk and drive law
    dk alone, on first use: copies whose ``substeps`` is that kind's physics, so the Python
    engine's tick compiles one kind's physics, not four (15 s of a machine's first run)."""
    kinds = f"{KIND_NAMES[pk]}_{DRIVE_NAMES[dk]}"
    steps = numba.njit(cache=True, inline="always")(specialised(
        _one_kind_substeps, f"substeps_{kinds}", one=PHYSICS[pk, dk]))
    robot = numba.njit(cache=True)(specialised(_advance_one.py_func, f"_advance_one_{kinds}",
                                               substeps=steps))
    body = advance_parallel if parallel else advance
    name = f"{body.py_func.__name__}_{kinds}"
    made = numba.njit(cache=True, nogil=True, parallel=parallel)(
        specialised(body.py_func, name, _advance_one=robot))
    MADE[name] = made
    return made


@numba.njit(cache=True, inline="always")
def _turning_stage(dk: int, q: Any, p: Any, yp: Any, z: Any, k: Any, step: float, ul: float,
                   ur: float, qx: float, tau: float, qh: float, out: Any, stage: Any) -> None:
    """One RK4 stage of z = [x, v, θ, θ̇, ψ, ψ̇, X, Y]: the rates at z + step·k into ``out``
    (``stage`` is scratch), under the held commands (ul, ur): the torques themselves (PASS),
    or the duties of DC motors whose torques follow from each wheel's speed relative to the
    body, (v ∓ bψ̇)/r + θ̇ (MOTOR; q[9] is the wheel radius, yp[2] = b/r)."""
    for j in range(8):
        stage[j] = z[j] + step * k[j]
    tl, tr = ul, ur
    if dk == MOTOR:
        spin = stage[1] / q[9] + stage[3]
        tl, tr = _motor_torques(q, ul, ur, spin - yp[2] * stage[5], spin + yp[2] * stage[5])
    a, b, c = _diffdrive_accel(p, yp, stage[1], stage[2], stage[3], stage[5], tl, tr, qx,
                               tau - qh * math.cos(stage[2]), 0.0)
    out[0], out[1], out[2], out[3], out[4], out[5] = stage[1], a, stage[3], b, stage[5], c
    out[6] = stage[1] * math.cos(stage[4])
    out[7] = stage[1] * math.sin(stage[4])


@numba.njit(cache=True)
def _turning_substeps(dk: int, q: Any, p: Any, yp: Any, s: Any, pose: Any, tl: float,
                      tr: float, g0: int, g1: int, h: float, floor: float, i: int, dist: Any,
                      rec: Any, prec: Any) -> tuple[int, int]:
    """:func:`_substeps` for the turning robot: its state s (6,) [x, v, θ, θ̇, ψ, ψ̇] and its
    pose (2,) [X, Y] on the floor advanced in place by RK4 under the held torques (τ_L, τ_R),
    the pose with the same stages (Ẋ = v cos ψ, Ẏ = v sin ψ). Pushes, forces and torques act
    on x and θ as on the two-wheeler (Q_ψ = 0: along the heading, at the axle's midpoint)."""
    j_at, j_mag, j_arm = dist[5], dist[6], dist[7]
    record = rec.shape[1] > 1
    z, zero = np.empty(8), np.zeros(8)
    k1, k2, k3, k4, stage = np.empty(8), np.empty(8), np.empty(8), np.empty(8), np.empty(8)
    for j in range(6):
        z[j] = s[j]
    z[6], z[7] = pose[0], pose[1]
    for g in range(g0, g1):
        for n in range(j_at.shape[0]):
            if j_at[n] == g:
                J = j_mag[n, i]
                a0, b0, _ = _diffdrive_accel(p, yp, z[1], z[2], z[3], z[5], tl, tr, 0.0, 0.0,
                                             0.0)
                aj, bj, _ = _diffdrive_accel(p, yp, z[1], z[2], z[3], z[5], tl, tr, J,
                                             -J * j_arm[n, i] * math.cos(z[2]), 0.0)
                z[1] += aj - a0
                z[3] += bj - b0
                if record:
                    rec[i, g, 1] = z[1]
                    rec[i, g, 3] = z[3]
        qx, tau, qh = generalised_forces(dist, i, g * h)
        _turning_stage(dk, q, p, yp, z, zero, 0.0, tl, tr, qx, tau, qh, k1, stage)
        _turning_stage(dk, q, p, yp, z, k1, 0.5 * h, tl, tr, qx, tau, qh, k2, stage)
        _turning_stage(dk, q, p, yp, z, k2, 0.5 * h, tl, tr, qx, tau, qh, k3, stage)
        _turning_stage(dk, q, p, yp, z, k3, h, tl, tr, qx, tau, qh, k4, stage)
        finite = True
        for j in range(8):
            z[j] = z[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            finite = finite and math.isfinite(z[j])
        if not finite:
            return NONFINITE, g
        for j in range(6):
            s[j] = z[j]
        pose[0], pose[1] = z[6], z[7]
        if record:
            for j in range(6):
                rec[i, g + 1, j] = z[j]
            prec[i, g + 1, 0], prec[i, g + 1, 1] = z[6], z[7]
        if abs(z[2]) >= floor:
            return FELL, g
    return OK, g1


@numba.njit(cache=True, nogil=True)
def advance_diffdrive(dk: int, q: Any, P: Any, YP: Any, X: Any, pose: Any, F: Any, g0: int,
                      S: int, h: float, floor: float, alive: Any, status: Any, event: Any,
                      dist: Any, rec: Any, prec: Any) -> None:
    """One tick for every live turning robot: physics steps g0 … g0+S−1 under the held
    commands F (B, 2) — torques, or the motors' duties (drive law ``dk``, parameters q);
    ``pose`` (B, 2) and its record ``prec`` (B, Np, 2) beside the state's."""
    for i in range(X.shape[0]):
        if alive[i]:
            code, g = _turning_substeps(dk, q, P[i], YP[i], X[i], pose[i], F[i, 0], F[i, 1],
                                        g0, g0 + S, h, floor, i, dist, rec, prec)
            if code != OK:
                alive[i] = False
                status[i] = code
                event[i] = g


def flush_subnormal(X: np.ndarray) -> None:
    """Set subnormal state entries to 0 (they slow the arithmetic by 2–30×; DESIGN.md)."""
    tiny = np.abs(X) < 1e-300
    if tiny.any():
        X[tiny] = 0.0
