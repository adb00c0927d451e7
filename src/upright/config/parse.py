"""TOML configuration → validated objects.

Tables (every key optional; the defaults are the seed's worked example and a pushed scenario):

- ``[robot]``: the :class:`~upright.Robot` parameters, SI.
- ``[lqr]``: ``Q`` (its diagonal, or a 4 × 4 nested list) and ``R`` (a number or [[R]]).
- ``[scenario]``: ``x0`` (4 numbers, SI), ``duration`` (s), ``rate`` (Hz), ``substeps``,
  ``delay_ticks``, ``seed``, ``tilt_limit_deg`` (the floor).
- ``[actuator]``: ``max_force`` (N); absent table or ``max_force = 0``: no limit.
- ``[pid]``: ``kp``, ``ki``, ``kd``, ``derivative`` ("filtered" | "measured"),
  ``derivative_filter`` (s), ``anti_windup`` ("clamping" | "back-calculation" | "none"),
  ``output_limit`` (N, symmetric).
- ``[cascade]``: ``inner_kp``, ``inner_ki``, ``inner_kd``, ``outer_kp``, ``outer_ki``,
  ``outer_kd``, ``max_tilt_deg``, ``outer_every``.
- ``[place]``: ``poles`` (4 real numbers, or [re, im] pairs for a conjugate pair).
- ``[sensors.imu]``: ``part`` ("mpu6050"), ``height`` (m), ``bandwidth`` (Hz), ``calibrated``;
  ``[sensors.encoder]``: ``counts_per_rev``, ``gear_ratio``, ``wheel_radius`` (m), ``mount``
  ("motor" | "rail"). Without ``[sensors]`` the controller sees the true state.
- ``[estimator]``: ``kind`` ("ekf" | "kalman" | "steady_kalman" | "complementary" |
  "tilt_kalman" | "raw"),
  ``tau`` (s, complementary), ``force_sigma`` (N, the Kalman filters' process noise).
- ``[[disturbance]]``: ``kind`` = "push" (``time``, ``impulse`` N·s), "force" (``start``,
  ``end``, ``force`` N) or "torque" (``start``, ``end``, ``torque`` N·m); pushes and forces
  take ``height`` (m above the axle, default the centre of mass).
- The robot that turns (``[wheeled_robot] track_width``, :mod:`upright.config.real`): ``[lqr]``
  weighs its 6 states and 2 torques (default Q = diag(1, 1, 10, 1, 1, 1), R = diag(100, 100)),
  ``x0`` has 6 numbers (or 4: heading and yaw rate 0), the controllers are "lqr"
  (:class:`~upright.control.drive.DriveController`) and "cascade" (its loops with the LQR's
  gains, :meth:`~upright.control.drive.DriveCascade.from_lqr`), the estimator carries the
  heading (:class:`~upright.estimate.odometry.Odometry` around ``kind`` on the pitch), and
  ``[[command]]`` rows (``time`` s, ``speed`` m/s, ``yaw_rate`` rad/s, each held until the
  next) are what it is told to do, within ``[drive]``'s limits; or ``[[waypoint]]`` points
  (``x``, ``y`` m; ``speed``, ``yaw_rate``) to drive to in turn
  (:meth:`~upright.control.reference.ScriptCommands.waypoints`).

Unknown keys, wrong types, inf and nan are errors; every error names its path in the file
(``robot.base_mass``, ``disturbance[1].time``) and the value it had.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from pydantic import ValidationError

from upright._checks import FloatArray, positive
from upright.actuate.motors import BatteryMonitor, MotorDrive
from upright.actuate.saturation import Saturation
from upright.config.checks import Problems, check_parts, check_sensing, script_problems
from upright.config.controllers import cascade_law, pid_law
from upright.config.estimators import section as _section
from upright.config.limits import (
    MAX_ROWS,
    _x0_checked,
    turning_weights,
    work_problems,
)
from upright.config.messages import (
    _beyond,
    _failed,
    _problems,
)
from upright.config.real import (
    real_robot,
)
from upright.config.runtime import HardwareTable
from upright.config.setup import (
    DesignConfig,
)
from upright.config.tables import (
    ConfigFile,
    DisturbanceTable,
)
from upright.control.design import lqr, weight_Q, weight_R
from upright.errors import ConfigError, DesignError, ParameterError, UprightError
from upright.interfaces import Actuator
from upright.plants.diffdrive import DiffDriveRobot
from upright.plants.disturbances import ConstantForce, ConstantTorque, Disturbance, Push
from upright.plants.robot import Robot
from upright.presets import TURNING_Q, TURNING_R
from upright.sim.simulate import Scenario, tick_count


def derived_tables(robot: Any, drive: MotorDrive | None, Q: FloatArray, R: FloatArray
                   ) -> dict[str, dict[str, Any]]:
    """The [pid], [cascade] and [place] defaults of this robot, from its LQR (these weights, on
    the plant its controllers drive: with motors, :func:`~upright.actuate.pwm.damped_model`):

    - [cascade]: the cascade that equals the LQR while nothing saturates
      (:meth:`~upright.control.controllers.CascadePID.from_state_feedback`: inner PD on the
      tilt k₃, k₄; outer PD on the position −k₁/k₃, −k₂/k₃), so it has the LQR's margins;
    - [pid]: the PD on the tilt (k_p = k₃, k_d = k₄) with an integral that stands in for half
      the LQR's speed feedback: accelerating steadily, the robot leans κ = θ/ẍ (from the
      model: 1/(A₁₂ − B₁A₃₂/B₃)), so ∫θ dt ≈ κ ẋ and k_i = |k₂/κ|/2 (measured: the hobby robot
      and a 0.6 kg one with its centre of mass at 8 cm stay up through the push, within
      0.55 m; with the whole k₂/κ both rock). Only on the estimate, though: on the true state,
      or with a measured battery, both fall through the push (the EKF's error under the
      fixed battery belief grows with the speed and feeds the speed back; issue 24's note).
      A PID on the tilt alone holds no position, which the runs' verdict says when it drifts;
    - [place]: the LQR's closed-loop poles, to move from.

    On the seed's own robot [pid] and [cascade] keep the tutorial's hand-tuned gains (its
    lessons are about them); its [place] is derived too (the hand-picked −10, −8, −2 ± 1j fell
    through the seed's scenario, sensors and 5 N limit)."""
    from upright.actuate.pwm import design_model
    from upright.presets import SEED

    seed = robot == SEED and drive is None
    model = design_model(robot, drive)
    design = lqr(model, Q, R)
    k = [float(v) for v in design.K[0]]
    poles: list[Any] = []
    for p in sorted(design.poles, key=lambda z: (z.real, z.imag)):
        poles.append(float(p.real) if abs(p.imag) < 1e-9 * max(abs(p), 1.0)
                     else [float(p.real), float(p.imag)])
    if seed:
        return {"place": {"poles": poles}}
    A, B = np.asarray(model.A, dtype=np.float64), np.asarray(model.B, dtype=np.float64)[:, 0]
    lean = 1.0 / (A[1, 2] - B[1] * A[3, 2] / B[3])  # θ per ẍ, accelerating steadily
    return {"pid": {"kp": k[2], "ki": 0.5 * abs(k[1] / lean), "kd": k[3]},
            "cascade": {"inner_kp": k[2], "inner_ki": 0.0, "inner_kd": k[3],
                        "outer_kp": -k[0] / k[2], "outer_ki": 0.0, "outer_kd": -k[1] / k[2]},
            "place": {"poles": poles}}


def _with_derived(parsed: ConfigFile, data: dict[str, Any],
                  derived: dict[str, dict[str, Any]]) -> ConfigFile:
    """``parsed`` with the derived defaults for the keys its file did not write."""
    update = {}
    for table, values in derived.items():
        written = data.get(table, {}) if isinstance(data.get(table), dict) else {}
        given = {key: value for key, value in values.items() if key not in written}
        if given:
            update[table] = getattr(parsed, table).model_copy(update=given)
    return parsed.model_copy(update=update) if update else parsed


_T = TypeVar("_T")


def _computable(model: Any, table: str) -> Any:
    """The linearised model, if double precision can design with it (its A and B finite and
    below 1e100: powers of A up to A³ are taken for controllability)."""
    largest = max(float(np.max(np.abs(model.A))), float(np.max(np.abs(model.B))))
    if not math.isfinite(largest) or largest > 1e100:
        raise DesignError(f"{table}: the linearised model has entries up to {largest:.3g}, "
                          "beyond what double precision can design with; expected the SI "
                          "values of a real robot (masses of grams to tonnes, lengths of "
                          "millimetres to metres)")
    return model


def parse_config(data: dict[str, Any], *, source: str = "config") -> DesignConfig:
    """Validate a parsed TOML document; errors name ``source`` and the key's path.

    Every problem is looked for, not only the first: the :class:`ConfigError` raised lists
    them all in ``problems`` (its message is the first, and how many more there are)."""
    for key in ("command", "waypoint"):  # bounded before the rows are validated one by one
        rows = data.get(key) if isinstance(data, dict) else None
        if isinstance(rows, list) and len(rows) > MAX_ROWS:
            raise ConfigError(f"{source}: {key}: {len(rows):,} rows: expected at most "
                              f"{MAX_ROWS:,} in a config (a longer script goes in a CSV: run "
                              "--commands)")
    try:
        parsed = ConfigFile.model_validate(data)
    except ValidationError as error:
        raise _failed(source, _problems(error) + _beyond(data, error, source)) from None
    robot_table = "wheeled_robot" if "wheeled_robot" in data else "robot"
    problems = Problems(robot_table)
    found, attempt = problems.found, problems.attempt
    built = attempt(lambda: _robot(parsed, data))
    turning = parsed.wheeled_robot is not None and parsed.wheeled_robot.track_width is not None
    n, m = (6, 2) if turning else (4, 1)
    written = data.get("lqr", {}) if isinstance(data.get("lqr"), dict) else {}
    Q_value = parsed.lqr.Q if "Q" in written or not turning else list(TURNING_Q)
    R_value = parsed.lqr.R if "R" in written or not turning else list(TURNING_R)
    if turning:  # a two-wheeler's weights, its track since given: the turning robot's yaw too
        Q_value, R_value = turning_weights(Q_value, R_value)
    Q = attempt(lambda: _weight("Q", Q_value, lambda value: weight_Q(value, n), n))
    R = attempt(lambda: _weight("R", R_value, lambda value: weight_R(value, m), m))
    found.extend(_driving_problems(parsed, turning))
    model = None
    if built is not None and Q is not None and R is not None:
        robot = built[0]
        model = attempt(lambda: _computable(robot.linearize(), robot_table))
        if model is not None:
            attempt(lambda: lqr(model, Q, R), "lqr")
    sc = parsed.scenario
    scenario = attempt(lambda: _scenario(parsed, wrote_disturbances="disturbance" in data,
                                         n=n, wrote_x0="x0" in data.get("scenario", {})))
    tilt = attempt(lambda: math.radians(positive("tilt_limit_deg", sc.tilt_limit_deg, "deg")),
                   "scenario")
    check_parts(parsed, scenario, problems)
    if (built is None or Q is None or R is None or scenario is None or tilt is None
            or model is None):
        attempt(lambda: pid_law(parsed.pid))  # the tables that need no robot are checked still
        attempt(lambda: cascade_law(parsed.cascade))
        raise _failed(source, found)
    robot, drive = built
    if not turning:  # the controllers' tables: what the file leaves out, from the robot
        derived = attempt(lambda: derived_tables(robot, drive, Q, R))
        if derived is not None:
            parsed = _with_derived(parsed, data, derived)
    force = parsed.actuator.max_force
    actuator: Actuator | None = Saturation(force) if force > 0 else None
    if drive is not None:
        actuator = drive
    config = DesignConfig(robot=robot, Q=Q, R=R, scenario=scenario, actuator=actuator,
                          tables=parsed, seed=sc.seed, delay_ticks=sc.delay_ticks,
                          tilt_limit=tilt, drive=drive)
    fastest = _fastest_fall(config)
    if fastest > scenario.rate:  # it falls e-fold within one period: nothing sampled catches it
        found.append(str(ParameterError(
            f"{robot_table}.com_height", robot.com_height,
            f"a robot a loop at scenario.rate = {scenario.rate:g} Hz can catch: this one falls "
            f"e-fold every {1e3 / fastest:.3g} ms, within one period ({1e3 / scenario.rate:.3g} "
            f"ms); a higher centre of mass, or a rate of at least {fastest:.0f} Hz")))
        raise _failed(source, found)
    for name in config.controllers:  # every table is checked, not only the one a command uses
        attempt(partial(config.controller, name))
    if turning:
        found.extend(script_problems(config, parsed, scenario, bool(found)))
    check_sensing(config, parsed, scenario, problems)
    if found:
        raise _failed(source, found)
    return config


def _fastest_fall(config: DesignConfig) -> float:
    """The open loop's fastest unstable rate (1/s) about upright, on the model the design is
    made on; 0 when none is unstable (or the model cannot be linearised: reported elsewhere)."""
    try:
        poles = np.linalg.eigvals(np.asarray(config.model.A, dtype=np.float64))
    except (UprightError, ValueError, ArithmeticError, np.linalg.LinAlgError):
        return 0.0
    real = poles.real[np.isfinite(poles.real)]
    return float(max(real.max(initial=0.0), 0.0))


def plant_config(data: dict[str, Any], design: DesignConfig, *, source: str = "sample"
                 ) -> DesignConfig:
    """The robot, motors, sensors and scenario ``data`` describes, with ``design``'s weights and
    tilt limit, validated as :func:`parse_config` validates them but neither designed nor its
    controllers built: a Monte Carlo sample's true robot (:mod:`upright.robust`)."""
    try:
        parsed = ConfigFile.model_validate(data)
    except ValidationError as error:
        raise _failed(source, _problems(error)) from None
    try:
        robot, drive = _robot(parsed, data)
        n = 6 if isinstance(robot, DiffDriveRobot) else 4
        scenario = _scenario(parsed, wrote_disturbances="disturbance" in data, n=n,
                             wrote_x0="x0" in data.get("scenario", {}))
    except ParameterError as error:
        raise ConfigError(f"{source}: {error}") from None
    except ConfigError as error:
        raise ConfigError(f"{source}: {error}", [f"{source}: {p}" for p in error.problems]
                          ) from None
    force = parsed.actuator.max_force
    actuator: Actuator | None = drive if drive is not None else (
        Saturation(force) if force > 0 else None)
    return DesignConfig(robot=robot, Q=design.Q, R=design.R, scenario=scenario,
                        actuator=actuator, tables=parsed, seed=parsed.scenario.seed,
                        delay_ticks=parsed.scenario.delay_ticks, tilt_limit=design.tilt_limit,
                        drive=drive)


def _robot(parsed: ConfigFile, data: dict[str, Any]) -> tuple[Any, MotorDrive | None]:
    if parsed.wheeled_robot is not None:
        if "robot" in data:
            raise ConfigError("robot: give [robot] (the seed's cart-pole) or [wheeled_robot], "
                              "not both")
        hw = parsed.hardware or HardwareTable()
        monitor = _section("hardware", lambda: BatteryMonitor(
            kind=hw.battery_monitor, voltage=hw.battery_voltage))
        return real_robot(parsed.wheeled_robot, parsed.motor, parsed.battery, monitor)
    for table in ("motor", "battery"):
        if table in data:
            raise ConfigError(f"{table}: a [{table}] table drives a [wheeled_robot]; the "
                              "seed's robot takes [actuator]")
    return _section("robot", lambda: Robot(**parsed.robot.model_dump())), None


def _driving_problems(parsed: ConfigFile, turning: bool) -> list[str]:
    """``[drive]`` and ``[[command]]``: only for the robot that turns; the commands' times
    increasing from 0, their values finite (pydantic checked the types)."""
    if not turning:
        return [f"{key}: {what} is for the robot that turns: give [wheeled_robot] a "
                "track_width (m)" for key, what, given in (
                    ("drive", "a [drive] table", parsed.drive is not None),
                    ("command", "a [[command]] table", bool(parsed.command)),
                    ("waypoint", "a [[waypoint]] table", bool(parsed.waypoint))) if given]
    found = []
    if parsed.command and parsed.waypoint:
        found.append("waypoint: give [[command]] rows or [[waypoint]] points, not both")
    for i, w in enumerate(parsed.waypoint):
        for key in ("speed", "yaw_rate"):
            if not getattr(w, key) > 0:
                found.append(str(ParameterError(f"waypoint[{i}].{key}", getattr(w, key),
                                                "a number > 0")))
    times = [c.time for c in parsed.command]
    for i, t in enumerate(times):
        if t < 0 or (i and t <= times[i - 1]):
            found.append(str(ParameterError(f"command[{i}].time", t,
                                            "a time >= 0 (s), later than the row before")))
            break
    return found


def _scenario(parsed: ConfigFile, *, wrote_disturbances: bool = True, n: int = 4,
              wrote_x0: bool = True) -> Scenario:
    sc = parsed.scenario
    problems: list[str] = []
    disturbances: list[Disturbance] = []
    tables = parsed.disturbance
    if not wrote_disturbances:  # the default push, in a scenario long enough to have it
        tables = [t for t in tables if t.time is not None and t.time < sc.duration]
    for i, table in enumerate(tables):
        try:
            disturbances.append(_disturbance(table, i))
        except ParameterError as error:
            problems.append(str(error))
    for key, least in (("substeps", 1), ("delay_ticks", 0)):
        if getattr(sc, key) < least:
            problems.append(str(ParameterError(f"scenario.{key}", getattr(sc, key),
                                               f"an integer >= {least}")))
    fields: dict[str, Any] = {}
    x0 = sc.x0 if wrote_x0 or n == 4 else sc.x0 + [0.0] * (n - 4)
    for key, check in (("x0", lambda: _x0_checked(x0, n)),
                       ("duration", lambda: positive("duration", sc.duration)),
                       ("rate", lambda: positive("rate", sc.rate))):
        try:
            fields[key] = check()
        except ParameterError as error:
            problems.append(str(error.within("scenario")))
    if "duration" in fields and "rate" in fields:
        try:
            ticks = tick_count(sc.duration, sc.rate)
            problems += work_problems(ticks, sc.rate, sc.substeps, sc.delay_ticks,
                                      sensed=parsed.sensors is not None)
        except ParameterError as error:
            problems.insert(0, str(error.within("scenario")))
    if not 0 <= sc.seed < 2**63:
        problems.append(str(ParameterError("scenario.seed", sc.seed,
                                           "an integer from 0 to 2**63 - 1")))
    for i, d in enumerate(disturbances):
        if "duration" in fields and d.start >= sc.duration:
            key = "time" if isinstance(d, Push) else "start"
            problems.append(str(ParameterError(
                f"disturbance[{i}].{key}", d.start,
                f"a time before the end of the scenario ({sc.duration} s)")))
    if not problems:
        try:
            return Scenario(substeps=sc.substeps, disturbances=tuple(disturbances), **fields)
        except ParameterError as error:
            problems.append(str(error.within("scenario")))
    raise ConfigError(problems[0], problems)




def _disturbance(d: DisturbanceTable, i: int) -> Disturbance:
    where = f"disturbance[{i}]"
    need = {"push": ("time", "impulse"), "force": ("start", "end", "force"),
            "torque": ("torque",)}[d.kind]
    allowed = {"push": {"time", "impulse", "height"}, "force": {"start", "end", "force", "height"},
               "torque": {"start", "end", "torque"}}[d.kind]
    given = {key for key, value in d.model_dump().items() if value is not None} - {"kind"}
    for key in need:
        if getattr(d, key) is None:
            raise ParameterError(f"{where}.{key}", None, f"a number for kind = {d.kind!r}")
    for key in sorted(given - allowed):
        raise ParameterError(f"{where}.{key}", getattr(d, key),
                             f"no {key} for kind = {d.kind!r} (it takes {sorted(allowed)})")
    try:
        if d.kind == "push":
            return Push(time=d.time, impulse=d.impulse,  # type: ignore[arg-type]  # checked not None above
                        height=d.height)
        if d.kind == "force":
            return ConstantForce(start=d.start, end=d.end,  # type: ignore[arg-type]  # checked not None above
                                 force=d.force,
                                 height=d.height)
        return ConstantTorque(torque=d.torque, start=0.0 if d.start is None else d.start,
                              end=math.inf if d.end is None else d.end)
    except ParameterError as error:
        raise error.within(where) from None


def _weight(name: str, value: Any, check: Callable[[Any], FloatArray], n: int = 4
            ) -> FloatArray:
    """A weight from the file, its errors showing the value as written there."""
    try:
        array = np.array(value, dtype=np.float64)
    except ValueError:  # ragged nested lists
        raise ConfigError(f"lqr.{name} = {value!r}: expected a list of {n} numbers or a "
                          f"{n}x{n} nested list") from None
    try:
        return check(array)
    except ParameterError as error:
        raise ConfigError(str(ParameterError(f"lqr.{name}", value, error.expected))) from None


def load_config(path: str | Path | None) -> DesignConfig:
    """Read and validate a TOML config; ``None`` gives the seed's defaults."""
    if path is None:
        return parse_config({}, source="defaults")
    return config_from_text(read_config_text(path), str(path))


def read_config_text(path: str | Path) -> str:
    """A config file's text (UTF-8); a ConfigError naming the file when it cannot be read."""
    path = Path(path)
    try:
        return path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a TOML file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"{path}: cannot read: {error}") from None


def config_from_text(text: str, source: str) -> DesignConfig:
    """A config's TOML text, parsed and validated as ``upright check`` does; errors name
    ``source``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{source}: not valid TOML: {error}") from None
    except RecursionError:
        raise ConfigError(f"{source}: not valid TOML for upright: nested too deeply") from None
    try:
        return parse_config(data, source=source)
    except RecursionError:
        raise ConfigError(f"{source}: a value is nested too deeply (a config's values are "
                          "numbers, strings and lists of numbers)") from None
