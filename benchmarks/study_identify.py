"""Issue 26's study: identification on 50 random robots with realistic sensors, against the
hidden truth of each. Per robot:

- **imu**: a minute at rest of an MPU-6050 modelled from its datasheet, not from upright
  (tests/mpu6050_part.py: 1 kHz sampling, its filter, decimation, int16 registers, scale and
  bias), at a random (log rate, DLPF) — each axis's noise density;
- **swing**: the robot hung by its axle, let go from 30–40° (short robots clip the gyro's
  ±250 °/s register, at both rails), bare and with a known mass — l and I;
- **balance**: the robot's own design driving it for 15 s, its gyro's scale 3% off (either way,
  at random) — l and I, and the scale;
- **wheels**: a random gearmotor (mechanical time constant 5–15 ms) through a loop with a
  random latency (0–1 ms, given to the fit) and an 8-bit PWM (logged as applied) — k_A
  (tests/test_identify_wheels.py's ``quick_wheels``).

Writes benchmarks/results/identify_study.json: each quantity's worst relative error and how
often its 95% interval held the truth. Run: python benchmarks/study_identify.py [robots]
"""

from __future__ import annotations

import json
import math
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.mpu6050_part import still_log  # noqa: E402

from upright.app.template import config_template  # noqa: E402
from upright.config import parse_config  # noqa: E402
from upright.identify.balance import balance_log, channel_sigmas, fit_balance  # noqa: E402
from upright.identify.imu import identify_imu  # noqa: E402
from upright.identify.swing import fit_swing, identify_swing  # noqa: E402
from upright.identify.wheels import fit_wheels  # noqa: E402
from upright.plants.wheeled import WheeledRobot  # noqa: E402
from upright.sense.sensors import MPU6050, SensorSuite, WheelEncoder  # noqa: E402
from upright.sim.experiments import (  # noqa: E402
    quasistatic_and_dynamic,
    simulate_swing,
)

IMU_CASES = [(200, 94), (200, 44), (500, 94), (100, 21), (50, 94)]
SCRIPT = quasistatic_and_dynamic(peak=0.5, ramp=0.1, step=0.4, rest=0.5, hold=1.0)
OUT = ROOT / "benchmarks" / "results" / "identify_study.json"


def record(rows: dict[str, list[tuple[float, bool]]], name: str, value: float | None,
           truth: float, ci: Any) -> None:
    """One estimate against its truth: its relative error (inf when none was given) and
    whether its interval held the truth."""
    if value is None or ci is None:
        rows.setdefault(name, []).append((math.inf, False))
        return
    rows.setdefault(name, []).append((value / truth - 1.0, bool(ci[0] <= truth <= ci[1])))


def imu(seed: int, rows: dict[str, list[tuple[float, bool]]]) -> None:
    rng = np.random.default_rng(10_000 + seed)
    rate, bandwidth = IMU_CASES[seed % len(IMU_CASES)]
    y, truth = still_log(rng, 60.0, rate, bandwidth)
    fits = identify_imu(y, rate, bandwidth)
    for axis in ("accel_fwd", "accel_up", "gyro"):
        fit = fits[axis]
        record(rows, "imu density", fit.density, truth[axis], fit.density_ci)


def swing(seed: int, rows: dict[str, list[tuple[float, bool]]]) -> int:
    """The two swings of a random robot (short ones clip); returns the clipped samples."""
    rng = np.random.default_rng(20_000 + seed)
    m, l = rng.uniform(0.4, 2.0), rng.uniform(0.05, 0.2)
    robot = WheeledRobot(body_mass=m, com_height=l, body_inertia=m * l * l * rng.uniform(0.2, 1.0),
                         wheel_radius=rng.uniform(0.03, 0.06), wheel_mass=rng.uniform(0.05, 0.3),
                         rotor_inertia=rng.uniform(5e-8, 1e-6), gear_ratio=rng.uniform(20, 100))
    sensors = SensorSuite(imu=MPU6050(height=0.1),
                          encoder=WheelEncoder(48, robot.gear_ratio, robot.wheel_radius))
    assert robot.wheel_inertia is not None and sensors.encoder is not None
    turning = robot.wheel_inertia + robot.motors * robot.rotor_inertia
    L1 = (robot.I + m * l * l + turning) / (m * l)
    added = {"added_mass": rng.uniform(0.1, 0.3), "added_distance": L1 * rng.uniform(1.6, 2.4)}
    hang = {"pivot_viscous": rng.uniform(0.0, 3e-4), "pivot_coulomb": rng.uniform(0.0, 3e-4)}
    angle = math.radians(rng.uniform(30.0, 40.0))
    logs = [simulate_swing(robot, sensors, rate=200.0, seconds=7.0, angle=angle, rng=rng,
                           **hang, **extra) for extra in ({}, added)]
    fits = [fit_swing(log["t"], log["gyro"], encoder=log["encoder"],
                      step=sensors.encoder.radians_per_count) for log in logs]
    found = {e.name: e for e in identify_swing(fits[0], body_mass=m, turning_with=turning,
                                               loaded=fits[1], **added)}
    record(rows, "swing l", found["com_height"].value, l, found["com_height"].ci)
    record(rows, "swing I", found["body_inertia"].value, robot.I, found["body_inertia"].ci)
    full = sensors.imu.gyro.full_scale if sensors.imu is not None else math.inf
    return int(sum(np.count_nonzero(np.abs(log["gyro"]) >= 0.999 * full) for log in logs))


