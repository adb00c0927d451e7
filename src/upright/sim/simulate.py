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
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray, positive
from upright._codes import DIFFDRIVE, OK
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
from upright.sim.records import (
    Record,
    Records,
    _check_memory,
    _finish,
    _frozen_pose,
    _tick_record_after_fused,
    default_memory_limit,
    python_loop,
    record_bytes,
    t_grid,
)
from upright.sim.results import SimResult
from upright.sim.sensing import SensedRecord, resolve_estimator
from upright.sim.tick import (
    Reference,
    Tick,
    check_gain,
    check_takes_reference,
    reference_ticks,
)

__all__ = ["Scenario", "default_memory_limit", "record_bytes", "simulate", "simulate_batch"]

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
    duration, rate, floor = _checked(duration, rate, substeps, delay_ticks, seed, record, engine,
                                     tilt_limit)
    N = tick_count(duration, rate)
    channels = len(sensors.channels) if isinstance(sensors, SensorSuite | TurningSensors) else 0
    _check_memory(record_bytes(record, B, N, int(substeps), channels),
                   memory_limit, record, B, N, int(substeps))
    r_ticks = _checked_blocks(controller, names, m, plants[0], reference, N, rate)
    disturbances = tuple(disturbances)
    for d in disturbances:
        _check_disturbance(d, duration, B)
    actuator = Ideal() if actuator is None else actuator
    S = int(substeps)
    dt = 1.0 / rate
    h = dt / S
    if sensors is not None or estimator is not None:
        if B != 1:
            raise ParameterError("x0", f"{B} robots", "one robot when sensors and an estimator "
                                 "are simulated")
        estimator = resolve_estimator(sensors, estimator, rate)
    rec = Records.empty(record, B, N, S, n, m, X0, turning)
    plant = SimulatedPlant(plants, X0, dt=dt, substeps=S, floor=floor, actuator=actuator,
                           disturbances=disturbances, sensors=sensors, seed=seed, rec=rec.kernel_x,
                           pose_rec=rec.kernel_pose)
    X, status, event = plant.X, plant.status, plant.event
    law = actuator.drive_law()
    bounds = plant.bounds()
    tick = Tick(controller, estimator, bounds, dt, X0, delay_ticks, n=n, m=m)  # resets both
    sensed = None if sensors is None else SensedRecord(sensors.channels, N, n)
    use_compiled, why_not = _engine(engine, turning, controller, actuator, sensors, estimator,
                                    B, dt)
    ref = np.zeros((0, 4)) if r_ticks is None else r_ticks  # (0, 4): the controller's own

    k_done, stop_reason, stop_tick = _engine_run(
        use_compiled, plant, controller, bounds, N, delay_ticks, rec, sensors, estimator,
        sensed, ref, tick, r_ticks, stop_when_all_stopped)
    result = _finish(t_grid(record, N, S, h, dt, k_done), rec.x, rec.u, rec.xhat, rec.ucmd,
                     rec.uheld, X, status, event, stop_tick, k_done, record, S, h, floor,
                     {"rate": rate, "substeps": S, "duration": duration,
                      "delay_ticks": delay_ticks, "seed": seed,
                      "label": label or type(controller).__name__,
                      "force_limit": (float(bounds.upper[0]) if np.isfinite(bounds.upper[0])
                                      else None),
                      "tilt_limit": None if tilt_limit is None else floor,
                      "disturbances": [describe(d) for d in disturbances],
                      **_plant_meta(plants[0], names, turning), "input": law.input,
                      "ticks_run": k_done, "engine": "compiled" if use_compiled else "python",
                      "engine_reason": (None if use_compiled or engine == "python"
                                        else why_not)})
    result = _extras(result, r_ticks, rec, plant, controller)
    if sensed is None:
        return result
    return _sensed(result, sensed, sensors, estimator, int(stop_tick[0]), stop_reason)


def _checked_blocks(controller: Controller, names: tuple[str, ...], m: int, plant: Plant,
                    reference: Reference, N: int, rate: float) -> FloatArray | None:
    """The controller checked against the plant's states and inputs; the reference, if
    given, at each of the N ticks."""
    if not isinstance(controller, Controller):
        raise ParameterError("controller", controller, "a Controller (reset() and step())")
    check_gain(controller, names, m)
    if reference is None:
        return None
    check_takes_reference(controller)
    return reference_ticks(reference, N, 1.0 / rate, tuple(plant.reference_names))


