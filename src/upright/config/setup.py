"""The validated config: :class:`DesignConfig`, the robot, its design and its scenario, and
what it builds (controllers, estimators, sensors, runs)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

from upright._checks import FloatArray, nonnegative
from upright.actuate.motors import MotorDrive
from upright.config.controllers import build_law, names
from upright.config.estimators import build_estimator
from upright.config.estimators import section as _section
from upright.config.limits import (
    _disagreeing,
    _implausible,
    _is_flat,
)
from upright.config.real import (
    DriveTable,
    wrap,
)
from upright.config.tables import (
    ConfigFile,
    EstimatorTable,
    SensorsTable,
)
from upright.control.design import LqrDesign, lqr
from upright.errors import ConfigError, ParameterError
from upright.interfaces import Actuator, Controller, LinearModel
from upright.plants.diffdrive import DiffDriveRobot
from upright.presets import TURNING_Q
from upright.sense.sensors import MPU6050, SensorSuite, WheelEncoder
from upright.sim.results import SimResult
from upright.sim.simulate import Engine, Scenario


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
        return names(turning=self.turning)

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
        return build_law(name, self)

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


CONTROLLERS = names()
"""The balancing robot's controllers (the registry's, :data:`upright.config.controllers.KINDS`)."""


TURNING_CONTROLLERS = names(turning=True)
"""The robot that turns: its LQR, and the hobby firmware's loops with the LQR's gains (its
default weights: :data:`upright.presets.TURNING_Q` and ``TURNING_R``)."""


MAX_FORCE_SIGMA = 1e6
"""N: the largest unmodelled force the filters take (its square is their process noise)."""
