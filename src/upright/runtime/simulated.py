"""The simulated robot behind the runtime: hardware-in-the-loop without hardware.

It is the simulator's plant, stepped one control period at a time by the runtime: the same
compiled RK4 kernels and disturbance tables as :func:`upright.simulate`, the same sensor sampler
and the same random generator, drawn in the same order. On a virtual clock a run through the
runtime is therefore the simulator's run, to the last bit; on the real clock it runs in real time.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray, positive
from upright.actuate.saturation import Ideal
from upright.errors import ParameterError
from upright.interfaces import Actuator, Bounds, Plant
from upright.plants.disturbances import Disturbance, tables
from upright.plants.integrate import FELL, NONFINITE, advance, flush_subnormal
from upright.sense.sampler import SensorSampler
from upright.sense.sensors import SensorSuite
from upright.sim.simulate import _check_disturbance, _x0

__all__ = ["SimulatedBackend"]


class SimulatedBackend:
    """A simulated robot that the runtime senses and drives tick by tick.

    Parameters are those of :func:`upright.simulate` (``sensors`` is required: the runtime
    estimates from measurements, as on a robot); ``duration`` bounds the disturbance tables.
    """

    def __init__(self, robot: Plant, sensors: SensorSuite, *, x0: ArrayLike, rate: float,
                 duration: float, substeps: int = 10, actuator: Actuator | None = None,
                 disturbances: Sequence[Disturbance] = (), seed: int | None = None,
                 tilt_limit: float | None = math.pi / 2) -> None:
        if not isinstance(sensors, SensorSuite):
            raise ParameterError("sensors", sensors, "a SensorSuite")
        self.robot = robot
        self.x0 = _x0(x0, batch=False)
        self.rate = positive("rate", rate, "Hz")
        self.dt = 1.0 / self.rate
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ParameterError("substeps", substeps, "an integer >= 1")
        self.S = substeps
        self.h = self.dt / substeps
        for d in disturbances:
            _check_disturbance(d, duration, 1)
        self.disturbances = tuple(disturbances)
        self.actuator = Ideal() if actuator is None else actuator
        self.floor = math.inf if tilt_limit is None else positive("tilt_limit", tilt_limit,
                                                                  "rad")
        self.seed = seed
        sensors.check_rate(self.rate)
        self.sensors = sensors
        self.channels = sensors.channels
        self._pk = int(robot.kernel_kind)
        self._dk = int(self.actuator.drive_law().kind)
        self._dist = tables(self.disturbances, np.array([robot.com_height]), self.h)
        self._P = np.ascontiguousarray(robot.kernel_params[np.newaxis])
        self._warm_up()
        self.start()

    def _warm_up(self) -> None:
        """Compile the sampler's and the integrator's kernels now, on scratch copies, so that
        the first tick of a real-time run is not late by the compile time."""
        scratch = SensorSampler(self.robot, copy.deepcopy(self.sensors), self.disturbances,
                                np.random.default_rng(0), self.actuator)
        scratch.reset()
        scratch.sample(0.0, self.x0.copy(), 0.0, self.dt)
        X = self.x0[np.newaxis].copy()
        advance(self._pk, self._dk, self._P, X, np.zeros(1), 0, self.S, self.h, math.inf,
                              np.ones(1, dtype=np.bool_), np.zeros(1, dtype=np.int8),
                              np.zeros(1, dtype=np.int64), self._dist, np.empty((1, 1, 4)),
                              self._drive_params())

    def _drive_params(self) -> FloatArray:
        return np.ascontiguousarray(self.actuator.drive_law().q, dtype=np.float64)

    def start(self) -> None:
        """Back to x0 with a fresh generator: the actuator's and the sensors' per-run draws
        are made in the simulator's order."""
        self.rng = np.random.default_rng(self.seed)
        self.X = self.x0[np.newaxis].copy()
        self.F = np.zeros(1)
        self.alive = np.ones(1, dtype=np.bool_)
        self.status = np.zeros(1, dtype=np.int8)
        self.event = np.zeros(1, dtype=np.int64)
        self._rec = np.empty((1, 1, 4))
        self._stopped = False
        self._q = self._drive_params()  # read before the reset, as the simulator does
        self.actuator.reset(self.rng)
        self.sampler = SensorSampler(self.robot, self.sensors, self.disturbances, self.rng,
                                     self.actuator)
        self.sampler.reset()

    @property
    def state(self) -> FloatArray:
        """The true state now (a copy)."""
        x: FloatArray = self.X[0].copy()
        return x

    def sense(self, k: int) -> FloatArray:
        """The sensors at t_k."""
        y: FloatArray = self.sampler.sample(k * self.dt, self.X[0].copy(), float(self.F[0]),
                                            self.dt)
        return y

    def bounds(self) -> Bounds:
        """The actuator's bounds."""
        bounds: Bounds = self.actuator.bounds(1)
        return bounds

    def battery_voltage(self) -> float | None:
        """The simulated battery's terminal voltage, if the actuator has a battery."""
        voltage = getattr(self.actuator, "battery_voltage", None)
        return None if voltage is None else float(voltage())

    def actuate(self, k: int, command: FloatArray) -> FloatArray:
        """Hold the command over [t_k, t_k+1): the plant advances one period."""
        due = np.zeros((1, 1)) if self._stopped else np.asarray(command, dtype=np.float64)
        applied = np.asarray(self.actuator.apply(due), dtype=np.float64)
        self.F[:] = applied[:, 0]
        advance(self._pk, self._dk, self._P, self.X, self.F, k * self.S, self.S, self.h, self.floor,
                              self.alive, self.status, self.event, self._dist, self._rec,
                              self._q)
        if k % 1000 == 999:
            flush_subnormal(self.X)
        return applied

    def stop_motors(self) -> None:
        """Zero command from now on."""
        self._stopped = True

    def health(self) -> str | None:
        """Why the simulated robot cannot go on (on the floor, or a non-finite state)."""
        if self.alive[0]:
            return None
        t = int(self.event[0]) * self.h
        if self.status[0] == FELL:
            return f"the simulated robot fell (|θ| reached the floor) at t = {t:.4g} s"
        if self.status[0] == NONFINITE:
            return f"the simulated state became non-finite at t = {t:.4g} s"
        return "the simulation stopped"
