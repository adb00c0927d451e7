"""The compiled engine's batch: B robots on the true state under a controller (state
feedback, PID, cascade; through the PWM mapper and the safety layer) and a static limit, each
robot's whole run in the kernel for its plant's and drive law's kinds (:func:`_by_kinds`),
with the control tick of :mod:`upright.sim._compiled`. Held to the reference tick bit for
bit by the engines' tests."""

from __future__ import annotations

import functools
import math
from typing import Any

import numba
import numpy as np

from upright._codes import CARTPOLE, NONFINITE, OK, PASS, STATE_FEEDBACK
from upright._specialise import specialised
from upright.plants.integrate import DRIVE_NAMES, FELL, KIND_NAMES, _substeps, rk4_step
from upright.sim._compiled import (
    control_tick,
    controller_arrays,
    keep_wrapper_state,
    made,
    wrapper_arrays,
)
from upright.sim.plant import PARALLEL_FROM

__all__ = ["plain", "run_feedback"]

PK, DK = CARTPOLE, PASS  # the kinds: constants in each copy _by_kinds makes
one: Any = None  # the copies' own _feedback_one


def _feedback_one(P: Any, X: Any, ctl: Any, lo: float, hi: float, N: int, S: int, dt: float,
                  floor: float, delay: int, alive: Any, status: Any, event: Any, dist: Any,
                  rec: Any, u_rec: Any, xhat_rec: Any, ucmd_rec: Any, uheld_rec: Any, q: Any,
                  ref: Any, i: int) -> None:
    """Robot i's whole run, for the plant kind PK and the drive law DK of its kernel
    (:func:`_by_kinds`: constants, so its hot loop has no branch on them)."""
    h = dt / S
    ck, cp, CS, CS0, wk, wp, ws, ev, nev = ctl
    cs = CS[i]
    keep_ticks = xhat_rec.shape[1] > 0
    record = rec.shape[1] > 1
    queue = np.zeros(delay + 1)
    s = X[i]
    has_r = ref.shape[0] > 0
    no_r = np.zeros(0)
    for k in range(N):
        if wk == 0 and ck == STATE_FEEDBACK and not has_r:  # the batch's common case
            acc = 0.0
            for n in range(4):
                acc += s[n] * cp[1 + n]
            u = cp[0] - acc
        else:
            r = ref[k] if has_r else no_r
            u = control_tick(wk, wp, ws, CS0[i], ev, nev, ck, cp, cs, s, r, dt, lo, hi)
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
        code, g = _substeps(PK, DK, P[i], s, applied, k * S, (k + 1) * S, h, floor, i, dist,
                            rec, q)
        if k % 1000 == 999:  # subnormal floats slow everything (DESIGN.md)
            for n in range(4):
                if abs(s[n]) < 1e-300:
                    s[n] = 0.0
        if code != OK:
            alive[i] = False
            status[i] = code
            event[i] = g
            break


@numba.njit(cache=True, inline="always")
def _plain(pk: int, dk: int, p: Any, s: Any, cp: Any, lo: float, hi: float, N: int, S: int,
           h: float, floor: float, delay: int, queue: Any, q: Any) -> tuple[int, int]:
    """The batch's common case, u = u0 − Kx on the true state with no wrapper, reference,
    disturbance or record: :func:`_substeps`' RK4 step (:func:`rk4_step`, unforced: its
    generalised forces are then 0.0, which it computes as 0.0 too), with the state in locals
    and no table looked at in the loop; pk and dk the caller's kinds (its copy's constants). Returns
    (status, the tick or substep it stopped at)."""
    x, v, th, om = s[0], s[1], s[2], s[3]
    u0, k0, k1, k2, k3 = cp[0], cp[1], cp[2], cp[3], cp[4]
    code, at = OK, 0
    for k in range(N):
        acc = 0.0
        acc += x * k0
        acc += v * k1
        acc += th * k2
        acc += om * k3
        u = u0 - acc
        if not math.isfinite(u):
            code, at = NONFINITE, -1 - k
            break
        queue[k % (delay + 1)] = u
        held = queue[(k + 1) % (delay + 1)] if k >= delay else 0.0  # u_{k−delay}
        f = min(max(held, lo), hi)
        for g in range(k * S, (k + 1) * S):
            nx, nv, nth, nom = rk4_step(pk, dk, p, q, f, x, v, th, om, h, 0.0, 0.0, 0.0, False)
            if not (math.isfinite(nx) and math.isfinite(nv) and math.isfinite(nth)
                    and math.isfinite(nom)):
                code, at = NONFINITE, g  # the state stays the last finite one
                break
            x, v, th, om = nx, nv, nth, nom
            if abs(th) >= floor:
                code, at = FELL, g
                break
        if k % 1000 == 999:  # subnormal floats slow everything (DESIGN.md)
            x = 0.0 if abs(x) < 1e-300 else x
            v = 0.0 if abs(v) < 1e-300 else v
            th = 0.0 if abs(th) < 1e-300 else th
            om = 0.0 if abs(om) < 1e-300 else om
        if code != OK:
            break
    s[0], s[1], s[2], s[3] = x, v, th, om
    return code, at


