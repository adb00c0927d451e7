"""The estimators a config can name: one registry, :data:`KINDS`, that the config's
``[estimator] kind``, ``upright export``, the margins (:mod:`upright.robust.loops`), the CLI's
choices and the tests all read. A new estimator is one row here (and its own module):
``docs/adding-a-block.md`` walks through it.

Each row says how to build the estimator from the sensors, the robot the filter believes, the
loop's rate and the ``[estimator]`` table, and what the rest of upright can do with it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from upright.errors import ConfigError, ParameterError
from upright.estimate.filters import ComplementaryFilter, RawTilt, TiltKalman
from upright.estimate.kalman import (
    ExtendedKalmanFilter,
    KalmanFilter,
    LinearFilterModel,
    RobotFilterModel,
    SteadyStateKalman,
    noise_covariances,
)
from upright.sense.sensors import SensorSuite

if TYPE_CHECKING:
    from upright.config.tables import EstimatorTable

__all__ = ["KINDS", "EstimatorKind", "build_estimator", "names", "section"]

_T = TypeVar("_T")


@dataclass(frozen=True)
class EstimatorKind:
    """One estimator upright can build from a config, and what it does with it."""

    build: Callable[[SensorSuite, Any, float, EstimatorTable], Any]
    """(sensors, the robot the filter believes, rate Hz, the [estimator] table) → the
    estimator, its errors naming the table's keys."""
    summary: str
    """One line for the CLI's help and the docs."""
    exported: bool = False
    """``upright export`` writes it as C (a microcontroller runs it)."""
    model_based: bool = False
    """A filter on the robot's model: the margins linearise it from that model (the others
    from their own update)."""
    linearised: bool = True
    """The margins can build its loop (a model-based filter, or one of the tilt filters whose
    update they differentiate); a new kind without a linearisation says False, and the
    margins of its config are the state feedback's alone."""


def section(name: str, build: Callable[[], _T],
            keys: dict[str, tuple[str, Any, str]] | None = None) -> _T:
    """``build()``, its errors named as the table ``name`` has them: a library field that
    the table writes under another key, or in other units, is given by ``keys`` as
    {field: (the table's key, the value written there, what it expects)}."""
    try:
        return build()
    except ParameterError as error:
        if keys and error.field in keys:
            key, value, expected = keys[error.field]
            error = ParameterError(key, value, expected)
        raise ConfigError(str(error.within(name))) from None


def _ekf(suite: SensorSuite, robot: Any, rate: float, t: EstimatorTable) -> Any:
    Q, R = noise_covariances(suite, robot, rate, force_sigma=t.force_sigma)
    return ExtendedKalmanFilter(RobotFilterModel(robot, suite), Q, R, channels=suite.channels)


def _kalman(suite: SensorSuite, robot: Any, rate: float, t: EstimatorTable) -> Any:
    Q, R = noise_covariances(suite, robot, rate, force_sigma=t.force_sigma)
    return KalmanFilter(LinearFilterModel.from_robot(robot, suite, 1.0 / rate), Q, R)


def _steady(suite: SensorSuite, robot: Any, rate: float, t: EstimatorTable) -> Any:
    Q, R = noise_covariances(suite, robot, rate, force_sigma=t.force_sigma)
    return SteadyStateKalman(LinearFilterModel.from_robot(robot, suite, 1.0 / rate), Q, R)


def _complementary(suite: SensorSuite, robot: Any, rate: float, t: EstimatorTable) -> Any:
    return section("estimator", lambda: ComplementaryFilter(
        suite, tau=t.tau, velocity_filter=t.velocity_filter))


def _tilt_kalman(suite: SensorSuite, robot: Any, rate: float, t: EstimatorTable) -> Any:
    degree = (math.pi / 180.0) ** 2  # the TKJ library's angles are in degrees
    return section("estimator", lambda: TiltKalman(
        suite, q_angle=t.q_angle * degree, q_bias=t.q_bias * degree,
        r_measure=t.r_measure * degree, velocity_filter=t.velocity_filter), {
            name: (name, getattr(t, name),  # the three fields, named as the table has them
                   f"a number {'> 0' if name == 'r_measure' else '>= 0'} (the TKJ "
                   "library's units: degrees)")
            for name in ("q_angle", "q_bias", "r_measure")})


def _raw(suite: SensorSuite, robot: Any, rate: float, t: EstimatorTable) -> Any:
    return section("estimator", lambda: RawTilt(suite, velocity_filter=t.velocity_filter))


KINDS: dict[str, EstimatorKind] = {
    "ekf": EstimatorKind(_ekf, "the extended Kalman filter on the robot's nonlinear model",
                         model_based=True),
    "kalman": EstimatorKind(_kalman, "the Kalman filter on the model linearised about upright",
                            exported=True, model_based=True),
    "steady_kalman": EstimatorKind(_steady, "the Kalman filter's steady-state gain (no "
                                   "covariance to update: what a float MCU runs)",
                                   exported=True, model_based=True),
    "complementary": EstimatorKind(_complementary, "the complementary filter of the gyro and "
                                   "the accelerometer's tilt"),
    "tilt_kalman": EstimatorKind(_tilt_kalman, "the two-state tilt and gyro-bias Kalman filter "
                                 "of balancing-robot firmware (the TKJ library's)",
                                 exported=True),
    "raw": EstimatorKind(_raw, "the accelerometer's tilt and the gyro, unfiltered"),
}
"""Every estimator a config can name, in the order the docs and the help list them."""


def names(*, exported: bool | None = None, model_based: bool | None = None,
          linearised: bool | None = None) -> tuple[str, ...]:
    """The registry's names (now: a kind registered later is in them), those with the given
    properties."""
    return tuple(name for name, kind in KINDS.items()
                 if (exported is None or kind.exported == exported)
                 and (model_based is None or kind.model_based == model_based)
                 and (linearised is None or kind.linearised == linearised))


def build_estimator(kind: str, suite: SensorSuite, robot: Any, rate: float,
                    table: EstimatorTable) -> Any:
    """The estimator ``kind`` of the seed's or the two-wheeler's 4 states."""
    if kind not in KINDS:
        raise ConfigError(f"estimator = {kind!r}: expected one of {', '.join(KINDS)}")
    return KINDS[kind].build(suite, robot, rate, table)
