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

import copy
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cached_property, partial
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from pydantic import ValidationError

from upright._checks import FloatArray, nonnegative, positive
from upright.actuate.motors import BatteryMonitor, MotorDrive
from upright.actuate.saturation import Saturation
from upright.config.boards import arduino_wiring
from upright.config.estimators import build_estimator
from upright.config.estimators import section as _section
from upright.config.real import (
    DriveTable,
    real_robot,
    wrap,
)
from upright.config.runtime import HardwareTable, check_hardware, check_runtime
from upright.control.controllers import PID, CascadePID, StateFeedback
from upright.control.design import LqrDesign, lqr, place, weight_Q, weight_R
from upright.errors import ConfigError, DesignError, ParameterError, UprightError
from upright.interfaces import Actuator, Controller, LinearModel
from upright.plants.diffdrive import DiffDriveRobot
from upright.plants.disturbances import ConstantForce, ConstantTorque, Disturbance, Push
from upright.plants.robot import Robot
from upright.presets import TURNING_Q, TURNING_R
from upright.sense.sensors import MPU6050, SensorSuite, WheelEncoder
from upright.sim.results import SimResult
from upright.sim.simulate import Engine, Scenario, tick_count

__all__ = ["CONTROLLERS", "ESTIMATORS", "TURNING_CONTROLLERS", "DesignConfig", "load_config",
           "parse_config"]

from upright.config.tables import (
    ESTIMATORS,
    CascadeTable,
    ConfigFile,
    DisturbanceTable,
    EstimatorTable,
    PidTable,
    SensorsTable,
)


