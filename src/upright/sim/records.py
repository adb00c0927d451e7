"""What a run keeps: its records' arrays (every substep, the ticks, or nothing but the end),
their size checked before they are made, the Python engine's loop of ticks that fills them,
and the result made from them."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from upright._checks import FloatArray, positive
from upright._codes import FELL, NONFINITE, OK
from upright.errors import ParameterError
from upright.sim.results import SimResult
from upright.sim.tick import run_tick

__all__ = ["Record", "Records", "default_memory_limit", "python_loop", "record_bytes",
           "t_grid"]

Record = Literal["substeps", "ticks", "none"]


@dataclass(frozen=True)
class Records:
    """A run's records: the state and the held input at the record's instants (``x``, ``u``;
    the pose for the robot that turns), what the kernels write every substep (``kernel_*``:
    the records themselves with ``record="substeps"``, a one-row scratch else), and each
    tick's estimate, command and held input (``xhat``, ``ucmd``, ``uheld``: none with
    ``record="none"``)."""

    record: Record
    S: int
    turning: bool
    x: FloatArray
    u: FloatArray
    pose: FloatArray
    kernel_x: FloatArray
    kernel_u: FloatArray
    kernel_pose: FloatArray
    xhat: FloatArray
    ucmd: FloatArray
    uheld: FloatArray

    @classmethod
    def empty(cls, record: Record, B: int, N: int, S: int, n: int, m: int, X0: FloatArray,
              turning: bool) -> Records:
        """The records of B robots' N ticks of S substeps (n states, m inputs) from X0."""
        Np = {"substeps": N * S + 1, "ticks": N + 1, "none": 1}[record]
        x = np.empty((B, Np, n))
        u = np.zeros((B, Np, m))
        x[:, 0] = X0
        pose = np.zeros((B, Np, 2) if turning else (B, 0, 2))
        kept = N if record != "none" else 0
        whole = record == "substeps"
        return cls(record, S, turning, x, u, pose,
                   kernel_x=x if whole else np.empty((B, 1, n)),
                   kernel_u=u if whole else np.empty((B, 1, m)),
                   kernel_pose=pose if whole else np.empty((B, 1, 2)),
                   xhat=np.empty((B, kept, n)), ucmd=np.empty((B, kept, m)),
                   uheld=np.empty((B, kept, m)))

    def keep(self, k: int, decided: Any, X: FloatArray, pose: FloatArray) -> None:
        """Tick k's estimate, command and held input, and the state after it (``X``)."""
        if self.xhat.shape[1]:
            self.xhat[:, k] = decided.x_hat
            self.ucmd[:, k] = decided.u_cmd
            self.uheld[:, k] = decided.applied
        S = self.S
        if self.record == "substeps":
            self.u[:, k * S:(k + 1) * S] = decided.applied[:, np.newaxis, :]
        elif self.record == "ticks":
            self.x[:, k + 1] = X
            self.u[:, k] = decided.applied
            if self.turning:
                self.pose[:, k + 1] = pose


def python_loop(N: int, tick: Any, plant: Any, sensed: Any, estimator: Any,
                r_ticks: FloatArray | None, rec: Records, stop_when_all_stopped: bool
                ) -> tuple[int, str | None]:
    """The Python engine: N ticks of ``tick`` on ``plant`` (its status, event and alive
    updated as robots stop), kept in ``rec`` and ``sensed``; the ticks run and why the run
    stopped (None: it ran to its end, or its robots fell)."""
    status, event, alive, X = plant.status, plant.event, plant.alive, plant.X
    B = X.shape[0]
    k_done = 0
    for k in range(N):
        truth = plant.state if sensed is not None else None
        decided = run_tick(k, tick, plant, r=None if r_ticks is None else r_ticks[k])
        if sensed is not None:
            assert truth is not None
            sensed.keep(k, decided.y, truth, plant.gyro_bias, estimator)
        if decided.stop is not None:
            status[0], event[0], alive[0] = NONFINITE, -1 - k, False
            return k_done, decided.stop
        if decided.bad is not None:  # robots of a batch whose command was not finite
            newly = decided.bad & alive
            event[newly] = -1 - k
            status[newly] = NONFINITE
            alive &= ~newly
        rec.keep(k, decided, X, plant.pose)
        k_done = k + 1
        if stop_when_all_stopped and not (alive[0] if B == 1 else alive.any()):
            break
    return k_done, None


def record_bytes(record: Record, B: int, N: int, S: int, channels: int = 0) -> int:
    """What a run's records take (bytes): states and force on the recorded grid; x̂, command
    and held command per tick; with sensors (``channels`` > 0) the measurements, the true
    state and bias, and an EKF's diagnostics per tick (6-state z and P, innovation, NIS)."""
    points = {"substeps": N * S + 1, "ticks": N + 1, "none": 1}[record]
    ticks = 0 if record == "none" else N
    per_tick = 4 + 1 + 1
    if channels:
        per_tick += channels + 4 + 1 + 6 + 36 + channels + 1 + channels  # y, x, b, z, P, ν, NIS, y
        ticks = N  # the sensing records are kept whatever ``record`` says
    return 8 * B * (points * 5 + ticks * per_tick)


