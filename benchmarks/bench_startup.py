"""What a user feels: whole commands in fresh processes, warm numba cache, against the bare
imports measured in the same run (interleaved, repeated; medians and [min, max]).

Baselines: ``import numpy, scipy.linalg`` (for ``import upright``) and
``import numpy, scipy.linalg, matplotlib.pyplot`` (for the commands, which draw figures).
Targets (issue 11): ``import upright`` ≤ 1.5× its baseline; ``upright simulate`` on the
``upright init`` config ≤ 2.5×; ``upright run --sim --virtual --duration 10`` ≤ 3×; README
example 2 (the EKF run, 10 simulated seconds) as a fresh script ≥ 100× real time overall.
``upright design`` and ``upright demo`` are reported beside them.

    python benchmarks/bench_startup.py [--repeats N] [--no-demo] [--before SRC]

``--before SRC`` times ``upright simulate`` and ``upright run`` of another checkout's ``src``
(e.g. a ``git worktree`` of the previous release) beside these, interleaved.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PY = sys.executable
UPRIGHT = [PY, "-m", "upright"]
EXAMPLE_2 = """
from upright import (MPU6050, ExtendedKalmanFilter, Push, Robot, RobotFilterModel, SensorSuite,
                     StateFeedback, WheelEncoder, lqr, metrics, noise_covariances, simulate)

robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
sensors = SensorSuite(imu=MPU6050(height=0.1), encoder=WheelEncoder(1000, 1.0, 0.04))
Q, R = noise_covariances(sensors, robot, rate=200.0)
ekf = ExtendedKalmanFilter(RobotFilterModel(robot, sensors), Q, R, channels=sensors.channels)
run = simulate(robot, StateFeedback.from_design(lqr(robot.linearize(), [1, 1, 10, 1], 1)),
               x0=[0, 0, 0, 0], duration=10.0, sensors=sensors, estimator=ekf, seed=1,
               disturbances=[Push(time=2.0, impulse=0.5)])
print(run.reason, metrics(run).estimation_rms[2], ekf.gyro_bias)
"""


def timed(argv: list[str], cwd: Path, env: dict[str, str] | None = None) -> float:
    start = time.perf_counter()
    done = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, check=False, env=env)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({done.returncode}): {done.stderr[-500:]}")
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--no-demo", action="store_true", help="leave out upright demo (≈ 20 s)")
    parser.add_argument("--before", type=Path, help="another checkout's src, timed beside")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="upright-startup-"))
    subprocess.run([*UPRIGHT, "init", "robot.toml"], cwd=work, check=True, capture_output=True)
    (work / "example2.py").write_text(EXAMPLE_2)
    commands: dict[str, list[str]] = {
        "import numpy, scipy.linalg": [PY, "-c", "import numpy, scipy.linalg"],
        "import numpy, scipy.linalg, matplotlib.pyplot":
            [PY, "-c", "import numpy, scipy.linalg, matplotlib.pyplot"],
        "import upright": [PY, "-c", "import upright"],
        "upright design robot.toml": [*UPRIGHT, "design", "robot.toml"],
        "upright simulate robot.toml": [*UPRIGHT, "simulate", "robot.toml", "--out", "sim"],
        "upright run --sim --virtual --duration 10":
            [*UPRIGHT, "run", "robot.toml", "--sim", "--virtual", "--duration", "10",
             "--force", "--log", "rt.uplog"],  # run keeps an existing log unless --force
        "README example 2 (10 s simulated)": [PY, "example2.py"],
    }
    if not args.no_demo:
        commands["upright demo"] = [*UPRIGHT, "demo", "--out", "demo"]
    envs: dict[str, dict[str, str] | None] = {name: None for name in commands}
    if args.before is not None:
        before = {**os.environ, "PYTHONPATH": str(args.before.resolve())}
        for name in ("upright simulate robot.toml", "upright run --sim --virtual --duration 10"):
            commands[f"{name} (before)"] = [*commands[name][:-1], commands[name][-1] + "-b"]
            envs[f"{name} (before)"] = before
    for name, argv in commands.items():  # warm the caches (numba's, the OS's): not timed
        timed(argv, work, envs[name])
    times: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(args.repeats):
        for name, argv in commands.items():
            times[name].append(timed(argv, work, envs[name]))
    med = {name: statistics.median(samples) for name, samples in times.items()}
    bare = med["import numpy, scipy.linalg"]
    base = med["import numpy, scipy.linalg, matplotlib.pyplot"]
    print(f"fresh processes, warm cache; median of {args.repeats} [min, max]")
    for name, samples in times.items():
        ref, ref_name = (bare, "numpy+scipy") if name == "import upright" else (base, "baseline")
        print(f"  {name:48s} {med[name]:7.3f} s  [{min(samples):.3f}, {max(samples):.3f}]"
              f"  {med[name] / ref:5.2f}× {ref_name}")
    speed = 10.0 / med["README example 2 (10 s simulated)"]
    print(f"  README example 2 runs {speed:.0f}× real time overall (start-up included)")
    targets = [("import upright ≤ 1.5×", med["import upright"] / bare <= 1.5),
               ("upright simulate ≤ 2.5×", med["upright simulate robot.toml"] / base <= 2.5),
               ("upright run --sim --virtual ≤ 3×",
                med["upright run --sim --virtual --duration 10"] / base <= 3.0),
               ("README example 2 ≥ 100× real time", speed >= 100.0)]
    for what, met in targets:
        print(f"  target {what:36s} {'met' if met else 'MISSED'}")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