@dataclass(frozen=True, eq=False)
class DesignConfig:
    """A validated config: the robot, the LQR weights, and what a run needs."""

    robot: Any  # Robot or WheeledRobot
    Q: FloatArray
    R: FloatArray
    scenario: Scenario | None = None
    actuator: Actuator | None = None
    tables: ConfigFile | None = None
    seed: int = 0
    delay_ticks: int = 0
    tilt_limit: float = math.pi / 2
    drive: MotorDrive | None = None

    @cached_property
    def model(self) -> LinearModel:
        """The linear plant every controller of this config is designed on: the robot
        linearised upright, and with motors (DESIGN.md: design on what the controller
        commands) their back-EMF damping in it, the input the wheels' torque at standstill
        (:func:`~upright.actuate.pwm.damped_model`; the PWM mapper turns it into the duty)."""
        from upright.actuate.pwm import design_model

        return design_model(self.robot, self.drive)

    @cached_property
    def filter_robot(self) -> Any:
        """The robot the model-based estimators model: the robot (the turning robot's planar
        one, for the pitch), with motors its back-EMF damping c = n η K²/R added to the gear
        friction it already has (the same damping :attr:`model` designs with: the estimator is
        told the command at standstill, :func:`~upright.actuate.pwm.believed_command`)."""
        robot = self.robot.planar if self.turning else self.robot
        if self.drive is None:
            return robot
        from upright.actuate.pwm import damping

        c = damping(self.drive.motor, self.drive.motors)
        return replace(robot, gear_friction=robot.gear_friction + c)

    def lqr(self) -> LqrDesign:
        """The LQR of [lqr]'s weights on :attr:`model` (solved once: the design is frozen)."""
        return self._lqr

    @cached_property
    def _lqr(self) -> LqrDesign:
        return lqr(self.model, self.Q, self.R)

    @property
    def turning(self) -> bool:
        """Whether the robot is the one that turns (``[wheeled_robot] track_width``)."""
        return isinstance(self.robot, DiffDriveRobot)

    @property
    def controllers(self) -> tuple[str, ...]:
        """The controllers this robot has: :data:`CONTROLLERS`, or the turning robot's two."""
        return TURNING_CONTROLLERS if self.turning else CONTROLLERS

    @property
    def rate(self) -> float:
        """The loop's rate (Hz): the scenario's, the rate the gains and filters were designed
        for and the runtime runs at (a ``[runtime] rate`` that differs is refused when the
        config is read)."""
        assert self.scenario is not None
        return float(self.scenario.rate)

    @property
    def commands(self) -> Any:
        """The ``[[command]]`` rows as a :class:`~upright.control.reference.ScriptCommands`
        (none: the turning robot holds still)."""
        from upright.control.reference import ScriptCommands

        tables = self.tables or ConfigFile()
        if tables.waypoint:
            legs = tables.waypoint
            return ScriptCommands.waypoints([[w.x, w.y] for w in legs],
                                            speed=[w.speed for w in legs],
                                            yaw_rate=[w.yaw_rate for w in legs],
                                            limits=self.drive_limits(),
                                            half_track=self.robot.half_track)
        if not tables.command:
            return None
        return ScriptCommands([[c.time, c.speed, c.yaw_rate] for c in tables.command])

    def run(self, name: str, *, estimator: str | None = None, sensed: bool = True,
            label: str | None = None, engine: Engine = "auto",
            reference: Any = None) -> SimResult:
        """The scenario under controller ``name``. With ``sensed``, through the config's
        sensors and estimator; ``estimator`` names one (and supplies the default sensors if
        the config has none); ``sensed=False`` gives the controller the true state;
        ``engine`` and ``reference`` as in :func:`upright.simulate` (the turning robot's
        default: the ``[[command]]`` rows)."""
        if reference is None and self.turning:
            reference = self.commands
        scenario = self.scenario
        assert scenario is not None
        suite = self.sensors(default=estimator is not None) if sensed else None
        tables = self.tables or ConfigFile()
        kind = estimator or tables.estimator.kind
        return scenario.simulate(
            self.robot, self.controller(name), actuator=self.actuator, sensors=suite,
            estimator=None if suite is None else self.estimator(kind, suite, scenario.rate),
            seed=self.seed, delay_ticks=self.delay_ticks, tilt_limit=self.tilt_limit,
            label=label or name, engine=engine, reference=reference)

    def controller(self, name: str, *, excitation: dict[str, Any] | None = None
                   ) -> Controller:
        """The controller ``name`` ("lqr", "pid", "cascade" or "place") of this config, as
        it runs on the robot (through the PWM mapper and the safety layer when configured;
        with an identification's ``excitation`` added to the command, if given)."""
        tables = self.tables or ConfigFile()
        try:
            controller: Controller = wrap(
                self._law(name), self.drive, tables.safety,
                half_track=self.robot.half_track if self.turning else None,
                excitation=excitation)
            return controller
        except ParameterError as error:
            raise ConfigError(str(error)) from None

    def _law(self, name: str) -> Controller:
        tables = self.tables or ConfigFile()
        if self.turning:
            return self._drive_law(name)
        if name == "lqr":
            return StateFeedback.from_design(self.lqr())
        if name == "place":
            poles = [complex(p[0], p[1]) if isinstance(p, list) else complex(p)
                     for p in tables.place.poles]
            unstable = [p for p in poles if not p.real < 0.0]
            if unstable:
                shown = unstable[0].real if unstable[0].imag == 0 else unstable[0]
                raise ConfigError(str(ParameterError(
                    "place.poles", tables.place.poles, f"poles in the left half-plane (real "
                    f"part < 0): a pole at {shown:g} makes the loop unstable")))
            try:
                return StateFeedback.from_design(place(self.model, poles))
            except ParameterError as error:
                raise ConfigError(str(ParameterError("place.poles", tables.place.poles,
                                                     error.expected))) from None
            except DesignError as error:
                raise ConfigError(f"place: {error}") from None
        if name == "pid":
            return _pid(tables.pid)
        if name == "cascade":
            return _cascade(tables.cascade)
        raise ConfigError(f"controller = {name!r}: expected one of {', '.join(CONTROLLERS)}")


    def _drive_law(self, name: str) -> Controller:
        from upright.control.drive import DriveCascade, DriveController

        if name not in TURNING_CONTROLLERS:
            raise ConfigError(f"controller = {name!r}: the robot that turns (a track_width) "
                              f"has {' and '.join(TURNING_CONTROLLERS)}; {name} is the "
                              "two-wheeler's (no track_width)")
        table = (self.tables or ConfigFile()).drive or DriveTable()
        lqr_ = _section("drive", lambda: DriveController(
            self.robot, self.Q, self.R, limits=self.drive_limits(), leash=table.leash,
            model=self.model))
        return lqr_ if name == "lqr" else DriveCascade.from_lqr(lqr_)

    def warnings(self) -> list[str]:
        """What the config asks that the robot will not do as written: a value no balancing
        robot has (a unit slipped: :func:`_implausible`), one quantity written twice with two
        values (:func:`_disagreeing`), and on the robot that turns a ``[[command]]`` row whose
        turn (|speed × yaw_rate|) would tip it over sideways, or beyond the ``[drive]`` limits
        (it is limited, not obeyed)."""
        tables = self.tables or ConfigFile()
        found = _implausible(tables) + _disagreeing(tables)
        if not self.turning:
            return found
        if "Q" in tables.lqr.model_fields_set and _is_flat(tables.lqr.Q, 4):
            found.append(f"lqr.Q = {tables.lqr.Q}: the two-wheeler's 4 weights; the robot that "
                         f"turns weighs 6 states [x, v, θ, θ̇, ψ, ψ̇]: its yaw weights "
                         f"{list(TURNING_Q[4:])} were added (write all 6 to choose them)")
        limits = self.drive_limits()
        tip = self.robot.lateral_limit()
        lateral = limits.max_lateral if limits.max_lateral is not None else 0.5 * tip
        for i, c in enumerate(tables.command):
            turn = abs(c.speed * c.yaw_rate)
            if self.robot.tips_over(c.speed, c.yaw_rate):
                found.append(f"command[{i}]: speed × yaw_rate = {turn:.3g} m/s² would tip the "
                             f"robot over sideways (its inner wheel lifts beyond g b / h = "
                             f"{tip:.3g} m/s²); the drive limits the turn to {lateral:.3g} m/s²")
            elif turn > lateral:
                found.append(f"command[{i}]: speed × yaw_rate = {turn:.3g} m/s² is beyond the "
                             f"drive's lateral limit, {lateral:.3g} m/s²: the turn is limited")
            beyond = False
            for key, value, top in (("speed", c.speed, limits.max_speed),
                                    ("yaw_rate", c.yaw_rate, limits.max_yaw_rate)):
                if abs(value) > top:
                    beyond = True
                    found.append(f"command[{i}].{key} = {value:g}: beyond the drive's "
                                 f"max_{key} ({top:.3g}); it is limited to that")
            speed = min(abs(c.speed), limits.max_speed)
            rate = min(abs(c.yaw_rate), limits.max_yaw_rate)
            rim = speed + self.robot.half_track * rate  # what the command shaper limits
            if not beyond and rim > limits.max_speed * (1.0 + 1e-9):
                found.append(f"command[{i}]: its outer wheel would run at {rim:.3g} m/s "
                             f"(speed + b × yaw_rate), beyond the drive's max_speed "
                             f"({limits.max_speed:.3g}): both are scaled down by "
                             f"{limits.max_speed / rim:.2f}, the arc kept")
        spin = limits.max_speed / self.robot.half_track
        for i, w in enumerate(tables.waypoint):
            for key, value, top in (("speed", w.speed, limits.max_speed),
                                    ("yaw_rate", w.yaw_rate, min(limits.max_yaw_rate, spin))):
                if value > top:
                    found.append(f"waypoint[{i}].{key} = {value:g}: beyond what the drive "
                                 f"lets the robot reach ({top:.3g}); the plan is timed at that")
        return found

    def drive_limits(self) -> Any:
        """The turning robot's :class:`~upright.control.drive.DriveLimits` from ``[drive]``:
        its top speed, when not given, the one at which 35% of the motors' torque is left to
        balance with (1 m/s without motors)."""
        from upright.control.drive import DriveLimits

        t = (self.tables or ConfigFile()).drive or DriveTable()
        given: dict[str, Any] = {"max_accel": t.max_accel, "max_yaw_rate": t.max_yaw_rate,
                                 "max_yaw_accel": t.max_yaw_accel, "max_lateral": t.max_lateral}
        top = t.max_speed
        if top is not None:
            return _section("drive", lambda: DriveLimits(max_speed=top, **given))
        if self.drive is None:
            return _section("drive", lambda: DriveLimits(**given))
        d = self.drive
        return _section("drive", lambda: DriveLimits.for_motors(
            d.motor, d.battery.open_circuit, d.wheel_radius, **given))

    def sensors(self, *, default: bool = False) -> SensorSuite | None:
        """The ``[sensors]`` suite; with ``default``, an MPU-6050 and encoder when absent."""
        tables = self.tables or ConfigFile()
        table = tables.sensors if tables.sensors is not None else (
            SensorsTable() if default else None)
        if table is None:
            return None
        imu, enc = table.imu, table.encoder

        def build() -> SensorSuite:
            try:
                part = MPU6050(height=imu.height, bandwidth=imu.bandwidth,
                               calibrated=imu.calibrated, gyro_range=imu.gyro_range,
                               accel_range=imu.accel_range)
            except ParameterError as error:  # the part's fields are the table's keys
                raise ParameterError(f"imu.{error.field}", error.value, error.expected) from None
            if imu.gyro_noise_density is not None:
                density = nonnegative("imu.gyro_noise_density", imu.gyro_noise_density, "rad/s/√Hz")
                part = replace(part, gyro=replace(part.gyro, noise_density=density))
            if imu.accel_noise_density is not None:
                density = nonnegative("imu.accel_noise_density", imu.accel_noise_density,
                                      "m/s²/√Hz")
                part = replace(part, accel=replace(part.accel, noise_density=density))
            try:
                encoder = None if enc is None else WheelEncoder(
                    enc.counts_per_rev, enc.gear_ratio, enc.wheel_radius, enc.mount,
                    enc.decoding)
            except ParameterError as error:
                raise error.within("encoder") from None
            if self.turning:
                from upright.sense.turning import TurningSensors

                if encoder is None or encoder.mount != "motor":
                    raise ParameterError("encoder" if enc is None else "encoder.mount",
                                         None if enc is None else enc.mount,
                                         "an encoder on each wheel's motor (mount = 'motor'): "
                                         "the robot that turns knows its heading from them")
                return TurningSensors(imu=part, encoder=encoder,  # type: ignore[return-value]  # the turning robot's suite
                                      half_track=self.robot.half_track)
            return SensorSuite(imu=part, encoder=encoder)

        return _section("sensors", build)

    def estimator(self, kind: str, suite: SensorSuite, rate: float) -> Any:
        """A fresh estimator ``kind`` for ``suite`` at the loop ``rate``; for the robot that
        turns, :class:`~upright.estimate.odometry.Odometry` with ``kind`` on the pitch."""
        t = (self.tables or ConfigFile()).estimator
        if self.turning:
            from upright.estimate.odometry import Odometry

            planar = suite.planar  # type: ignore[attr-defined]  # TurningSensors
            return Odometry(suite, self.robot, rate,  # type: ignore[arg-type]  # TurningSensors, DiffDriveRobot
                            pitch=_estimator(kind, planar, self.filter_robot, rate, t))
        return _estimator(kind, suite, self.filter_robot, rate, t)


