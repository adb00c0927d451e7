"""Batches of robots against Gymnasium's native vectorised CartPole, at equal N (1,024 and
10,000), interleaved.

- upright.simulate_batch: the seed's robot under LQR, 10 s at 100 Hz with one RK4 substep per
  tick (so one robot-step = one control step = one RK4 step, like one env step), record="none",
  2 threads (numba prange) from 256 robots.
- Gymnasium CartPoleVectorEnv with N envs (its explicit Euler, 50 Hz), random actions, 2,000
  steps.
"""

from __future__ import annotations

import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

from upright import Robot, StateFeedback, lqr, simulate_batch

DURATION, RATE, SUBSTEPS = 10.0, 100.0, 1
SIZES = (1_024, 10_000)


def upright_batch(B: int) -> float:
    robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
    ctrl = StateFeedback.from_design(lqr(robot.linearize(), [1, 1, 10, 1], 1))
    rng = np.random.default_rng(0)
    X0 = np.zeros((B, 4))
    X0[:, 2] = rng.uniform(-0.2, 0.2, B)
    start = time.perf_counter()
    result = simulate_batch(robot, ctrl, x0=X0, duration=DURATION, rate=RATE, substeps=SUBSTEPS,
                            record="none")
    elapsed = time.perf_counter() - start
    assert not result.fell.any()
    return B * DURATION * RATE * SUBSTEPS / elapsed


def gymnasium_vector(n_envs: int = 1024, steps: int = 2000) -> float:
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    env = CartPoleVectorEnv(num_envs=n_envs)
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 2, size=(steps, n_envs))
    start = time.perf_counter()
    for k in range(steps):
        env.step(actions[k])
    elapsed = time.perf_counter() - start
    env.close()
    return n_envs * steps / elapsed


def main(repeats: int = 5) -> None:
    for B in SIZES:  # compile, and warm
        upright_batch(B)
        gymnasium_vector(B, steps=50)
    result: dict[str, object] = {"cpu_count": os.cpu_count(), "repeats": repeats}
    for B in SIZES:
        ours, theirs = [], []
        for _ in range(repeats):
            ours.append(upright_batch(B))
            theirs.append(gymnasium_vector(B))
        o, t = statistics.median(ours), statistics.median(theirs)
        print(f"N = {B}: upright simulate_batch (RK4) {o:.3g} robot-steps/s "
              f"[{min(ours):.3g}, {max(ours):.3g}]; gymnasium CartPoleVectorEnv (Euler) "
              f"{t:.3g} env-steps/s [{min(theirs):.3g}, {max(theirs):.3g}]; "
              f"ratio {o / t:.2f}× (median of {repeats}, interleaved)")
        result[str(B)] = {"upright": o, "upright_range": [min(ours), max(ours)],
                          "cartpole": t, "cartpole_range": [min(theirs), max(theirs)]}
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "batch.json").write_text(json.dumps(result, indent=1) + "\n")

if __name__ == "__main__":
    main()
