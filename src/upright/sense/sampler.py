"""The loop's first stage, sense, on a simulated robot.

At each control instant t_k the sensors are sampled from the true state x(t_k), its derivative
under the force that acted just before t_k (u_{k−1}, and the constant disturbances active then;
an impulse has no duration) and the run's generator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from upright._checks import FloatArray
from upright.actuate.saturation import Ideal
from upright.interfaces import Plant
from upright.plants.disturbances import Disturbance, force_tables
from upright.sense.sensors import SensorSuite

__all__ = ["SensorSampler"]


class SensorSampler:
    """y_k of a simulated robot: its sensors sampled from the true state at t_k, with the
    state's derivative under the force that acted just before t_k (u_{k−1} and the constant
    disturbances active then). The simulator and the runtime's simulated backend both sample
    through this one class."""

    def __init__(self, robot: Plant, sensors: SensorSuite, disturbances: Sequence[Disturbance],
                 rng: np.random.Generator, actuator: Any = None) -> None:
        self.robot, self.sensors, self.rng = robot, sensors, rng
        self.gravity = float(robot.parameters.get("gravity", 9.81))
        self._dist = force_tables(disturbances, np.array([float(robot.com_height)]))
        law = (actuator if actuator is not None else Ideal()).drive_law()
        self._pk, self._dk, self._q = int(robot.kernel_kind), int(law.kind), law.q
        self._p = robot.kernel_params
        from upright.plants import integrate  # numba: imported when first used

        self._kernels = integrate

    def reset(self) -> None:
        """Draw the sensors' per-run errors (biases, scale factors): this run's state."""
        self.state = self.sensors.reset(self.rng)

    def sample(self, t: float, x: FloatArray, u_prev: float, dt: float) -> FloatArray:
        """The measurement vector at time t of the true state x."""
        kernels = self._kernels
        qx, tau, qh = kernels.generalised_forces(self._dist, 0, t)
        u = kernels.drive_input(self._dk, self._q, u_prev, x[1], x[2], x[3])
        xdd, thdd = kernels.plant_accel(self._pk, self._p, x[1], x[2], x[3], u, qx,
                                tau - qh * math.cos(x[2]))
        xdot = np.array([x[1], xdd, x[3], thdd])
        return self.sensors.sample(t, x, xdot, self.gravity, dt, self.rng, self.state)