def _estimator(kind: str, suite: SensorSuite, robot: Any, rate: float, t: EstimatorTable
               ) -> Any:
    """The estimator ``kind`` of the seed's or the two-wheeler's 4 states (the registry's,
    :data:`upright.config.estimators.KINDS`)."""
    return build_estimator(kind, suite, robot, rate, t)


CONTROLLERS = ("lqr", "pid", "cascade", "place")
TURNING_CONTROLLERS = ("lqr", "cascade")
"""The robot that turns: its LQR, and the hobby firmware's loops with the LQR's gains (its
default weights: :data:`upright.presets.TURNING_Q` and ``TURNING_R``)."""
MAX_FORCE_SIGMA = 1e6
"""N: the largest unmodelled force the filters take (its square is their process noise)."""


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


def _pid(t: PidTable) -> PID:
    limit = math.inf if t.output_limit is None else t.output_limit
    return _section("pid", lambda: PID(
        t.kp, t.ki, t.kd, derivative=t.derivative, derivative_filter=t.derivative_filter,
        anti_windup=t.anti_windup, output_limits=(-limit, limit)),
        {"output_limits": ("output_limit", t.output_limit, "a number > 0 (N; the command "
                                                           "is limited to ± it)")})


def _cascade(c: CascadeTable) -> CascadePID:
    return _section("cascade", lambda: CascadePID(
        PID(c.inner_kp, c.inner_ki, c.inner_kd, derivative="measured"),
        PID(c.outer_kp, c.outer_ki, c.outer_kd, state_index=0, rate_index=1,
            derivative="measured"),
        max_tilt=math.radians(c.max_tilt_deg), outer_every=c.outer_every),
        {"max_tilt": ("max_tilt_deg", c.max_tilt_deg, "a finite number of degrees > 0")})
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
    found: list[str] = []
    robot_table = "wheeled_robot" if "wheeled_robot" in data else "robot"

    def attempt(build: Callable[[], _T], where: str = "") -> _T | None:
        try:
            with np.errstate(over="raise", invalid="raise"):  # an overflow is an error here
                return build()
        except ParameterError as error:
            found.append(str(error.within(where) if where else error))
        except ConfigError as error:
            found.extend(error.problems)
        except DesignError as error:
            found.append(f"{where}: {error}" if where else str(error))
        except (ArithmeticError, np.linalg.LinAlgError) as error:  # finite but absurd values
            found.append(f"{where or robot_table}: the values give a model that cannot be "
                         f"computed in double precision ({type(error).__name__}: {error}); "
                         "expected the SI values of a real robot (masses of grams to tonnes, "
                         "lengths of millimetres to metres)")
        return None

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
        found.append(f"actuator.max_force = {force}: expected a number >= 0 (N; 0 means no "
                     "limit)")
    if (built is None or Q is None or R is None or scenario is None or tilt is None
            or model is None):
        attempt(lambda: _pid(parsed.pid))  # the tables that need no robot are checked still
        attempt(lambda: _cascade(parsed.cascade))
        raise _failed(source, found)
    robot, drive = built
    if not turning:  # the controllers' tables: what the file leaves out, from the robot
        derived = attempt(lambda: derived_tables(robot, drive, Q, R))
        if derived is not None:
            parsed = _with_derived(parsed, data, derived)
    actuator: Actuator | None = Saturation(force) if force > 0 else None
    if drive is not None:
        actuator = drive
    config = DesignConfig(robot=robot, Q=Q, R=R, scenario=scenario, actuator=actuator,
                          tables=parsed, seed=sc.seed, delay_ticks=sc.delay_ticks,
                          tilt_limit=tilt, drive=drive)
    fastest = _fastest_fall(config)
    if fastest > scenario.rate:  # it falls e-fold within one period: nothing sampled catches it
        table = "wheeled_robot" if "wheeled_robot" in data else "robot"
        found.append(str(ParameterError(
            f"{table}.com_height", robot.com_height,
            f"a robot a loop at scenario.rate = {scenario.rate:g} Hz can catch: this one falls "
            f"e-fold every {1e3 / fastest:.3g} ms, within one period ({1e3 / scenario.rate:.3g} "
            f"ms); a higher centre of mass, or a rate of at least {fastest:.0f} Hz")))
        raise _failed(source, found)
    for name in config.controllers:  # every table is checked, not only the one a command uses
        attempt(partial(config.controller, name))
    if turning and parsed.command:
        last = parsed.command[-1].time
        if last >= scenario.duration:
            found.append(str(ParameterError(
                f"command[{len(parsed.command) - 1}].time", last,
                f"a time before the end of the scenario ({scenario.duration} s)")))
    if turning and parsed.waypoint and not found:
        plan = config.commands
        if plan.duration >= scenario.duration:
            found.append(str(ParameterError(
                "scenario.duration", scenario.duration,
                f"time to reach the last waypoint: its plan ends at {plan.duration:.3g} s")))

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

    # the scenario's sensors (simulate, run --sim) and, with [hardware], the robot's (run)
    for default in (False, True) if parsed.hardware is not None else (False,):
        suite = attempt(partial(sensing, default), "sensors")
        if suite is not None:
            attempt(partial(estimating, suite), "estimator")
    if found:
        raise _failed(source, found)
    return config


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


