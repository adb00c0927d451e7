"""upright/Balance-v0's native vector env against Gymnasium's CartPoleVectorEnv at N = 1,024,
interleaved, and the single environment against CartPole-v1.

- upright: the hobby robot of ``upright init --robot hobby`` — its DC motors on the battery,
  the MPU-6050 and encoder with their noise, bias walk, DLPF, range and LSB, the push at 5 s —
  at 200 Hz, with the config's 10 RK4 substeps a step and with 1; actions the duty LQR on the
  true state (the robots stand, so no step is a reset).
- CartPoleVectorEnv / CartPole-v1: random actions (one explicit Euler step a step, 50 Hz).
"""

from __future__ import annotations

import json
import os
import statistics
import time
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

import upright.gym  # noqa: F401  (registers the environments)
from upright import lqr
from upright.actuate.pwm import duty_model
from upright.app.template import config_template
from upright.gym.envs import BalanceEnv
from upright.gym.vector import BalanceVectorEnv

N, STEPS = 1_024, 400


def _config(substeps: int) -> dict:
    data = tomllib.loads(config_template("hobby"))
    data["scenario"]["substeps"] = substeps
    return data


def _gain(env: BalanceEnv | BalanceVectorEnv) -> np.ndarray:
    d = env.source.design
    return np.asarray(lqr(duty_model(d.robot, d.drive.motor, d.drive.battery.open_circuit,
                                     d.drive.motors), [1000, 1, 10, 1], 1.0).K)


def upright_vector(env: BalanceVectorEnv, K: np.ndarray) -> float:
    _, info = env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(STEPS):
        _, _, terminated, _, info = env.step(-(info["state"] @ K.T))
    elapsed = time.perf_counter() - start
    assert not terminated.any()
    return N * STEPS / elapsed


def cartpole_vector(env: CartPoleVectorEnv, actions: np.ndarray) -> float:
    env.reset(seed=0)
    start = time.perf_counter()
    for k in range(actions.shape[0]):
        env.step(actions[k])
    return N * actions.shape[0] / (time.perf_counter() - start)


def upright_single(env: BalanceEnv, K: np.ndarray, steps: int = 2000) -> float:
    _, info = env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        *_, info = env.step(-(K @ info["state"]))
    return steps / (time.perf_counter() - start)


def cartpole_single(env: gym.Env, steps: int = 2000) -> float:  # type: ignore[type-arg]
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def main(repeats: int = 5) -> None:
    ours = {S: BalanceVectorEnv(N, _config(S)) for S in (10, 1)}
    gains = {S: _gain(env) for S, env in ours.items()}
    theirs = CartPoleVectorEnv(num_envs=N)
    actions = np.random.default_rng(0).integers(0, 2, size=(2000, N))
    single, pole = BalanceEnv(_config(10)), gym.make("CartPole-v1").unwrapped
    for S, env in ours.items():  # compile, and warm
        upright_vector(env, gains[S])
    runs: dict[str, list[float]] = {}
    for _ in range(repeats):
        for S, env in ours.items():
            runs.setdefault(f"upright/Balance-v0 vector, {S} substeps", []).append(
                upright_vector(env, gains[S]))
        runs.setdefault("CartPoleVectorEnv", []).append(cartpole_vector(theirs, actions))
        runs.setdefault("upright/Balance-v0 single", []).append(upright_single(single,
                                                                             gains[10]))
        runs.setdefault("CartPole-v1 single", []).append(cartpole_single(pole))
    vector, single = (statistics.median(runs[name]) for name in ("CartPoleVectorEnv",
                                                                 "CartPole-v1 single"))
    result: dict[str, object] = {"cpu_count": os.cpu_count(), "repeats": repeats, "N": N}
    for name, values in runs.items():
        m = statistics.median(values)
        alone = name.endswith("single")
        base, what = (single, "CartPole-v1") if alone else (vector, "CartPoleVectorEnv")
        print(f"{name}: {m:.3g} env-steps/s [{min(values):.3g}, {max(values):.3g}]; "
              f"{m / base:.3f}× {what} (N = {1 if alone else N}, median of {repeats}, "
              "interleaved)")
        result[name] = {"median": m, "range": [min(values), max(values)]}
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "gym.json").write_text(json.dumps(result, indent=1) + "\n")

if __name__ == "__main__":
    main()
