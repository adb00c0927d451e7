"""Gymnasium environments of upright's robots, simulated by the library's own plant
(:class:`~upright.sim.plant.SimulatedPlant`: the nonlinear robot under RK4, its DC motors on
the battery, its IMU and encoders with their noise, bias walk, DLPF, range and LSB).

``upright/Balance-v0`` (:class:`BalanceEnv`) — the two-wheeler
----------------------------------------------------------------
- **Observation** (float64): what the robot's sensors give at t_k, in the order of
  ``env.unwrapped.channels``: the IMU's forward and upward specific force (m/s²), its gyro
  (rad/s), the wheel encoder's angle relative to the body (rad), each with the part's noise,
  bias, scale error, filter, clipping and LSB (the config's ``[sensors]``; an MPU-6050 and the
  hobby robot's encoder by default).
- **Action**: the motors' duty in [−1, 1] (one for both wheels), held for one control period
  1/rate; out-of-range values are clipped as the PWM would (a non-finite one is refused).
- **Reward** per step: ``1 − (θ/θ_lim)² − 0.1·(x / 1 m)² − 0.01·duty²`` after the step, θ the
  tilt, x the distance travelled, θ_lim the termination tilt: about 1 while it stands still
  and upright.
- **Termination**: |θ| ≥ ``tilt_limit_deg`` (30° by default), or the simulation stopped (a
  non-finite state). **Truncation**: the scenario's duration (``[scenario] duration``,
  10 s for ``upright init``'s robot; gymnasium's ``max_episode_steps`` can cut it shorter).
- **Start**: the scenario's x0 (0.1 rad of tilt for ``upright init``'s robot); its
  disturbances act at their times (``upright init``'s robot is pushed 0.5 N·s at 5 s).
- **Domain randomisation**: ``randomise=True`` draws each episode's robot from the config's
  ``[robust]`` table: episode robot = Monte Carlo sample ``info["sample"]`` of
  ``upright robust`` on that config (its masses, motors, battery, sensors' errors).
- ``info``: ``state`` (the true [x, ẋ, θ, θ̇]), ``t`` (s), ``sample`` (or None).

``upright/Drive-v0`` (:class:`DriveEnv`) — the robot that turns
----------------------------------------------------------------
As Balance, on the config of ``upright init --robot turning``, with actions the two wheels'
duties [left, right], the observation its sensors' channels followed by the episode's goal
(forward speed v* in m/s, yaw rate ψ̇* in rad/s; drawn uniformly from ``goal_range`` each
episode, or fixed by ``goal``), and the reward
``1 − (θ/θ_lim)² − ((ẋ − v*)/0.2 m/s)² − ((ψ̇ − ψ̇*)/0.5 rad/s)² − 0.01·|duty|²``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from upright.errors import ParameterError
from upright.gym.robots import EpisodeRobot, Source, no_render
from upright.sim.plant import SimulatedPlant

__all__ = ["BalanceEnv", "DriveEnv", "balance_reward"]

FLOOR = math.pi / 2  # the body on the floor: the physics stops there


def balance_reward(theta: Any, x: Any, duty_squared: Any, lim: float) -> Any:
    """The reward after a step (the module docstring), on floats (one robot) or arrays (a
    batch) alike, in the same operations: tilt θ and distance x of the true state, the held
    duties' sum of squares, lim the termination tilt (rad)."""
    t = theta / lim
    return 1.0 - t * t - 0.1 * (x * x) - 0.01 * duty_squared


