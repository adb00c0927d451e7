"""The checks of a parsed config that :func:`upright.config.parse.parse_config` runs after
its tables validate: each collects its problems rather than stopping at the first, in the
words of the key as the user wrote it."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import TypeVar

import numpy as np

from upright.config.boards import arduino_wiring
from upright.config.runtime import check_hardware, check_runtime
from upright.config.setup import MAX_FORCE_SIGMA, DesignConfig
from upright.config.tables import ConfigFile
from upright.errors import ConfigError, DesignError, ParameterError
from upright.sense.sensors import SensorSuite
from upright.sim.simulate import Scenario

__all__ = ["Problems", "check_parts", "check_sensing", "script_problems"]

_T = TypeVar("_T")


class Problems:
    """Every problem a config's checks find (not only the first), each in the words of the
    key as the user wrote it."""

    def __init__(self, robot_table: str) -> None:
        self.found: list[str] = []
        self.robot_table = robot_table

    def attempt(self, build: Callable[[], _T], where: str = "") -> _T | None:
        """``build()``, or None with its error kept."""
        try:
            with np.errstate(over="raise", invalid="raise"):  # an overflow is an error here
                return build()
        except ParameterError as error:
            self.found.append(str(error.within(where) if where else error))
        except ConfigError as error:
            self.found.extend(error.problems)
        except DesignError as error:
            self.found.append(f"{where}: {error}" if where else str(error))
        except (ArithmeticError, np.linalg.LinAlgError) as error:  # finite but absurd values
            self.found.append(
                f"{where or self.robot_table}: the values give a model that cannot be computed "
                f"in double precision ({type(error).__name__}: {error}); expected the SI values "
                "of a real robot (masses of grams to tonnes, lengths of millimetres to metres)")
        return None


def check_parts(parsed: ConfigFile, scenario: Scenario | None, problems: Problems) -> None:
    """The tables of the parts that need no robot: the runtime, the hardware, the Arduino's
    wiring, the actuator's limit."""
    attempt = problems.attempt
    attempt(lambda: check_runtime(parsed.runtime, None if scenario is None else scenario.rate),
            "runtime")
    if parsed.hardware is not None:
        hardware = parsed.hardware
        attempt(lambda: check_hardware(hardware), "hardware")
    if parsed.arduino is not None:
        board = parsed.arduino
        full = parsed.battery.voltage if parsed.battery is not None else None
        attempt(lambda: arduino_wiring(board, full))
    force = parsed.actuator.max_force
    if force < 0:
        problems.found.append(f"actuator.max_force = {force}: expected a number >= 0 (N; 0 "
                              "means no limit)")


def script_problems(config: DesignConfig, parsed: ConfigFile, scenario: Scenario,
                     already: bool) -> list[str]:
    """The turning robot's script within the scenario: its last command before the end, and
    the waypoints' plan (planned only when nothing else was wrong: ``already``)."""
    found = []
    if parsed.command:
        last = parsed.command[-1].time
        if last >= scenario.duration:
            found.append(str(ParameterError(
                f"command[{len(parsed.command) - 1}].time", last,
                f"a time before the end of the scenario ({scenario.duration} s)")))
    if parsed.waypoint and not already and not found:
        plan = config.commands
        if plan.duration >= scenario.duration:
            found.append(str(ParameterError(
                "scenario.duration", scenario.duration,
                f"time to reach the last waypoint: its plan ends at {plan.duration:.3g} s")))
    return found


def check_sensing(config: DesignConfig, parsed: ConfigFile, scenario: Scenario,
                   problems: Problems) -> None:
    """The scenario's sensors (simulate, run --sim) and, with [hardware], the robot's (run),
    each with the estimator built on it."""

    def sensing(default: bool) -> SensorSuite | None:
        suite = config.sensors(default=default)
        if suite is not None:
            suite.check_rate(scenario.rate)
        return suite

    def estimating(suite: SensorSuite) -> None:
        t = parsed.estimator
        if not 0.0 < t.force_sigma <= MAX_FORCE_SIGMA:
            raise ParameterError("force_sigma", t.force_sigma, f"a standard deviation in (0, "
                                 f"{MAX_FORCE_SIGMA:g}] (N, or N·m on a two-wheeler)")
        config.estimator(t.kind, suite, scenario.rate)

    for default in (False, True) if parsed.hardware is not None else (False,):
        suite = problems.attempt(partial(sensing, default), "sensors")
        if suite is not None:
            problems.attempt(partial(estimating, suite), "estimator")
