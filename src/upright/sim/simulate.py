"""The sampled-data simulator: a continuous nonlinear plant under a digital controller.

Timing (DESIGN.md), exactly:

- Control instants are t_k = k·dt, dt = 1/rate, k = 0 … N−1, N = duration·rate (which must be a
  whole number). The physics step is h = dt/substeps, fixed-step RK4.
- At t_k the sensors are sampled (y_k; without sensors y_k is the true state x(t_k)), the
  estimator gives x̂_k (x̂_0 = x0; without an estimator x̂_k = y_k), and the controller gets x̂_k
  and the actuator's bounds and returns u_k: the tick of :mod:`upright.sim.tick`, which the
  runtime runs too.
- u_k is held (zero-order hold) over [t_k, t_k+1). With ``delay_ticks = d`` the plant gets
  u_{k−d} instead; before the first command exists (k < d) it gets 0 (the equilibrium input).
  Nothing is held before t_0: the first sample is taken at t_0 from x0.
- The actuator acts on the held command at every physics substep; a static force limit
  (:class:`~upright.actuate.saturation.Saturation`) gives the same force on all substeps of a tick.
- Disturbances are evaluated on the physics grid: an impulse at the first physics instant
  ≥ its time, a constant force or torque on the substeps that begin inside its interval.
- After every substep the state is checked: a non-finite state stops the run (the last finite
  state is kept, ``status = "diverged"``), and |θ| ≥ ``tilt_limit`` (default π/2: the body on
  the floor) ends it with ``fell = True``. A non-finite command is never applied: the run stops
  at that tick, and says so. In a batch, a robot that stops is frozen; the others go on.
- Randomness (the sensors' per-run errors and noise, an actuator's force noise) comes only
  from ``numpy.random.default_rng(seed)``, drawn in one order: the same seed gives the same
  arrays, bit for bit, on either engine.
- Engines: ``"python"`` runs the reference tick with any blocks; ``"compiled"`` runs the shipped
  blocks it covers in compiled loops (:mod:`upright.sim._compiled`), equal to the reference bit
  for bit; ``"auto"`` (the default) takes the compiled one where it covers the run, and the
  result's ``meta`` says which ran and why.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray, positive
from upright._codes import DIFFDRIVE, FELL, NONFINITE, OK
from upright.actuate.saturation import Ideal
from upright.errors import ParameterError
from upright.interfaces import SEED_STATE_NAMES, Actuator, Controller, Guarded, Plant
from upright.plants.disturbances import (
    ConstantForce,
    ConstantTorque,
    Disturbance,
    Push,
    describe,
)
from upright.sense.sensors import SensorSuite
from upright.sense.turning import Sensors, TurningSensors
from upright.sim.plant import SimulatedPlant
from upright.sim.results import SimResult
from upright.sim.sensing import SensedRecord, resolve_estimator
from upright.sim.tick import (
    Reference,
    Tick,
    check_gain,
    check_takes_reference,
    reference_ticks,
    run_tick,
)

__all__ = ["Scenario", "simulate", "simulate_batch"]

Record = Literal["substeps", "ticks", "none"]
Engine = Literal["auto", "python", "compiled"]


@dataclass(frozen=True, eq=False)
class Scenario:
    """What happens in a run: where it starts, how long, how fast the loop, what pushes it."""

    x0: Any
    duration: float
    rate: float = 200.0
    substeps: int = 10
    disturbances: tuple[Disturbance, ...] = ()

    def simulate(self, robot: Plant, controller: Controller, *, actuator: Actuator | None = None,
                 sensors: Sensors | None = None, estimator: Any = None,
                 seed: int | None = None, delay_ticks: int = 0,
                 tilt_limit: float | None = math.pi / 2, label: str | None = None,
                 record: Record = "substeps", memory_limit: float | None = None,
                 engine: Engine = "auto", reference: Reference = None) -> SimResult:
        """:func:`simulate` this scenario."""
        return simulate(robot, controller, x0=self.x0, duration=self.duration, rate=self.rate,
                        substeps=self.substeps, disturbances=self.disturbances,
                        actuator=actuator, sensors=sensors, estimator=estimator, seed=seed,
                        delay_ticks=delay_ticks, tilt_limit=tilt_limit, label=label,
                        record=record, memory_limit=memory_limit, engine=engine,
                        reference=reference)


def simulate(robot: Plant, controller: Controller, *, x0: ArrayLike, duration: float,
             rate: float = 200.0, substeps: int = 10, disturbances: Sequence[Disturbance] = (),
             actuator: Actuator | None = None, sensors: Sensors | None = None,
             estimator: Any = None, seed: int | None = None, delay_ticks: int = 0,
             tilt_limit: float | None = math.pi / 2, label: str | None = None,
             record: Record = "substeps", memory_limit: float | None = None,
             engine: Engine = "auto", reference: Reference = None) -> SimResult:
    """Run one robot under ``controller`` (the timing is in this module's docstring).

    Parameters
    ----------
    robot : Plant
        The nonlinear robot (e.g. :class:`~upright.Robot`).
    controller : Controller
        Anything with ``reset()`` and ``step(x_hat, dt, bounds)``.
    x0 : array_like, shape (4,)
        Initial state ``[x, x_dot, theta, theta_dot]``.
    duration : float
        Seconds; a whole number of control periods.
    rate : float
        Control rate (Hz).
    substeps : int
        Physics steps per control period (≥ 1).
    disturbances : sequence of Push, ConstantForce, ConstantTorque
        What pushes the robot.
    actuator : Actuator, optional
        What turns the command into force (default: ideal, unlimited).
    sensors : SensorSuite, optional
        What the robot measures (default: the true state, exactly).
    estimator : Estimator, optional
        What turns the measurements into x̂ (see :mod:`upright.sense.sampler` for its timing).
    seed : int, optional
        Seed of the run's random generator.
    delay_ticks : int
        Hold u_{k−d} instead of u_k (a computation or bus delay of d periods).
    tilt_limit : float or None
        |θ| (rad) at which the body is on the floor and the run ends; None: no floor.
    label : str, optional
        The name for legends (default: the controller's class name).
    record : {"substeps", "ticks", "none"}
        Keep the state at every physics step, at the control instants only (``t`` is then
        the control instants and the end), or only the final state. The per-tick arrays
        (x̂, commands, measurements) are kept unless ``"none"``. At a push's instant the
        substep record holds the velocities just after the impulse; the tick record holds
        the state the controller sampled, just before it.
    memory_limit : float, optional
        Bytes the records may take (default: a quarter of the machine's memory). A run whose
        records would need more is refused before anything is allocated.
    engine : {"auto", "python", "compiled"}
        ``"python"``: the reference tick (:mod:`upright.sim.tick`), any blocks;
        ``"compiled"``: the compiled loops (refused where they do not cover the blocks);
        ``"auto"``: compiled where covered. ``meta["engine"]`` says which ran and
        ``meta["engine_reason"]`` why ``auto`` ran Python. Both give the same bits.
    reference : array_like or callable, optional
        The reference state r_k given to the controller each tick: 4 numbers (constant), an
        array with a row of 4 per tick, or a function of t (s) returning 4 numbers,
        evaluated at each t_k. State feedback then gives u = u_eq − K(x̂ − r_k), a PID
        regulates its state to r_k[state_index], a cascade its outer state (and adds
        r_k[2] to the lean it commands). Kept as ``result.r``. None: each controller's own
        reference.

    Returns
    -------
    SimResult
        Arrays without a batch axis, cut where the run stopped.

    Examples
    --------
    >>> from upright import Robot, StateFeedback, lqr
    >>> robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
    >>> ctrl = StateFeedback.from_design(lqr(robot.linearize(), [1, 1, 10, 1], 1))
    >>> run = simulate(robot, ctrl, x0=[0, 0, 0.1, 0], duration=5.0)
    >>> run.fell, run.status, bool(abs(run.x[-1, 2]) < 1e-3)
    (False, 'completed', True)
    """
    x0 = _x0(x0, batch=False, names=_state_names(robot))
    batch = simulate_batch(robot, controller, x0=x0[np.newaxis], duration=duration, rate=rate,
                           substeps=substeps, disturbances=disturbances, actuator=actuator,
                           sensors=sensors, estimator=estimator, seed=seed,
                           delay_ticks=delay_ticks, tilt_limit=tilt_limit, label=label,
                           record=record, memory_limit=memory_limit, engine=engine,
                           stop_when_all_stopped=True, reference=reference)
    return _single(batch)


def simulate_batch(robots: Plant | Sequence[Plant], controller: Controller, *, x0: ArrayLike,
                   duration: float, rate: float = 200.0, substeps: int = 10,
                   disturbances: Sequence[Disturbance] = (), actuator: Actuator | None = None,
                   sensors: Sensors | None = None, estimator: Any = None,
                   seed: int | None = None, delay_ticks: int = 0,
                   tilt_limit: float | None = math.pi / 2, label: str | None = None,
                   record: Record = "ticks", memory_limit: float | None = None,
                   engine: Engine = "auto", stop_when_all_stopped: bool = True,
                   reference: Reference = None) -> SimResult:
    """Run B robots at once: the same loop as :func:`simulate`, arrays with a leading axis B.

    ``robots`` is one plant for all, or B plants of one type (a parameter study); ``x0`` has
    shape (B, 4); disturbance magnitudes may be (B,) arrays. The controller and actuator must
    work on (B, ...) arrays (state feedback and PID do). ``record`` keeps every substep, only
    the control instants (``"ticks"``, the default: ``t`` equals the control instants plus the
    end), or nothing but the final state (``"none"``, for throughput). ``memory_limit`` is as
    in :func:`simulate`: the records' size is computed first and a run beyond it refused;
    ``engine`` and ``reference`` (the same r_k for every robot) too.
    """
    names = _state_names(robots[0] if isinstance(robots, list | tuple) and robots else robots)
    X0 = _x0(x0, batch=True, names=names)
    B = X0.shape[0]
    plants = _plants(robots, B)
    n = len(names)
    m = len(plants[0].input_names)
    turning = int(plants[0].kernel_kind) == DIFFDRIVE
    duration = positive("duration", duration, "s")
    rate = positive("rate", rate, "Hz")
    if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
        raise ParameterError("substeps", substeps, "an integer >= 1")
    if isinstance(delay_ticks, bool) or not isinstance(delay_ticks, int) or delay_ticks < 0:
        raise ParameterError("delay_ticks", delay_ticks, "an integer >= 0")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)
                             or seed < 0):
        raise ParameterError("seed", seed, "an integer >= 0, or None")
    if record not in ("substeps", "ticks", "none"):
        raise ParameterError("record", record, "'substeps', 'ticks' or 'none'")
    if engine not in ("auto", "python", "compiled"):
        raise ParameterError("engine", engine, "'auto', 'python' or 'compiled'")
    floor = math.inf if tilt_limit is None else positive("tilt_limit", tilt_limit, "rad")
    N = tick_count(duration, rate)
    channels = len(sensors.channels) if isinstance(sensors, SensorSuite | TurningSensors) else 0
    _check_memory(record_bytes(record, B, N, int(substeps), channels),
                   memory_limit, record, B, N, int(substeps))
    if not isinstance(controller, Controller):
        raise ParameterError("controller", controller, "a Controller (reset() and step())")
    check_gain(controller, names, m)
    r_names = tuple(plants[0].reference_names)
    r_ticks = None
    if reference is not None:
        check_takes_reference(controller)
        r_ticks = reference_ticks(reference, N, 1.0 / rate, r_names)
    disturbances = tuple(disturbances)
    for d in disturbances:
        _check_disturbance(d, duration, B)
    actuator = Ideal() if actuator is None else actuator
    S = int(substeps)
    dt = 1.0 / rate
    h = dt / S
    # numba's kernels, imported when the first run starts (compiled once, cached on disk)
    from upright.sim._compiled import compiled_why_not, run_feedback, run_fused_stack

    if sensors is not None or estimator is not None:
        if B != 1:
            raise ParameterError("x0", f"{B} robots", "one robot when sensors and an estimator "
                                 "are simulated")
        estimator = resolve_estimator(sensors, estimator, rate)
    # -- records ------------------------------------------------------------------------------
    Np = {"substeps": N * S + 1, "ticks": N + 1, "none": 1}[record]
    x_rec = np.empty((B, Np, n))
    u_rec = np.zeros((B, Np, m))
    x_rec[:, 0] = X0
    kernel_rec = x_rec if record == "substeps" else np.empty((B, 1, n))
    pose_rec = np.zeros((B, Np, 2) if turning else (B, 0, 2))
    kernel_pose = pose_rec if record == "substeps" else np.empty((B, 1, 2))
    kernel_u = u_rec if record == "substeps" else np.empty((B, 1, m))
    ticks_kept = N if record != "none" else 0
    xhat_rec = np.empty((B, ticks_kept, n))
    ucmd_rec = np.empty((B, ticks_kept, m))
    uheld_rec = np.empty((B, ticks_kept, m))
    plant = SimulatedPlant(plants, X0, dt=dt, substeps=S, floor=floor, actuator=actuator,
                           disturbances=disturbances, sensors=sensors, seed=seed, rec=kernel_rec,
                           pose_rec=kernel_pose)
    X, alive, status, event = plant.X, plant.alive, plant.status, plant.event
    law = actuator.drive_law()
    bounds = plant.bounds()
    tick = Tick(controller, estimator, bounds, dt, X0, delay_ticks, n=n, m=m)  # resets both
    sensed = None if sensors is None else SensedRecord(sensors.channels, N, n)
    why_not = ("the turning robot (DiffDriveRobot) runs on the Python engine" if turning
               else compiled_why_not(controller, actuator, sensors, estimator, B, dt))
    if engine == "compiled" and why_not is not None:
        raise ParameterError("engine", engine, f"a run the compiled engine covers ({why_not}); "
                             "engine='python' or 'auto' runs any block")
    use_compiled = engine != "python" and why_not is None
    ref = np.zeros((0, 4)) if r_ticks is None else r_ticks  # (0, 4): the controller's own
    stop_reason: str | None = None

    if use_compiled and sensed is not None:
        assert sensors is not None
        k_done, stop_reason = run_fused_stack(plant, controller, bounds, N, delay_ticks,
                                              kernel_u, xhat_rec, ucmd_rec, uheld_rec, sensors,
                                              estimator, sensed, ref)
        alive[0] = status[0] == OK
        stop_tick = np.where(alive, k_done, np.where(event < 0, -1 - event, event // S + 1))
        if record == "ticks":
            _tick_record_after_fused(x_rec, u_rec, sensed.x_true[np.newaxis], uheld_rec, X,
                                     alive, stop_tick)
    elif use_compiled:
        run_feedback(plant, controller, bounds, N, delay_ticks, kernel_u, xhat_rec, ucmd_rec,
                     uheld_rec, ref)
        stop_tick = np.where(alive, N, np.where(event < 0, -1 - event, event // S + 1))
        k_done = int(stop_tick.max())
        if record == "ticks":
            _tick_record_after_fused(x_rec, u_rec, xhat_rec, uheld_rec, X, alive,
                                     stop_tick)  # without sensors x̂_k is the state
    else:
        k_done = 0
        for k in range(N):
            truth = plant.state if sensed is not None else None
            decided = run_tick(k, tick, plant, r=None if r_ticks is None else r_ticks[k])
            if sensed is not None:
                assert truth is not None
                sensed.keep(k, decided.y, truth, plant.gyro_bias, estimator)
            if decided.stop is not None:
                stop_reason = decided.stop
                status[0], event[0], alive[0] = NONFINITE, -1 - k, False
                break
            if decided.bad is not None:  # robots of a batch whose command was not finite
                newly = decided.bad & alive
                event[newly] = -1 - k
                status[newly] = NONFINITE
                alive &= ~newly
            if ticks_kept:
                xhat_rec[:, k] = decided.x_hat
                ucmd_rec[:, k] = decided.u_cmd
                uheld_rec[:, k] = decided.applied
            if record == "substeps":
                u_rec[:, k * S:(k + 1) * S] = decided.applied[:, np.newaxis, :]
            elif record == "ticks":
                x_rec[:, k + 1] = X
                u_rec[:, k] = decided.applied
                if turning:
                    pose_rec[:, k + 1] = plant.pose
            k_done = k + 1
            if stop_when_all_stopped and not (alive[0] if B == 1 else alive.any()):
                break
        stop_tick = np.where(alive, k_done, np.where(event < 0, -1 - event, event // S + 1))

    result = _finish(t_grid(record, N, S, h, dt, k_done), x_rec, u_rec, xhat_rec, ucmd_rec,
                     uheld_rec, X, status, event, stop_tick, k_done, record, S, h, floor,
                     {"rate": rate, "substeps": S, "duration": duration,
                    "delay_ticks": delay_ticks, "seed": seed,
                    "label": label or type(controller).__name__,
                    "force_limit": (float(bounds.upper[0]) if np.isfinite(bounds.upper[0])
                                    else None),
                    "tilt_limit": None if tilt_limit is None else floor,
                    "disturbances": [describe(d) for d in disturbances],
                    "robot": plants[0].parameters, "plant": type(plants[0]).__name__,
                    **({"states": list(names),
                        "inputs": list(plants[0].input_names)}
                       if turning else {}),
                    "input": law.input,
                    "ticks_run": k_done,
                    "engine": "compiled" if use_compiled else "python",
                    "engine_reason": (None if use_compiled or engine == "python"
                                      else why_not)})
    if r_ticks is not None:
        result = replace(result, r=r_ticks)
    if turning:
        result = replace(result, pose=_frozen_pose(pose_rec, plant.pose, record,
                                                   result.meta["last_index"]))
    if isinstance(controller, Guarded):  # a safety layer's trips and re-arms
        result.meta["safety_events"] = [
            {"time": e.time, "kind": e.kind, "reason": e.reason} for e in controller.events]
    if sensed is None:
        return result
    y, diagnostics = sensed.records(int(stop_tick[0]), estimator)
    reason = (stop_reason,) if stop_reason is not None else result.reason
    result.meta["channels"] = list(sensed.channels)
    if isinstance(sensors, SensorSuite) and sensors.imu is not None:  # where each IMU axis clips
        full = sensors.imu_params[2]
        result.meta["full_scale"] = {name: float(fs) for name, fs in
                                     zip(("accel_fwd", "accel_up", "gyro"), full, strict=True)}
    return replace(result, y=y[np.newaxis], diagnostics=diagnostics, reason=reason)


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


def _single(batch: SimResult) -> SimResult:
    """The B = 1 batch as a single run, cut where it stopped."""
    one = batch.robot(0)
    ticks = int(batch.meta["ticks_kept"][0])
    last = int(batch.meta["last_index"][0])
    end = batch.t.size if last < 0 else last + 1
    u = one.u[:end].copy()
    if end > 1:
        u[-1] = u[-2]
    meta = {key: value for key, value in one.meta.items()
            if key not in ("last_index", "ticks_kept")}
    return SimResult(t=one.t[:end], x=one.x[:end], u=u, tk=one.tk[:ticks],
                     x_hat=one.x_hat[:ticks], u_cmd=one.u_cmd[:ticks],
                     u_held=one.u_held[:ticks], fell=one.fell, fell_at=one.fell_at,
                     status=one.status, reason=one.reason, meta=meta, y=one.y[:ticks],
                     diagnostics=one.diagnostics, r=one.r[:ticks], pose=one.pose[:end])


def _state_names(robot: Any) -> tuple[str, ...]:
    """The robot's state names (the seed's for what is not a Plant: refused later, by name)."""
    return tuple(robot.state_names) if isinstance(robot, Plant) else SEED_STATE_NAMES


def _x0(x0: ArrayLike, *, batch: bool, names: tuple[str, ...] = SEED_STATE_NAMES
        ) -> FloatArray:
    n, listed = len(names), ", ".join(names)
    try:
        array = np.array(x0, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError("x0", x0, f"{n} numbers [{listed}]") from None
    shape_ok = array.ndim == 2 and array.shape[1] == n if batch else array.shape == (n,)
    if not shape_ok:
        want = f"shape (B, {n})" if batch else f"shape ({n},): [{listed}]"
        raise ParameterError("x0", x0, f"{want}, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ParameterError("x0", x0, "finite numbers")
    return array


def _plants(robots: Plant | Sequence[Plant], B: int) -> list[Plant]:
    plants: list[Plant] = (list(robots) if isinstance(robots, list | tuple)
                           else [cast(Plant, robots)] * B)
    if len(plants) != B:
        raise ParameterError("robots", f"{len(plants)} robots", f"one robot or {B} (one per x0)")
    kinds = {type(plant) for plant in plants}
    if len(kinds) != 1 or not isinstance(plants[0], Plant):
        raise ParameterError("robots", robots, "plants of one type (e.g. Robot)")
    return plants


def tick_count(duration: float, rate: float) -> int:
    exact = duration * rate
    N = round(exact)
    if N < 1 or abs(exact - N) > 1e-9 * max(1.0, exact):
        raise ParameterError("duration", duration, f"a whole number of control periods "
                                                   f"(1/rate = {1 / rate:.6g} s)")
    return int(N)


def _check_disturbance(d: Disturbance, duration: float, B: int) -> None:
    if not isinstance(d, Push | ConstantForce | ConstantTorque):
        raise ParameterError("disturbances", d, "Push, ConstantForce or ConstantTorque records")
    if d.start >= duration:
        raise ParameterError(f"{type(d).__name__}.start" if not isinstance(d, Push)
                             else "Push.time", d.start, f"a time before the end ({duration} s)")
    value = (d.impulse if isinstance(d, Push) else d.force if isinstance(d, ConstantForce)
             else d.torque)
    if np.ndim(value) == 1 and np.shape(value) != (B,):
        raise ParameterError(type(d).__name__, np.shape(value), f"a number or shape ({B},)")
