"""``upright/Balance-v0`` as a native :class:`gymnasium.vector.VectorEnv`: N two-wheelers in
arrays, stepped together by one compiled kernel (:func:`upright.gym._kernel.vector_step`).

Sub-environment i is :class:`~upright.gym.envs.BalanceEnv` seeded ``seed + i``, bit for bit
(the same draws from its own generator, the same physics and sensors); episodes reset as
Gymnasium's ``NEXT_STEP`` autoreset defines it: the step after an episode ends returns the
new episode's first observation, with reward 0 and neither flag set, its action ignored."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from upright._codes import OK
from upright.errors import ParameterError
from upright.gym.envs import FLOOR, balance_reward
from upright.gym.robots import EpisodeRobot, Source, no_render
from upright.plants.disturbances import tables
from upright.sim.plant import PARALLEL_FROM

__all__ = ["BalanceVectorEnv"]

BLOCK = 256  # ticks of normals drawn at once per robot (the same stream as tick by tick)


class BalanceVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """N :class:`~upright.gym.envs.BalanceEnv` robots at once (see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP,  # noqa: RUF012  (as gymnasium has it)
                "render_modes": []}

    def __init__(self, num_envs: int = 1, config: Source = None, *, randomise: bool = False,
                 tilt_limit_deg: float = 30.0, render_mode: str | None = None) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ParameterError("num_envs", num_envs, "an integer >= 1")
        no_render(render_mode)
        self.source = src = EpisodeRobot(config, turning=False, randomise=randomise,
                                         tilt_limit_deg=tilt_limit_deg)
        sc = src.scenario
        self.num_envs = B = num_envs
        self.rate, self.dt, self.steps, self.channels = src.rate, src.dt, src.steps, src.channels
        self.S = src.substeps
        self.h = self.dt / self.S
        nominal = src.nominal
        high = src.ranges
        self.single_observation_space = spaces.Box(-high, high, high.shape, np.float64)
        self.single_action_space = spaces.Box(-1.0, 1.0, (1,), np.float64)
        self.observation_space = batch_space(self.single_observation_space, B)
        self.action_space = batch_space(self.single_action_space, B)
        self.metadata = {**type(self).metadata, "render_fps": self.rate}
        law = nominal.actuator.drive_law()
        self.pk, self.dk = int(nominal.robot.kernel_kind), int(law.kind)
        from upright.gym._kernel import vector_step  # numba: compiled when first used

        self._kernel = vector_step(self.pk, self.dk, B >= PARALLEL_FROM)
        n, ny = len(sc.x0), len(self.channels)
        self.x0 = np.asarray(sc.x0, dtype=np.float64)
        self.P = np.zeros((B, nominal.robot.kernel_params.size))
        self.Q = np.zeros((B, law.q.size))
        self.X = np.tile(self.x0, (B, 1))
        self.F = np.zeros(B)
        self.K = np.zeros(B, dtype=np.int64)
        self.imu = np.zeros((B, 3))
        self.imu_state = np.zeros((B, 16, 3))
        self.encoder = np.zeros((B, 3))
        self.normals = np.zeros((B, BLOCK, 6))
        self.cursor = np.zeros(B, dtype=np.int64)
        self.Y = np.zeros((B, ny))
        self.status = np.zeros(B, dtype=np.int8)
        self.heights = np.zeros(B)
        self.rec = np.empty((B, 1, n))
        self.sample = np.full(B, -1, dtype=np.int64)
        self._rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(B)]
        self._plant_rngs: list[np.random.Generator] = [np.random.default_rng(0)] * B
        self._ended = np.zeros(B, dtype=np.bool_)
        self._started = False

    # -- episodes -----------------------------------------------------------------------------

    def _begin(self, i: int) -> None:
        """Env i's new episode: its robot drawn, its plant's generator seeded, the sensors'
        per-run errors drawn, its state at x0 and its first reading taken."""
        parts, sample = self.source.draw(self._rngs[i])
        self.sample[i] = -1 if sample is None else sample
        rng = np.random.default_rng(parts.seed)
        parts.actuator.reset(rng)  # the single plant's order: the actuator, the sensors
        state = parts.sensors.reset(rng)
        self._plant_rngs[i] = rng
        self.imu_state[i] = parts.sensors.kernel_rows(state, self.dt)
        self.imu[i] = [parts.sensors.imu.height, float(parts.robot.parameters.get(
            "gravity", 9.81)), math.sqrt(self.dt)]
        self.encoder[i] = parts.sensors.encoder_params
        self.P[i] = parts.robot.kernel_params
        self.Q[i] = parts.actuator.drive_law().q
        self.heights[i] = float(parts.robot.com_height)
        self.X[i] = self.x0
        self.F[i] = 0.0
        self.K[i] = 0
        self._refill(i)

    def _refill(self, i: int) -> None:
        self.normals[i] = self._plant_rngs[i].standard_normal((BLOCK, 6))
        self.cursor[i] = 0

    def _first_readings(self, which: np.ndarray) -> None:
        """y_0 of the robots in ``which``: their sensors at t = 0 under no duty (the kernel's
        sensing after a period of no substeps, from tick −1 to 0)."""
        self._dist = tables(self.source.scenario.disturbances, self.heights, self.h)
        idx = np.flatnonzero(which)
        if idx.size:
            self._run(idx, np.full(idx.size, -1, dtype=np.int64), 0)

    def _run(self, idx: np.ndarray, K: np.ndarray, S: int) -> None:
        """The kernel on the robots ``idx`` only, from their ticks K over S substeps; what it
        changes written back."""
        sub = {name: np.ascontiguousarray(getattr(self, name)[idx]) for name in
               ("P", "Q", "X", "F", "imu", "imu_state", "normals", "cursor", "encoder", "Y",
                "status")}
        dist = tables(self.source.scenario.disturbances, self.heights[idx], self.h)
        self._kernel(sub["P"], sub["Q"], sub["X"], sub["F"], K, S, self.h, self.dt, FLOOR,
                     dist, np.empty((idx.size, 1, 4)), sub["imu"], sub["imu_state"],
                     sub["normals"], sub["cursor"], sub["encoder"], sub["Y"], sub["status"])
        self.K[idx] = K
        for name in ("X", "imu_state", "cursor", "Y", "status"):
            getattr(self, name)[idx] = sub[name]

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=None)
        seeds = (seed if isinstance(seed, list) else
                 [None] * self.num_envs if seed is None else
                 [seed + i for i in range(self.num_envs)])
        if len(seeds) != self.num_envs:
            raise ParameterError("seed", seed, f"an integer, None or {self.num_envs} seeds")
        for i, s in enumerate(seeds):
            if s is not None or not self._started:
                self._rngs[i] = seeding.np_random(s)[0]
            self._begin(i)
        self._started = True
        self._ended[:] = False
        self._first_readings(np.ones(self.num_envs, dtype=np.bool_))
        return self.Y.copy(), self._infos()

    def _infos(self) -> dict[str, Any]:
        return {"state": self.X.copy(), "t": self.K * self.dt, "sample": self.sample.copy()}

    # -- steps ---------------------------------------------------------------------------------

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        if not self._started:
            from gymnasium.error import ResetNeeded

            raise ResetNeeded("call reset() before step()")
        duty = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)
        if duty.shape[1] != 1 or not np.all(np.isfinite(duty)):
            raise ParameterError("actions", np.shape(actions),
                                 f"({self.num_envs}, 1) finite duties in [-1, 1]")
        restart = self._ended.copy()
        for i in np.flatnonzero(restart):
            self._begin(int(i))
        if restart.any():
            self._first_readings(restart)
        for i in np.flatnonzero(self.cursor >= BLOCK):
            self._refill(int(i))
        go = ~restart
        np.copyto(self.F, np.clip(duty[:, 0], -1.0, 1.0), where=go)
        if restart.any():  # the restarted robots take no step: their reading is y_0
            idx = np.flatnonzero(go)
            if idx.size:
                self._run(idx, self.K[idx], self.S)
        else:
            self._kernel(self.P, self.Q, self.X, self.F, self.K, self.S, self.h, self.dt,
                         FLOOR, self._dist, self.rec, self.imu, self.imu_state, self.normals,
                         self.cursor, self.encoder, self.Y, self.status)
        return self._after(restart)

    def _after(self, restart: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray, dict[str, Any]]:
        X, lim = self.X, self.source.tilt_limit
        stopped = (self.status != OK) & ~np.all(np.isfinite(X), axis=1)
        terminated = (stopped | (np.abs(X[:, 2]) >= lim)) & ~restart
        reward = balance_reward(X[:, 2], X[:, 0], self.F * self.F, lim)
        reward = np.where(restart | stopped, 0.0, reward)
        truncated = (self.steps <= self.K) & ~terminated & ~restart
        self._ended = terminated | truncated
        return self.Y.copy(), reward, terminated, truncated, self._infos()