class _UprightEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """One robot of a config, one control period a step (see the module docstring)."""

    metadata = {"render_modes": []}  # noqa: RUF012  (gymnasium declares it per instance)
    turning = False
    m = 1

    def __init__(self, config: Source = None, *, randomise: bool = False,
                 tilt_limit_deg: float = 30.0, render_mode: str | None = None) -> None:
        no_render(render_mode)
        self.source = src = EpisodeRobot(config, turning=self.turning, randomise=randomise,
                                         tilt_limit_deg=tilt_limit_deg)
        self.rate, self.dt, self.steps, self.channels = src.rate, src.dt, src.steps, src.channels
        high = np.concatenate([src.ranges, self._extra_high()])
        self.observation_space = spaces.Box(-high, high, high.shape, np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (self.m,), np.float64)
        self.metadata = {**type(self).metadata, "render_fps": self.rate}
        self.plant: SimulatedPlant | None = None
        self.sample: int | None = None
        self._k = 0

    def _extra_high(self) -> np.ndarray:
        """The largest magnitudes of what the observation holds after the sensors."""
        return np.zeros(0)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        parts, self.sample = self.source.draw(self.np_random)
        self._begin(self.np_random)
        sc = self.source.scenario
        self.plant = SimulatedPlant([parts.robot], np.asarray(sc.x0, dtype=np.float64)[None],
                                    dt=self.dt, substeps=self.source.substeps, floor=FLOOR,
                                    actuator=parts.actuator, disturbances=sc.disturbances,
                                    sensors=parts.sensors, seed=parts.seed)
        self._k = 0
        self._y = self.plant.sense(0)
        return self._observe(), self._info()

    def _begin(self, rng: np.random.Generator) -> None:
        """The episode's own draws, after the robot's (the goal of the robot that turns)."""

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.plant is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        duty = np.asarray(action, dtype=np.float64).reshape(-1)
        if duty.size != self.m or not np.all(np.isfinite(duty)):
            raise ParameterError("action", action, f"{self.m} finite duties in [-1, 1]")
        duty = np.clip(duty, -1.0, 1.0)
        self.plant.actuate(self._k, duty.reshape(1, self.m))
        self._k += 1
        x = self.plant.X[0]
        stopped = self.plant.health() is not None and not np.all(np.isfinite(x))
        if not stopped:
            self._y = self.plant.sense(self._k)
        terminated = bool(stopped or abs(x[2]) >= self.source.tilt_limit)
        reward = 0.0 if stopped else float(self._reward(x, duty))
        truncated = self._k >= self.steps and not terminated
        return self._observe(), reward, terminated, truncated, self._info()

    def _reward(self, x: np.ndarray, duty: np.ndarray) -> float:
        d = float(duty[0])
        return float(balance_reward(float(x[2]), float(x[0]), d * d, self.source.tilt_limit))

    def _observe(self) -> np.ndarray:
        return np.asarray(self._y, dtype=np.float64).copy()

    def _info(self) -> dict[str, Any]:
        assert self.plant is not None
        return {"state": self.plant.X[0].copy(), "t": self._k * self.dt,
                "sample": self.sample}


class BalanceEnv(_UprightEnv):
    """``upright/Balance-v0``: the two-wheeler of a config (the module docstring)."""


class DriveEnv(_UprightEnv):
    """``upright/Drive-v0``: the robot that turns, to a speed and yaw-rate goal (the module
    docstring)."""

    turning = True
    m = 2

    def __init__(self, config: Source = None, *, randomise: bool = False,
                 tilt_limit_deg: float = 30.0, goal: tuple[float, float] | None = None,
                 goal_range: tuple[float, float] = (0.3, 1.0),
                 render_mode: str | None = None) -> None:
        if goal is not None:
            g = np.asarray(goal, dtype=np.float64)
            if g.shape != (2,) or not np.all(np.isfinite(g)):
                raise ParameterError("goal", goal, "(speed m/s, yaw rate rad/s), finite")
        r = np.asarray(goal_range, dtype=np.float64)
        if r.shape != (2,) or not np.all(np.isfinite(r)) or np.any(r < 0):
            raise ParameterError("goal_range", goal_range,
                                 "(largest |speed| m/s, largest |yaw rate| rad/s), >= 0")
        self.goal_fixed, self.goal_range = goal, r
        self.goal = np.zeros(2)
        super().__init__(config, randomise=randomise, tilt_limit_deg=tilt_limit_deg,
                         render_mode=render_mode)

    def _extra_high(self) -> np.ndarray:
        if self.goal_fixed is None:
            return self.goal_range.copy()
        return np.maximum(self.goal_range, np.abs(np.asarray(self.goal_fixed, dtype=np.float64)))

    def _begin(self, rng: np.random.Generator) -> None:
        self.goal = (np.asarray(self.goal_fixed, dtype=np.float64) if self.goal_fixed
                     is not None else rng.uniform(-self.goal_range, self.goal_range))

    def _reward(self, x: np.ndarray, duty: np.ndarray) -> float:
        lim = self.source.tilt_limit
        v, r = self.goal
        return float(1.0 - (x[2] / lim) ** 2 - ((x[1] - v) / 0.2) ** 2
                     - ((x[5] - r) / 0.5) ** 2 - 0.01 * float(duty @ duty))

    def _observe(self) -> np.ndarray:
        return np.concatenate([np.asarray(self._y, dtype=np.float64), self.goal])

    def _info(self) -> dict[str, Any]:
        return {**super()._info(), "goal": self.goal.copy()}
