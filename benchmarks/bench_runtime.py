"""The runtime's timing on this machine: `upright run --sim` (sleep + spin, the full stack:
MPU-6050 model, EKF, LQR, the simulated robot) against a bare loop paced the same way that does
nothing, and one paced by sleep alone, interleaved, 10 s each at 200 Hz.

    python benchmarks/bench_runtime.py [ROUNDS]

The bare loops measure the machine (how late the OS and the hypervisor wake a process); the
runtime's lateness over theirs is what the runtime itself adds.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from upright.app.runtime_setup import simulated_runtime
from upright.config import parse_config
from upright.runtime import RealClock, Watchdog

RATE, SECONDS = 200.0, 10.0


def bare(spin: float) -> np.ndarray:
    clock, dt = RealClock(spin), 1.0 / RATE
    n = int(RATE * SECONDS)
    late = np.empty(n)
    t0 = clock.now()
    for k in range(n):
        clock.sleep_until(t0 + k * dt)
        late[k] = clock.now() - (t0 + k * dt)
    return late


def runtime() -> tuple[np.ndarray, str, dict[str, float]]:
    config = parse_config({"sensors": {"imu": {}, "encoder": {}}})
    loop = simulated_runtime(config, "lqr", log="/tmp/bench-runtime.uplog")
    loop.watchdog = Watchdog(max_late=1e9)  # measure the pauses, do not stop on them
    run = loop.run(SECONDS)
    stages = {name: float(np.percentile(v, 99)) for name, v in run.stage_times.items()}
    return run.lateness, run.reason, stages


def show(name: str, late: np.ndarray) -> None:
    p50, p99, p999 = np.percentile(late, [50, 99, 99.9]) * 1e3
    print(f"  {name:<22} p50 {p50:7.3f} ms  p99 {p99:7.3f} ms  p99.9 {p999:7.2f} ms  "
          f"max {late.max() * 1e3:6.1f} ms  late > 1 ms: {int((late > 1e-3).sum())}")


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    for r in range(rounds):
        print(f"round {r + 1} ({time.strftime('%H:%M:%S')})")
        late, reason, stages = runtime()
        show("upright run --sim", late)
        show("bare, sleep + spin", bare(0.001))
        show("bare, sleep only", bare(0.0))
        print("  runtime stages p99 (µs): " + ", ".join(f"{k} {v * 1e6:.0f}"
                                                     for k, v in stages.items()))
        print(f"  {reason}")


if __name__ == "__main__":
    main()