def _plain_one(P: Any, X: Any, ctl: Any, lo: float, hi: float, N: int, S: int, dt: float,
               floor: float, delay: int, alive: Any, status: Any, event: Any, dist: Any,
               rec: Any, u_rec: Any, xhat_rec: Any, ucmd_rec: Any, uheld_rec: Any, q: Any,
               ref: Any, i: int) -> None:
    """Robot i's whole run in the batch's common case (:func:`plain`), with the signature
    of :func:`_feedback_one`."""
    cp = ctl[1]
    code, at = _plain(PK, DK, P[i], X[i], cp, lo, hi, N, S, dt / S, floor, delay,
                      np.zeros(delay + 1), q)
    if code != OK:
        alive[i] = False
        status[i] = code
        event[i] = at


def plain(wk: int, ck: int, dist: Any, rec: Any, xhat_rec: Any, ref: Any) -> bool:
    """Whether a batch is the common case :func:`_plain` runs: bare state feedback, no
    reference, no disturbance and no record."""
    return bool(wk == 0 and ck == STATE_FEEDBACK and ref.shape[0] == 0
                and xhat_rec.shape[1] == 0 and rec.shape[1] <= 1 and dist[0].shape[0] == 0
                and dist[3].shape[0] == 0 and dist[5].shape[0] == 0)


def _feedback(P: Any, X: Any, ctl: Any, lo: float, hi: float, N: int, S: int, dt: float,
              floor: float, delay: int, alive: Any, status: Any, event: Any, dist: Any,
              rec: Any, u_rec: Any, xhat_rec: Any, ucmd_rec: Any, uheld_rec: Any, q: Any,
              ref: Any) -> None:
    """A whole run of each robot under the controller (:func:`control_step`) on the true
    state, its command clipped to [lo, hi] and delayed by ``delay`` ticks: the steps of the
    reference tick without sensors, compiled."""
    for i in range(X.shape[0]):
        one(P, X, ctl, lo, hi, N, S, dt, floor, delay, alive, status, event, dist, rec, u_rec,
            xhat_rec, ucmd_rec, uheld_rec, q, ref, i)


def _feedback_parallel(P: Any, X: Any, ctl: Any, lo: float, hi: float, N: int, S: int,
                       dt: float, floor: float, delay: int, alive: Any, status: Any,
                       event: Any, dist: Any, rec: Any, u_rec: Any, xhat_rec: Any,
                       ucmd_rec: Any, uheld_rec: Any, q: Any, ref: Any) -> None:
    """:func:`_feedback` with the robots spread over the cores."""
    for i in numba.prange(X.shape[0]):
        one(P, X, ctl, lo, hi, N, S, dt, floor, delay, alive, status, event, dist, rec, u_rec,
            xhat_rec, ucmd_rec, uheld_rec, q, ref, i)


@functools.cache
def _by_kinds(pk: int, dk: int, parallel: bool, common: bool = False) -> Any:
    """The batch kernel for plant kind pk and drive law dk (``common``: of the common case,
    :func:`plain`), compiled on first use: the kinds are constants in its copy of the physics,
    and a process compiles only the copy it runs (compiling all four in one kernel was 23 s of
    a cold ``upright demo``; the common case in the general kernel, 1.0-1.3 s more of its
    compile)."""
    suffix = f"{KIND_NAMES[pk]}_{DRIVE_NAMES[dk]}" + ("_plain" if common else "")
    body_one = _plain_one if common else _feedback_one
    one = made(numba.njit(cache=True)(
        specialised(body_one, f"{body_one.__name__}_{suffix}", PK=pk, DK=dk)))
    body = _feedback_parallel if parallel else _feedback
    kernel = specialised(body, f"{body.__name__}_{suffix}", one=one)
    return made(numba.njit(cache=True, nogil=True, parallel=parallel)(kernel))


def run_feedback(plant: Any, controller: Any, bounds: Any, N: int, delay: int, u_rec: Any,
                 xhat_rec: Any, ucmd_rec: Any, uheld_rec: Any, ref: Any) -> None:
    """The compiled loop of B robots on the true state (:func:`_feedback`), through the
    controller's wrappers; their end state handed back to the Python objects."""
    wk, wp, ws, ev, nev, inner = wrapper_arrays(controller, plant.battery_voltage(), N)
    ck, cp, CS = controller_arrays(inner, plant.B)
    run = _by_kinds(plant.pk, plant.dk, plant.B >= PARALLEL_FROM,
                    plain(wk, ck, plant.dist, plant.rec, xhat_rec, ref))
    run(plant.P, plant.X, (ck, cp, CS, CS.copy(), wk, wp, ws, ev, nev),
        float(bounds.lower[0]), float(bounds.upper[0]), N, plant.S, plant.dt, plant.floor,
        delay, plant.alive, plant.status, plant.event, plant.dist, plant.rec, u_rec, xhat_rec,
        ucmd_rec, uheld_rec, plant.q, ref)
    keep_wrapper_state(controller, plant.battery_voltage(), ws, ev, nev)