def _engine(engine: Engine, turning: bool, controller: Controller, actuator: Actuator,
            sensors: Any, estimator: Any, B: int, dt: float) -> tuple[bool, str | None]:
    """Whether the compiled engine runs it, and why not where it does not."""
    # numba's kernels, imported when the first run starts (compiled once, cached on disk)
    from upright.sim._compiled import compiled_why_not

    why_not = ("the turning robot (DiffDriveRobot) runs on the Python engine" if turning
               else compiled_why_not(controller, actuator, sensors, estimator, B, dt))
    if engine == "compiled" and why_not is not None:
        raise ParameterError("engine", engine, f"a run the compiled engine covers ({why_not}); "
                             "engine='python' or 'auto' runs any block")
    return engine != "python" and why_not is None, why_not


def _extras(result: SimResult, r_ticks: FloatArray | None, rec: Records,
            plant: SimulatedPlant, controller: Controller) -> SimResult:
    """The result with its reference, the turning robot's pose and the safety layer's trips
    and re-arms."""
    if r_ticks is not None:
        result = replace(result, r=r_ticks)
    if rec.turning:
        result = replace(result, pose=_frozen_pose(rec.pose, plant.pose, rec.record,
                                                   result.meta["last_index"]))
    if isinstance(controller, Guarded):  # a safety layer's trips and re-arms
        result.meta["safety_events"] = [
            {"time": e.time, "kind": e.kind, "reason": e.reason} for e in controller.events]
    return result


def _engine_run(use_compiled: bool, plant: SimulatedPlant, controller: Controller, bounds: Any,
                N: int, delay_ticks: int, rec: Records, sensors: Any, estimator: Any,
                sensed: SensedRecord | None, ref: FloatArray, tick: Tick,
                r_ticks: FloatArray | None, stop_when_all_stopped: bool
                ) -> tuple[int, str | None, Any]:
    """The run on its engine: the ticks run, why it stopped (None: its end, or a fall) and
    each robot's last tick."""
    from upright.sim._feedback import run_feedback
    from upright.sim._stack import run_fused_stack

    X, alive, status, event = plant.X, plant.alive, plant.status, plant.event
    S, record = rec.S, rec.record
    stop_reason: str | None = None
    if use_compiled and sensed is not None:
        assert sensors is not None
        k_done, stop_reason = run_fused_stack(plant, controller, bounds, N, delay_ticks,
                                              rec.kernel_u, rec.xhat, rec.ucmd, rec.uheld,
                                              sensors, estimator, sensed, ref)
        alive[0] = status[0] == OK
        stop_tick = np.where(alive, k_done, np.where(event < 0, -1 - event, event // S + 1))
        if record == "ticks":
            _tick_record_after_fused(rec.x, rec.u, sensed.x_true[np.newaxis], rec.uheld, X,
                                     alive, stop_tick)
    elif use_compiled:
        run_feedback(plant, controller, bounds, N, delay_ticks, rec.kernel_u, rec.xhat,
                     rec.ucmd, rec.uheld, ref)
        stop_tick = np.where(alive, N, np.where(event < 0, -1 - event, event // S + 1))
        k_done = int(stop_tick.max())
        if record == "ticks":
            _tick_record_after_fused(rec.x, rec.u, rec.xhat, rec.uheld, X, alive,
                                     stop_tick)  # without sensors x̂_k is the state
    else:
        k_done, stop_reason = python_loop(N, tick, plant, sensed, estimator, r_ticks, rec,
                                          stop_when_all_stopped)
        stop_tick = np.where(alive, k_done, np.where(event < 0, -1 - event, event // S + 1))

    return k_done, stop_reason, stop_tick


def _sensed(result: SimResult, sensed: SensedRecord, sensors: Any, estimator: Any, stop: int,
            stop_reason: str | None) -> SimResult:
    """The result with what the sensors read (``y``), the estimator's diagnostics and where
    each IMU axis clips."""
    y, diagnostics = sensed.records(stop, estimator)
    reason = (stop_reason,) if stop_reason is not None else result.reason
    result.meta["channels"] = list(sensed.channels)
    if isinstance(sensors, SensorSuite) and sensors.imu is not None:  # where each IMU axis clips
        full = sensors.imu_params[2]
        result.meta["full_scale"] = {name: float(fs) for name, fs in
                                     zip(("accel_fwd", "accel_up", "gyro"), full, strict=True)}
    return replace(result, y=y[np.newaxis], diagnostics=diagnostics, reason=reason)


def _plant_meta(plant: Plant, names: tuple[str, ...], turning: bool) -> dict[str, Any]:
    return {"robot": plant.parameters, "plant": type(plant).__name__,
            **({"states": list(names), "inputs": list(plant.input_names)} if turning else {})}


def _checked(duration: float, rate: float, substeps: int, delay_ticks: int, seed: int | None,
             record: Record, engine: Engine, tilt_limit: float | None
             ) -> tuple[float, float, float]:
    """The run's options checked: the duration and rate, and the floor (rad)."""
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
    return duration, rate, math.inf if tilt_limit is None else positive("tilt_limit",
                                                                          tilt_limit, "rad")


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
