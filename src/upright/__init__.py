"""upright: from a balancing robot's physical parameters to a controller that keeps it upright.

The public API, in the loop's order of concerns: the model (:class:`Robot`, :class:`LinearModel`),
its reading (:func:`analyze`), and the design (:func:`lqr`, :func:`dlqr`, :func:`place`).
"""

import sys as _sys
from collections.abc import Sequence as _Sequence
from importlib import import_module as _import_module
from pathlib import Path as _Path
from types import ModuleType as _ModuleType
from typing import TYPE_CHECKING as _TYPE_CHECKING
from typing import Any as _Any

from upright import _moved
from upright.actuate.saturation import ForceNoise, Ideal, Saturation
from upright.control.analysis import (
    Analysis,
    Controllability,
    Mode,
    analyze,
    controllability_matrix,
)
from upright.control.controllers import PID, CascadePID, StateFeedback
from upright.control.design import (
    LqrDesign,
    PlaceDesign,
    PoleSensitivity,
    Weights,
    bryson,
    discretize,
    dlqr,
    gain_sweep,
    lqr,
    place,
    pole_sensitivity,
)
from upright.errors import ConfigError, DesignError, ParameterError, UprightError
from upright.estimate.filters import ComplementaryFilter, PassThrough, RawTilt, TiltKalman
from upright.estimate.kalman import (
    ExtendedKalmanFilter,
    KalmanFilter,
    LinearFilterModel,
    RobotFilterModel,
    noise_covariances,
)
from upright.interfaces import (
    Actuator,
    Bounds,
    Controller,
    Estimator,
    LinearModel,
    Plant,
    Sensor,
)
from upright.plants import DiffDriveRobot, Robot, WheeledRobot
from upright.plants.disturbances import ConstantForce, ConstantTorque, Push
from upright.sense.sensors import MPU6050, Axis, FullState, Imu, SensorSuite, WheelEncoder
from upright.sim import Scenario, simulate, simulate_batch
from upright.sim.metrics import Metrics, metrics
from upright.sim.results import SimResult

if _TYPE_CHECKING:
    from upright.app.report import DesignReport, design_report
    from upright.config.build import DesignConfig, load_config

from upright._version import __version__

_moved.install()  # the module paths of 0.1 (upright.metrics, upright.motors, ...) still import


class _Package(_ModuleType):
    """``import upright.metrics`` (an old path) binds the module to the package's attribute of
    that name; the public function :func:`metrics` keeps it, as it did in 0.1."""

    def __setattr__(self, name: str, value: _Any) -> None:
        if isinstance(value, _ModuleType) and name in _moved.MOVED_NAMES and name in __all__:
            return
        super().__setattr__(name, value)


_sys.modules[__name__].__class__ = _Package

# Imported on first use: the config's schema needs pydantic, the report rich (together
# ≈ 0.15 s that `import upright` need not pay).
_LAZY = {"DesignConfig": "upright.config", "load_config": "upright.config",
         "DesignReport": "upright.app.report", "design_report": "upright.app.report"}


def __getattr__(name: str) -> _Any:
    where = _LAZY.get(name)
    if where is None:
        raise AttributeError(f"module 'upright' has no attribute {name!r}")
    value = getattr(_import_module(where), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


def plot(results: SimResult | _Sequence[SimResult], path: str | _Path, *,
         title: str | None = None) -> _Path:
    """Tilt, position and force of one or several runs to a PNG (:func:`upright.app.viz.plot`;
    matplotlib is imported on the first call, not with upright)."""
    from upright.app.viz import plot as draw

    return draw(results, path, title=title)

__all__ = [
    "MPU6050",
    "PID",
    "Actuator",
    "Analysis",
    "Axis",
    "Bounds",
    "CascadePID",
    "ComplementaryFilter",
    "ConfigError",
    "ConstantForce",
    "ConstantTorque",
    "Controllability",
    "Controller",
    "DesignConfig",
    "DesignError",
    "DesignReport",
    "DiffDriveRobot",
    "Estimator",
    "ExtendedKalmanFilter",
    "ForceNoise",
    "FullState",
    "Ideal",
    "Imu",
    "KalmanFilter",
    "LinearFilterModel",
    "LinearModel",
    "LqrDesign",
    "Metrics",
    "Mode",
    "ParameterError",
    "PassThrough",
    "PlaceDesign",
    "Plant",
    "PoleSensitivity",
    "Push",
    "RawTilt",
    "Robot",
    "RobotFilterModel",
    "Saturation",
    "Scenario",
    "Sensor",
    "SensorSuite",
    "SimResult",
    "StateFeedback",
    "TiltKalman",
    "UprightError",
    "Weights",
    "WheelEncoder",
    "WheeledRobot",
    "__version__",
    "analyze",
    "bryson",
    "controllability_matrix",
    "design_report",
    "discretize",
    "dlqr",
    "gain_sweep",
    "load_config",
    "lqr",
    "metrics",
    "noise_covariances",
    "place",
    "plot",
    "pole_sensitivity",
    "simulate",
    "simulate_batch",
]
