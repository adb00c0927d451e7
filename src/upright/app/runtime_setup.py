"""A runtime from a config: the simulated robot (``upright run --sim``) or the real one, and
the real one running an identification experiment's open-loop script."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from upright.config.build import DesignConfig
from upright.config.real import wrap
from upright.config.tables import wheel_counts
from upright.errors import ConfigError
from upright.interfaces import Estimator
from upright.plants.disturbances import describe
from upright.runtime.clock import Clock, RealClock, VirtualClock
from upright.runtime.hal import Backend, HardwareBackend
from upright.runtime.loop import Runtime, Watchdog
from upright.runtime.simulated import SimulatedBackend
from upright.sim.tick import Reference

__all__ = ["experiment_loop", "experiment_runtime", "hardware_runtime", "simulated_runtime"]


def simulated_runtime(config: DesignConfig, controller: str = "lqr", *, virtual: bool = False,
                      log: str | Path | None = None, estimator: str | None = None,
                      reference: Reference = None, tuning: Any = None) -> Runtime:
    """The config's scenario, through the runtime, on a simulated robot: its ``[sensors]``
    and estimator, or without them the true state (what ``upright simulate`` runs);
    ``reference`` as :class:`~upright.runtime.loop.Runtime`'s."""
    scenario, tables = config.scenario, config.tables
    assert scenario is not None and tables is not None
    rate = config.rate
    suite = config.sensors()  # none: the true state is measured, as by `upright simulate`
    backend = SimulatedBackend(config.robot, suite, x0=scenario.x0, rate=rate,
                               duration=scenario.duration, substeps=scenario.substeps,
                               actuator=config.actuator, disturbances=scenario.disturbances,
                               seed=config.seed, tilt_limit=config.tilt_limit)
    clock: Clock = VirtualClock() if virtual else RealClock(tables.runtime.spin)
    kind = estimator or tables.estimator.kind
    return _runtime(config, backend,
                    None if suite is None else config.estimator(kind, suite, rate), controller,
                    clock, log, rate=rate, x0=list(scenario.x0),
                    label=f"{controller} (runtime, simulated)", reference=reference,
                    tuning=tuning)


def hardware_runtime(config: DesignConfig, controller: str = "lqr", *,
                     log: str | Path | None = None, reference: Reference = None,
                     excitation: dict[str, Any] | None = None, tuning: Any = None) -> Runtime:
    """The robot itself, wired as ``[hardware]`` says (needs the ``hardware`` extra); with
    an identification's ``excitation`` added to the controller's command if given."""
    backend, suite, rate = _robot(config, "to run on the robot")
    tables = config.tables
    assert tables is not None
    return _runtime(config, backend, config.estimator(tables.estimator.kind, suite, rate),
                    controller, RealClock(tables.runtime.spin), log, rate=rate,
                    x0=[0.0] * len(config.robot.state_names), label=f"{controller} (robot)",
                    reference=reference, excitation=excitation, tuning=tuning)


def experiment_runtime(config: DesignConfig, script: Any, *, log: str | Path | None = None,
                       guarded: bool = True) -> Runtime:
    """The robot itself running an identification experiment's open-loop ``script`` (a
    :class:`~upright.control.script.DutyScript`), through the safety layer when ``guarded``
    (the wheels off the ground; not the swing, which hangs upside down with its motors
    unplugged), logging its telemetry to ``log``."""
    backend, suite, rate = _robot(config, "to run the experiment on the robot")
    tables = config.tables
    assert tables is not None
    # the complementary filter: its tilt needs no model, which a robot held or hung breaks
    return experiment_loop(config, backend, script, log=log, guarded=guarded,
                           clock=RealClock(tables.runtime.spin),
                           estimator=config.estimator("complementary", suite, rate))


def _robot(config: DesignConfig, why: str) -> tuple[HardwareBackend, Any, float]:
    """The robot's backend as ``[hardware]`` wires it, its sensor suite and the loop rate."""
    from upright.drivers import build_backend

    tables = config.tables
    assert tables is not None
    if tables.hardware is None:
        raise ConfigError(f"hardware: a [hardware] table (pins, I²C bus) is needed {why}; "
                          "or use --sim")
    suite = config.sensors(default=True)
    assert suite is not None
    imu = tables.sensors.imu if tables.sensors is not None else None
    return (build_backend(tables.hardware, turning=config.turning, imu=imu,
                          counts=wheel_counts(tables)), suite,
            config.rate)


def experiment_loop(config: DesignConfig, backend: Backend, script: Any, *,
                    log: str | Path | None, guarded: bool, clock: Clock,
                    estimator: Estimator | None) -> Runtime:
    """The runtime of an experiment on ``backend`` (the robot, or a test's fake of it)."""
    assert config.tables is not None
    t = config.tables.runtime
    controller = wrap(script, None, config.tables.safety if guarded else None)
    meta = {"label": "identification experiment", "robot": config.robot.parameters,
            "plant": type(config.robot).__name__, "input": "duty", "force_limit": None,
            "disturbances": []}
    return Runtime(backend, estimator, controller, rate=config.rate,
                   x0=[0.0] * len(config.robot.state_names), clock=clock,
                   watchdog=Watchdog(t.max_late, t.sensor_timeout), log=log,
                   block_rows=t.block_rows, meta=meta, window=t.window,
                   on_log_failure=t.on_log_failure)


def _runtime(config: DesignConfig, backend: Backend, estimator: Estimator | None,
             controller: str,
             clock: Clock, log: str | Path | None, *, rate: float, x0: list[float],
             label: str, reference: Reference,
             excitation: dict[str, Any] | None = None, tuning: Any = None) -> Runtime:
    assert config.scenario is not None and config.tables is not None
    t = config.tables.runtime
    if reference is None and config.turning:
        reference = config.commands  # the [[command]] rows (none: it holds still)
    bounds = backend.bounds()
    meta = {"label": label, "robot": config.robot.parameters,
            "plant": type(config.robot).__name__,
            "input": "duty" if config.drive is not None else "force",
            "force_limit": (float(bounds.upper[0]) if math.isfinite(bounds.upper[0])
                            else None),
            "disturbances": [describe(d) for d in config.scenario.disturbances]}
    return Runtime(backend, estimator, config.controller(controller, excitation=excitation),
                   rate=rate,
                   x0=x0, clock=clock, watchdog=Watchdog(t.max_late, t.sensor_timeout),
                   log=log, block_rows=t.block_rows, meta=meta, reference=reference,
                   window=t.window, on_log_failure=t.on_log_failure, tuning=tuning)