def balance(seed: int, rows: dict[str, list[tuple[float, bool]]]) -> str:
    """A random hobby-sized robot's own design driving it, its gyro's scale ±3% off."""
    rng = np.random.default_rng(30_000 + seed)
    data = tomllib.loads(config_template("hobby"))
    table = data["wheeled_robot"]
    m = float(table.get("body_mass", 0.5)) * rng.uniform(0.7, 1.4)
    l = float(table.get("com_height", 0.1)) * rng.uniform(0.7, 1.4)
    table.update(body_mass=m, com_height=l, body_inertia=m * l * l * rng.uniform(0.25, 0.6))
    config = parse_config(data)
    scale = float(rng.choice([-0.03, 0.03]))
    drawn = SensorSuite.reset

    def reset(self: SensorSuite, generator: np.random.Generator) -> Any:
        state = drawn(self, generator)
        state.scale[2] = 1.0 + scale
        return state

    SensorSuite.reset = reset  # type: ignore[method-assign]
    try:
        log = balance_log(config, seed=seed)
    except Exception as error:  # the experiment fell: said, not scored
        return f"no log: {error}"
    finally:
        SensorSuite.reset = drawn  # type: ignore[method-assign]
    suite = config.sensors(default=True)
    assert suite is not None and suite.imu is not None and suite.encoder is not None
    assert config.drive is not None
    fit = fit_balance(log["duty"], log["battery"], log["gyro"], log["accel_fwd"],
                      log["encoder"], rate=config.scenario.rate if config.scenario else 200.0,
                      robot=config.robot, motor=config.drive.motor,
                      imu_height=suite.imu.height, sigma=channel_sigmas(suite),
                      bandwidth=suite.imu.bandwidth)
    record(rows, "balance l", fit["com_height"].value, l, fit["com_height"].ci)
    record(rows, "balance I", fit["body_inertia"].value, config.robot.I, fit["body_inertia"].ci)
    s = fit["gyro_scale_error"]
    rows.setdefault("balance gyro scale (absolute)", []).append(
        ((s.value or math.inf) - scale, bool(s.ci is not None and s.ci[0] <= scale <= s.ci[1])))
    return "ok"


def wheels(seed: int, rows: dict[str, list[tuple[float, bool]]]) -> None:
    from tests.test_identify_wheels import quick_wheels

    rng = np.random.default_rng(40_000 + seed)
    tau, latency = rng.uniform(0.005, 0.015), rng.uniform(0.0, 0.001)
    log, truth, step = quick_wheels(50_000 + seed, latency, 255, tau)
    fit = fit_wheels(log["t"], log["duty"], log["battery"], log["encoder"], step=step,
                     latency=latency)
    record(rows, "wheels kA", fit["kA"].value, truth["kA"], fit["kA"].ci)


def main() -> None:
    robots = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    rows: dict[str, list[tuple[float, bool]]] = {}
    clipped, notes, clipped_robots = 0, [], []
    start = time.perf_counter()
    for seed in range(robots):
        imu(seed, rows)
        samples = swing(seed, rows)
        clipped += samples > 0
        clipped_robots.append(samples)
        said = balance(seed, rows)
        if said != "ok":
            notes.append(f"robot {seed}: {said}")
        wheels(seed, rows)
        print(f"robot {seed + 1}/{robots} ({time.perf_counter() - start:.0f} s)", flush=True)
    summary = {name: {"estimates": len(values),
                      "not_identified": sum(1 for e, _ in values if not math.isfinite(e)),
                      "worst_error": max([abs(e) for e, _ in values if math.isfinite(e)],
                                         default=math.inf),
                      "median_error": float(np.median([abs(e) for e, _ in values])),
                      "held": sum(h for _, h in values),
                      "held_fraction": sum(h for _, h in values) / len(values)}
               for name, values in rows.items()}
    result = {"robots": robots, "swings_that_clipped": clipped, "notes": notes,
              "seconds": time.perf_counter() - start, "quantities": summary,
              "each": {name: [[e, h] for e, h in values] for name, values in rows.items()},
              "clipped_robots": clipped_robots}
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    for name, row in summary.items():
        print(f"{name:32s} worst {100 * row['worst_error']:6.2f}%  median "
              f"{100 * row['median_error']:5.2f}%  held {row['held']}/{row['estimates']}  "
              f"not identified {row['not_identified']}")
    print(f"swings that clipped: {clipped} of {robots}; {notes}")


if __name__ == "__main__":
    main()