def _failed(source: str, problems: list[str]) -> ConfigError:
    """One error for every problem: the first in the message, all of them in ``problems``."""
    lines = [f"{source}: {problem}" for problem in dict.fromkeys(problems)]
    more = len(lines) - 1
    message = lines[0] + (f" (and {more} more problem{'s' if more > 1 else ''})" if more else "")
    return ConfigError(message, lines)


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


MAX_TICKS = 10_000_000
"""Control ticks a scenario may ask for (duration × rate): 14 h at 200 Hz."""
MAX_STEPS = 100_000_000
"""Physics steps a scenario may ask for (ticks × substeps)."""
MAX_RATE, MAX_SUBSTEPS, MAX_DELAY = 100_000.0, 10_000, 10_000
"""The loop's rate (Hz), RK4 steps per period, and ticks of delay a scenario may ask for."""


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
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a TOML file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"{path}: cannot read: {error}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{path}: not valid TOML: {error}") from None
    except RecursionError:
        raise ConfigError(f"{path}: not valid TOML for upright: nested too deeply") from None
    try:
        return parse_config(data, source=str(path))
    except RecursionError:
        raise ConfigError(f"{path}: a value is nested too deeply (a config's values are "
                          "numbers, strings and lists of numbers)") from None


def _beyond(data: dict[str, Any], error: ValidationError, source: str) -> list[str]:
    """The problems behind the structural ones: the keys pydantic refused are taken out (their
    defaults take their place) and the rest is checked again, so that one report names every
    problem. Problems at a key already reported are not repeated."""
    pruned = copy.deepcopy(data)
    places = set()
    for problem in error.errors(include_url=False):
        parts = _parts(problem["loc"])
        places.add(_path(problem["loc"]))
        node: Any = pruned
        try:
            for part in parts[:-1]:
                node = node[part]
        except (KeyError, IndexError, TypeError):
            return []
        if not parts or not isinstance(node, dict) or parts[-1] not in node:
            return []  # e.g. a missing key inside a list element: nothing to take out
        del node[parts[-1]]
    try:
        parse_config(pruned, source=source)
    except ConfigError as more:
        return [line.removeprefix(f"{source}: ") for line in more.problems
                if not any(line.removeprefix(f"{source}: ").startswith(place)
                           for place in places)]
    return []


