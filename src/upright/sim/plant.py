"""The simulated robot: the plant side of the loop (a :class:`~upright.interfaces.Backend`).

The true state of B robots, their sensors, the actuator and the physics, sensed and driven one
control period at a time by :func:`~upright.sim.tick.run_tick` — for :func:`upright.simulate` and
for the runtime's simulated robot alike, so that both run the same code. Sensing samples the
sensors at t_k from the true state (:class:`~upright.sense.sampler.SensorSampler`), or gives the
true state itself without sensors; actuating applies the actuator to the held command and
integrates the plant over the period with the compiled RK4
(:func:`upright.plants.integrate.advance`), the drive law evaluated at every stage. A robot that
falls or whose state becomes non-finite is frozen (``alive``, ``status``, ``event``).

Random draws come from one generator, in this order: the actuator's reset, the sensors' per-run
errors; then per tick the sensors' six normals and the actuator's noise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, cast

import numpy as np

from upright._checks import FloatArray
from upright._codes import DIFFDRIVE, FELL, MOTOR, NONFINITE
from upright.actuate.kinematics import wheel_speeds
from upright.errors import ParameterError
from upright.interfaces import Actuator, Bounds, HasBattery, Plant, SagsUnderLoad
from upright.plants.diffdrive import DiffDriveRobot
from upright.plants.disturbances import Disturbance, tables
from upright.sense.sampler import SensorSampler
from upright.sense.sensors import SensorState, SensorSuite
from upright.sense.turning import Sensors, TurningSensors

__all__ = ["PARALLEL_FROM", "SimulatedPlant"]

PARALLEL_FROM = 256  # robots: below this the threads cost more than they give


class SimulatedPlant:
    """B simulated robots of one plant type (see the module docstring).

    ``rec`` (B, N·S + 1, n) receives the state after every physics step when the substeps are
    recorded; a (B, 1, n) array records nothing. n is the plant's number of states (4; 6 for
    the turning robot, whose two torques are held as an (B, 2) command).
    """

    def __init__(self, plants: Sequence[Plant], X0: FloatArray, *, dt: float, substeps: int,
                 floor: float, actuator: Actuator, disturbances: Sequence[Disturbance],
                 sensors: Sensors | None, seed: int | None,
                 rec: FloatArray | None = None, pose_rec: FloatArray | None = None) -> None:
        self.plants = list(plants)
        self.names: tuple[str, ...] = tuple(self.plants[0].state_names)
        self.reference_names: tuple[str, ...] = tuple(self.plants[0].reference_names)
        self.n = len(self.names)
        self.X0 = np.array(X0, dtype=np.float64).reshape(-1, self.n)
        self.B = self.X0.shape[0]
        self.dt, self.S, self.h, self.floor = dt, substeps, dt / substeps, floor
        self.actuator, self.sensors, self.seed = actuator, sensors, seed
        self.disturbances = tuple(disturbances)
        self.pk = int(self.plants[0].kernel_kind)
        self.turning = self.pk == DIFFDRIVE
        self.m = 2 if self.turning else 1
        if self.turning and sensors is not None and not isinstance(sensors, TurningSensors):
            raise ParameterError("sensors", type(sensors).__name__, "TurningSensors for the "
                                 "turning robot (an IMU and an encoder on each wheel)")
        self.channels: tuple[str, ...] = (sensors.channels if sensors is not None
                                          else self.names)
        self.P = np.ascontiguousarray(np.stack([p.kernel_params for p in self.plants]))
        heights = np.array([float(p.com_height) for p in self.plants])
        self.dist = tables(self.disturbances, heights, self.h)
        self.YP = (np.ascontiguousarray(np.stack([cast(DiffDriveRobot, p).yaw_params
                                                  for p in self.plants]))
                   if self.turning else np.zeros((self.B, 0)))
        self.rec = np.empty((self.B, 1, self.n)) if rec is None else rec
        self.pose_rec = np.empty((self.B, 1, 2)) if pose_rec is None else pose_rec
        self._battery = actuator.battery_voltage if isinstance(actuator, HasBattery) else None
        from upright.plants import integrate  # numba: imported when first used

        self._kernels = integrate
        self._advance: Any = None  # the kinds' own compiled tick (start: the drive law's)
        self.start()

    def start(self) -> None:
        """Back to x0 with a fresh generator; the actuator and the sensors draw their per-run
        errors (in that order)."""
        self.rng = np.random.default_rng(self.seed)
        self.X = self.X0.copy()
        self.pose = np.zeros((self.B, 2))  # the turning robot's (X, Y) on the floor
        self.F = np.zeros((self.B, 2)) if self.turning else np.zeros(self.B)
        self.alive = np.ones(self.B, dtype=np.bool_)
        self.status = np.zeros(self.B, dtype=np.int8)
        self.event = np.zeros(self.B, dtype=np.int64)
        self._stopped = False
        law = self.actuator.drive_law()  # read before the reset, as it always was
        self.dk, self.q = int(law.kind), np.ascontiguousarray(law.q, dtype=np.float64)
        if not self.turning:
            self._advance = self._kernels.advance_for(self.pk, self.dk, self.B >= PARALLEL_FROM)
        self.actuator.reset(self.rng)
        self.sampler = None
        self._turning_state = SensorState(bias=np.zeros(0), scale=np.zeros(0))
        if isinstance(self.sensors, TurningSensors):
            self._turning_state = self.sensors.reset(self.rng)
        elif self.sensors is not None:
            self.sampler = SensorSampler(self.plants[0], self.sensors, self.disturbances,
                                         self.rng, self.actuator)
            self.sampler.reset()

    @property
    def state(self) -> FloatArray:
        """The first robot's true state now (a copy)."""
        x: FloatArray = self.X[0].copy()
        return x

    @property
    def gyro_bias(self) -> float:
        """This run's true gyro bias (rad/s; nan without an IMU)."""
        if self.sampler is None:
            return math.nan
        return self.sampler.state.gyro_bias

    def sense(self, k: int) -> FloatArray:
        """y_k: the sensors at t_k (one robot), or the true states (B, 4) without sensors."""
        if self.turning and self.sensors is not None:
            return self._sense_turning(k)
        if self.sampler is None:
            return self.X.copy()
        y: FloatArray = self.sampler.sample(k * self.dt, self.X[0].copy(), float(self.F[0]),
                                            self.dt)
        return y

    def _sense_turning(self, k: int) -> FloatArray:
        """The turning robot's sensors at t_k: its state's derivative under the torques that
        acted just before (the held command through the drive law) and the constant forces."""
        from upright.actuate.motors import motor_torques

        x, t = self.X[0], k * self.dt
        robot = cast(DiffDriveRobot, self.plants[0])
        torques = self.F[0]
        if self.dk == MOTOR:
            left, right = wheel_speeds(x, robot.wheel_radius, robot.half_track)
            torques = np.array(motor_torques(self.q, float(torques[0]), float(torques[1]),
                                             left, right))
        qx, tau, qh = self._kernels.generalised_forces(self.dist, 0, t)
        xdot = robot.dynamics(x, torques, [qx, tau - qh * math.cos(x[2]), 0.0])
        sensors = cast(TurningSensors, self.sensors)
        y: FloatArray = sensors.sample(t, x, xdot, robot.gravity, self.dt, self.rng,
                                       self._turning_state)
        return y

    def _warm_turning(self) -> None:
        """The turning robot's sense path once, on copies: the drive law's torques, the
        disturbances' forces (a compiled kernel), the dynamics and the sensors' sampling, with
        a generator and a sensor state of its own, so the run's draws are untouched."""
        from upright.actuate.motors import motor_torques

        x = self.X0[0].copy()
        robot = cast(DiffDriveRobot, self.plants[0])
        torques = np.zeros(2)
        if self.dk == MOTOR:
            left, right = wheel_speeds(x, robot.wheel_radius, robot.half_track)
            torques = np.array(motor_torques(self.q, 0.0, 0.0, left, right))
        qx, tau, qh = self._kernels.generalised_forces(self.dist, 0, 0.0)
        xdot = robot.dynamics(x, torques, [qx, tau - qh * math.cos(x[2]), 0.0])
        sensors = cast(TurningSensors, self.sensors)
        rng = np.random.default_rng(0)
        sensors.sample(0.0, x, xdot, robot.gravity, self.dt, rng, sensors.reset(rng))

    def bounds(self) -> Bounds:
        """The actuator's bounds."""
        bounds: Bounds = self.actuator.bounds(2 if self.turning else 1)
        return bounds

    def battery_voltage(self) -> float | None:
        """The simulated battery's reading, if the actuator has a battery."""
        return None if self._battery is None else float(self._battery())

    def battery_terminal(self) -> float | None:
        """The battery's reading at its terminals now, under the duty of the last period (the
        sag of the motors' current in it: what a log's ``battery`` column holds); None without
        a battery."""
        drive = self.actuator
        if not isinstance(drive, SagsUnderLoad):
            return self.battery_voltage()
        terminal = drive.terminal_voltage
        r = float(drive.wheel_radius)
        X, F = self.X[0], np.atleast_1d(self.F[0])
        speeds = (wheel_speeds(X, r, float(self.plants[0].half_track))  # type: ignore[attr-defined]  # the turning robot's
                  if self.turning else [X[1] / r + X[3]])
        return float(terminal(F, speeds))

    def actuate(self, k: int, command: FloatArray) -> FloatArray:
        """Hold the command over [t_k, t_k+1): the actuator acts on it and the plant advances
        one period (S physics steps)."""
        due = np.zeros((self.B, 1)) if self._stopped else np.asarray(command, dtype=np.float64)
        applied = np.asarray(self.actuator.apply(due), dtype=np.float64)
        if self.turning:
            self.F[:] = applied
            self._kernels.advance_diffdrive(self.dk, self.q, self.P, self.YP, self.X,
                                            self.pose, self.F,
                                            k * self.S, self.S, self.h, self.floor, self.alive,
                                            self.status, self.event, self.dist, self.rec,
                                            self.pose_rec)
        else:
            self.F[:] = applied[:, 0]
            self._advance(self.pk, self.dk, self.P, self.X, self.F, k * self.S, self.S,
                          self.h, self.floor, self.alive, self.status, self.event, self.dist,
                          self.rec, self.q)
        if k % 1000 == 999:
            self._kernels.flush_subnormal(self.X)
        return applied

    def stop_motors(self) -> None:
        """Zero command from now on."""
        self._stopped = True

    def health(self) -> str | None:
        """Why the first robot cannot go on (on the floor, or a non-finite state)."""
        if self.alive[0]:
            return None
        t = int(self.event[0]) * self.h
        if self.status[0] == FELL:
            return f"the simulated robot fell (|θ| reached the floor) at t = {t:.4g} s"
        if self.status[0] == NONFINITE:
            return f"the simulated state became non-finite at t = {t:.4g} s"
        return "the simulation stopped"

    def warm_up(self) -> Any:
        """Compile (or load) the sampler's and the integrator's kernels on scratch copies,
        so that the first tick of a real-time run is not late by it."""
        X = self.X.copy()
        flags = (math.inf, np.ones(self.B, dtype=np.bool_), np.zeros(self.B, np.int8),
                 np.zeros(self.B, np.int64), self.dist, np.empty((self.B, 1, self.n)))
        if self.turning:
            self._kernels.advance_diffdrive(self.dk, self.q, self.P, self.YP, X,
                                            np.zeros((self.B, 2)),
                                            np.zeros((self.B, 2)), 0, self.S, self.h, *flags,
                                            np.empty((self.B, 1, 2)))
        else:
            self._advance(self.pk, self.dk, self.P, X, np.zeros(self.B), 0, self.S, self.h,
                          *flags, self.q)
        if isinstance(self.sensors, TurningSensors):  # the turning robot's sensing path, on
            self._warm_turning()  # scratch state and a generator of its own
        if isinstance(self.sensors, SensorSuite):  # a sampler of its own: the run's untouched
            scratch = SensorSampler(self.plants[0], self.sensors, self.disturbances,
                                    np.random.default_rng(0), self.actuator)
            scratch.reset()
            scratch.sample(0.0, self.X0[0].copy(), 0.0, self.dt)
