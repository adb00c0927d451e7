"""The vector environment's step: B two-wheelers each one control period on, then sensed —
the single environment's :meth:`SimulatedPlant.actuate` and :meth:`SimulatedPlant.sense`
arithmetic for each robot (the same compiled physics, drive law and sensor kernel), robot for
robot, each at its own tick (an episode that reset is at its own start)."""

from __future__ import annotations

import functools
from typing import Any

import numba

import upright._cache  # noqa: F401  (numba's stamps: before the kernels below)
from upright._codes import CARTPOLE, NONFINITE, PASS
from upright._specialise import specialised
from upright.plants.integrate import DRIVE_NAMES, KIND_NAMES, _substeps, accel_now
from upright.sense._kernels import sample_imu_encoder
from upright.sim._compiled import made

__all__ = ["vector_step"]

PK, DK = CARTPOLE, PASS  # each copy's constants (vector_step)


def _step(P: Any, Q: Any, X: Any, F: Any, K: Any, S: int, h: float, dt: float,
          floor: float, dist: Any, rec: Any, imu: Any, imu_state: Any, normals: Any, cursor: Any,
          encoder: Any, Y: Any, status: Any) -> None:
    """Each robot i: the held duty F[i] over its tick K[i] (S RK4 substeps of the drive law
    and the plant), then its sensors at the next tick from normals[i, cursor[i]]; K and the
    cursor advance (dt: the period, as the single plant has it). status[i]: the physics'
    code (OK, FELL, NONFINITE)."""
    for i in numba.prange(X.shape[0]):
        k = K[i]
        s = X[i]
        code, _ = _substeps(PK, DK, P[i], s, F[i], k * S, (k + 1) * S, h, floor, i, dist, rec,
                            Q[i])
        if k % 1000 == 999 and k > 0:  # as the single plant flushes its subnormal floats
            for n in range(4):
                if abs(s[n]) < 1e-300:
                    s[n] = 0.0
        status[i] = code
        K[i] = k + 1
        if code == NONFINITE:
            continue
        xdd, thdd = accel_now(PK, DK, P[i], Q[i], F[i], s, dist, i, (k + 1) * dt)
        st = imu_state[i]
        sample_imu_encoder(s, xdd, thdd, imu[i, 1], imu[i, 0], st[0], st[1], st[2], st[3:12],
                           st[12], st[13], normals[i, cursor[i]], imu[i, 2], encoder[i], Y[i],
                           st[14:16])
        cursor[i] += 1


@functools.cache
def vector_step(pk: int, dk: int, parallel: bool) -> Any:
    """:func:`_step` for plant kind pk and drive law dk, compiled on first use."""
    name = f"_vector_step_{KIND_NAMES[pk]}_{DRIVE_NAMES[dk]}{'_parallel' if parallel else ''}"
    return made(numba.njit(cache=True, nogil=True, parallel=parallel)(
        specialised(_step, name, PK=pk, DK=dk)))
