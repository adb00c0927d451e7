"""What a config may ask of upright: the largest runs, the plausible ranges of a robot's
parameters (a unit slip named), the quantities written twice that disagree."""

from __future__ import annotations

import math
from typing import Any

from upright.config.tables import (
    ConfigFile,
)
from upright.errors import ParameterError
from upright.presets import TURNING_Q

MAX_ROWS = 10_000
"""``[[command]]`` rows or ``[[waypoint]]`` points a config may hold."""


PLAUSIBLE = {"com_height": (0.01, 2.0, "m"), "body_mass": (0.05, 200.0, "kg"),
             "base_mass": (0.01, 500.0, "kg"), "wheel_radius": (0.005, 0.5, "m"),
             "wheel_mass": (0.001, 20.0, "kg"), "track_width": (0.02, 2.0, "m")}
"""What any balancing robot or cart-pole has (from a 5 cm toy to a Segway): beyond it, a unit
has slipped far more often than someone built such a robot."""


def _implausible(tables: ConfigFile) -> list[str]:
    """A warning for each robot value beyond :data:`PLAUSIBLE`, naming the likely slip
    (centimetres or millimetres typed as metres, grams as kilograms): ``com_height = 8``
    passed and simulated a robot 8 m tall."""
    found = []
    for name, table in (("robot", tables.robot), ("wheeled_robot", tables.wheeled_robot)):
        if table is None:
            continue
        for key, (low, high, unit) in PLAUSIBLE.items():
            value = getattr(table, key, None)
            if not isinstance(value, int | float) or low <= value <= high:
                continue
            slip = ""
            slips = (((100.0, "centimetres"), (1000.0, "millimetres")) if unit == "m"
                     else ((1000.0, "grams"),))
            for factor, what in slips:
                if value > high and low <= value / factor <= high:
                    slip = f" — {what}? {value:g} {what} is {value / factor:g} {unit}"
                    break
            found.append(f"{name}.{key} = {value:g} {unit}: beyond any balancing robot's "
                         f"({low:g}–{high:g} {unit}){slip}")
    return found


def _disagreeing(tables: ConfigFile) -> list[str]:
    """A quantity written twice with two values: the wheel's radius in [wheeled_robot] and
    again in [sensors.encoder] (on hardware the odometry is off by their ratio, and the
    simulator, which reads the encoder's, cannot show it; the gear ratios may differ rightly:
    an encoder on the wheel's axle counts through none of the motor's gearbox), and the
    counts a wheel turn in [hardware] against [sensors.encoder]'s counts × gear ratio."""
    found = []
    robot = tables.wheeled_robot
    encoder = tables.sensors.encoder if tables.sensors is not None else None
    if robot is not None and encoder is not None and encoder.mount == "motor":
        mine, theirs = robot.wheel_radius, encoder.wheel_radius
        if not math.isclose(mine, theirs, rel_tol=1e-9):
            found.append(f"sensors.encoder.wheel_radius = {theirs:g} and "
                         f"wheeled_robot.wheel_radius = {mine:g}: one robot, two values; on "
                         f"the robot its distance is off by {theirs / mine:.4g}× (the "
                         "simulator reads the encoder's): make them equal")
    hardware = tables.hardware
    if (hardware is not None and hardware.wheel_counts_per_rev is not None
            and encoder is not None and encoder.mount == "motor"):
        counts = encoder.counts_per_rev * encoder.gear_ratio
        if not math.isclose(hardware.wheel_counts_per_rev, counts, rel_tol=1e-9):
            found.append(f"hardware.wheel_counts_per_rev = {hardware.wheel_counts_per_rev:g} "
                         f"and sensors.encoder's counts_per_rev × gear_ratio = {counts:g}: "
                         f"on the robot x is off by {counts / hardware.wheel_counts_per_rev:.4g}"
                         "× what the simulator shows; leave wheel_counts_per_rev out (it is "
                         "then the encoder's)")
    return found


MAX_RATE, MAX_SUBSTEPS, MAX_DELAY = 100_000.0, 10_000, 10_000
"""The loop's rate (Hz), RK4 steps per period, and ticks of delay a scenario may ask for."""


MAX_TICKS = 10_000_000
"""Control ticks a scenario may ask for (duration × rate): 14 h at 200 Hz."""


MAX_STEPS = 100_000_000
"""Physics steps a scenario may ask for (ticks × substeps)."""


def turning_weights(Q: Any, R: Any) -> tuple[Any, Any]:
    """The two-wheeler's weights — a diagonal of 4, one R — for the robot that turns: the yaw's
    weights of :data:`~upright.presets.TURNING_Q` appended, R for each wheel (a hobbyist who
    adds ``track_width`` to the two-wheeler's config keeps its tuning; ``check`` says so)."""
    if _is_flat(Q, 4):
        Q = [*Q, *TURNING_Q[4:]]
    if isinstance(R, int | float) and not isinstance(R, bool):
        R = [float(R), float(R)]
    elif _is_flat(R, 1):
        R = [float(R[0]), float(R[0])]
    return Q, R


def _is_flat(value: Any, n: int) -> bool:
    return (isinstance(value, list) and len(value) == n
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value))


def work_problems(ticks: int, rate: float, substeps: int, delay: int, *,
                  sensed: bool) -> list[str]:
    """What a scenario asks the simulator to do, against the limits above and the memory
    its records would need (:func:`upright.sim.simulate.record_bytes`: the substep record of
    ``simulate``, with the four channels of an IMU and encoder when ``sensed``, against a
    quarter of the machine's memory); one line per problem."""
    from upright.sim.simulate import default_memory_limit, record_bytes

    found = []
    if rate > MAX_RATE:
        found.append(ParameterError("scenario.rate", rate, f"at most {MAX_RATE:g} Hz"))
    if ticks > MAX_TICKS:
        found.append(ParameterError("scenario.duration", f"{ticks} ticks at {rate:g} Hz",
                                    f"at most {MAX_TICKS:,} ticks (duration × rate)"))
    if substeps > MAX_SUBSTEPS:
        found.append(ParameterError("scenario.substeps", substeps, f"at most {MAX_SUBSTEPS}"))
    elif ticks <= MAX_TICKS and ticks * substeps > MAX_STEPS:
        found.append(ParameterError("scenario.substeps", substeps,
                                    f"at most {MAX_STEPS:,} physics steps in all (duration × "
                                    f"rate × substeps = {ticks * substeps:,})"))
    if delay > min(MAX_DELAY, ticks - 1):
        found.append(ParameterError("scenario.delay_ticks", delay,
                                    f"fewer ticks than the run has ({ticks}) and at most "
                                    f"{MAX_DELAY}"))
    need = record_bytes("substeps", 1, ticks, substeps, 4 if sensed else 0)
    limit = default_memory_limit()
    if not found and need > limit:
        found.append(ParameterError("scenario.duration", f"{need / 2**30:.3g} GiB of records",
                                    f"a run whose records fit in {limit / 2**30:.3g} GiB (a "
                                    "quarter of this machine's memory): a shorter duration, a "
                                    "lower rate or fewer substeps"))
    return [str(error) for error in found]


def _x0_checked(x0: list[float], n: int = 4) -> list[float]:
    if n == 6 and len(x0) == 4:
        return [*x0, 0.0, 0.0]  # heading and yaw rate 0
    if len(x0) != n:
        if n == 6:
            raise ParameterError("x0", x0, "6 numbers [x, x_dot, theta, theta_dot, psi, "
                                 "psi_dot] (SI), or the first 4")
        raise ParameterError("x0", x0, "4 numbers [x, x_dot, theta, theta_dot] (SI)")
    return x0