def default_memory_limit() -> float:
    """A quarter of the machine's physical memory (bytes)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 4.0
    except (ValueError, OSError, AttributeError):  # not a POSIX system: assume 16 GiB
        return 4.0 * 2**30


def _check_memory(need: int, limit: float | None, record: Record, B: int, N: int,
                  S: int) -> None:
    cap = default_memory_limit() if limit is None else positive("memory_limit", limit, "bytes")
    if need <= cap:
        return
    gib = need / 2**30
    shape = f"{B} robot{'s' if B > 1 else ''} × {N} ticks" + (
        f" × {S} substeps" if record == "substeps" else "")
    field = "x0" if B > 1 else ("substeps" if record == "substeps" and S > 1 else "duration")
    what = (f"a batch whose records fit in {cap / 2**30:.3g} GiB" if B > 1
            else f"a run whose records fit in {cap / 2**30:.3g} GiB")
    raise ParameterError(field, f"{shape} with record={record!r} ({gib:.3g} GiB)",
                         f"{what} (memory_limit): record='ticks' or 'none', fewer robots, "
                         "a shorter duration, a lower rate or fewer substeps")


def t_grid(record: Record, N: int, S: int, h: float, dt: float, k_done: int) -> FloatArray:
    """The instants of the recorded states."""
    if record == "substeps":
        return np.arange(N * S + 1, dtype=np.float64) * h
    if record == "ticks":
        return np.arange(N + 1, dtype=np.float64) * dt
    return np.array([k_done * dt])


def _finish(t: FloatArray, x_rec: FloatArray, u_rec: FloatArray, xhat_rec: FloatArray,
            ucmd_rec: FloatArray, uheld_rec: FloatArray, X: FloatArray, status: Any,
            event: Any, stop_tick: Any, k_done: int, record: Record, S: int, h: float,
            floor: float, meta: dict[str, Any]) -> SimResult:
    """Reasons and fall times; a stopped robot's record is frozen after its last valid state
    (with zero force), so every robot of a batch has arrays of the same length.

    ``event`` is the physics step during which a robot stopped (−1 − k for a non-finite
    command at tick k); ``stop_tick`` the number of control ticks it completed."""
    B = X.shape[0]
    fell_at = np.full(B, np.nan)
    reasons, last_index = [], []
    for i in range(B):
        code, g, kept = int(status[i]), int(event[i]), int(stop_tick[i])
        if code == OK:
            reasons.append(f"ran the full {meta['duration']:.6g} s")
            last_index.append(-1)
            continue
        if code == FELL:
            fell_at[i] = (g + 1) * h
            reasons.append(f"the body reached the floor (|θ| ≥ {math.degrees(floor):.4g}°) at "
                           f"t = {fell_at[i]:.6g} s")
            last = g + 1 if record == "substeps" else kept
        elif g < 0:
            reasons.append(f"the controller commanded a non-finite force at t = "
                           f"{kept * S * h:.6g} s; it was not applied, and the run stopped there")
            last = kept * S if record == "substeps" else kept
        else:
            reasons.append(f"the state became non-finite at t = {(g + 1) * h:.6g} s; the run "
                           "stopped at the last finite state")
            last = g if record == "substeps" else kept - 1
        last_index.append(last if record != "none" else 0)
        if record != "none":
            x_rec[i, last + 1:] = x_rec[i, last]
            u_rec[i, last:] = 0.0
            if kept > 0:
                xhat_rec[i, kept:] = xhat_rec[i, kept - 1]
            ucmd_rec[i, kept:] = 0.0
            uheld_rec[i, kept:] = 0.0
    if record == "none":
        x_rec[:, 0] = X
    elif u_rec.shape[1] > 1:
        u_rec[:, -1] = u_rec[:, -2]  # the last instant repeats the force that led to it
    meta["last_index"] = last_index
    meta["ticks_kept"] = [int(k) for k in stop_tick]
    names = {OK: "completed", FELL: "fell", NONFINITE: "diverged"}
    tk = np.arange(xhat_rec.shape[1], dtype=np.float64) * (S * h)
    return SimResult(t=t, x=x_rec, u=u_rec, tk=tk,
                     x_hat=xhat_rec, u_cmd=ucmd_rec, u_held=uheld_rec, fell=status == FELL,
                     fell_at=fell_at, status=tuple(names[int(s)] for s in status),
                     reason=tuple(reasons), meta=meta)


def _tick_record_after_fused(x_rec: FloatArray, u_rec: FloatArray, states: FloatArray,
                             uheld_rec: FloatArray, X: FloatArray, alive: Any,
                             stop_tick: Any) -> None:
    """The compiled loops keep the true state at each t_k (``states``, (B, N, 4)): the tick
    record is that, then the end."""
    N = states.shape[1]
    x_rec[:, 1:N] = states[:, 1:]
    x_rec[:, N] = X
    u_rec[:, :N] = uheld_rec
    for i in np.flatnonzero(~alive):
        x_rec[i, int(stop_tick[i])] = X[i]


# -- helpers ----------------------------------------------------------------------------------
def _frozen_pose(pose_rec: FloatArray, pose: FloatArray, record: Record,
                 last_index: list[int]) -> FloatArray:
    """The pose record as the state's: the end only for ``record="none"``, and a stopped
    robot's frozen after its last valid instant."""
    if record == "none":
        pose_rec[:, 0] = pose
        return pose_rec
    for i, last in enumerate(last_index):
        if last >= 0:
            pose_rec[i, last + 1:] = pose_rec[i, last]
    return pose_rec