def _problems(error: ValidationError) -> list[str]:
    """pydantic's report as lines: each key's path, its value and what was expected (one line
    per key, where pydantic tried several union branches for it)."""
    lines: dict[str, str] = {}
    for problem in error.errors(include_url=False):
        location = _path(problem["loc"])
        kind = problem["type"]
        if kind == "extra_forbidden":
            text = f"unknown key {location!r}"
        elif kind == "missing":
            text = f"{location}: missing"
        elif kind == "value_error":  # a validator's own message, which names the key
            text = f"{location}.{problem['msg'].removeprefix('Value error, ')}"
        else:
            text = (f"{location} = {problem.get('input')!r}: expected "
                    f"{_expected(kind, problem['msg'])}")
        lines.setdefault(location, text)
    return list(lines.values())


def _path(location: tuple[int | str, ...]) -> str:
    """The key's dotted path (``disturbance[1].time``), without the union branches pydantic
    tried, and without a trailing list index (an element of a list: name the list)."""
    text = ""
    for part in _parts(location):
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text


def _parts(location: tuple[int | str, ...]) -> list[int | str]:
    parts = [part for part in location if not _is_type_tag(part)]
    while parts and isinstance(parts[-1], int):
        parts.pop()
    return parts


def _is_type_tag(part: object) -> bool:
    # pydantic names the union branch it tried (e.g. "list[float]"); it is not part of the path
    return isinstance(part, str) and ("[" in part or part in {"float", "int", "str"})


def _expected(kind: str, message: str) -> str:
    if kind in {"finite_number"}:
        return "a finite number (no inf or nan)"
    if kind.startswith("int"):
        return "an integer"
    if kind.startswith("float"):
        return "a number"
    if kind == "literal_error":
        return message.removeprefix("Input should be ")
    if kind.startswith("list"):
        return "a list"
    if kind.startswith("model") or kind.startswith("dict"):
        return "a table"
    return message[0].lower() + message[1:] if message else kind
