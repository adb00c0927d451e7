"""The config tables of the real robot: ``[wheeled_robot]``, ``[motor]``, ``[battery]``,
``[safety]`` (the defaults are :data:`upright.presets.HOBBY`'s parts).

- ``[wheeled_robot]``: the :class:`~upright.WheeledRobot` parameters, SI. Given, it replaces the
  seed's ``[robot]``, and the robot is driven by DC motors through a PWM mapper. With
  ``track_width`` (m) it is the robot that turns, :class:`~upright.DiffDriveRobot` (its
  ``body_roll_inertia``, ``body_yaw_inertia`` and ``wheel_diameter_inertia`` optional), one
  motor a wheel.
- ``[drive]`` (the turning robot): ``max_speed`` (m/s; default what 65% of the motors' torque
  reaches, :meth:`~upright.control.drive.DriveLimits.for_motors`), ``max_accel`` (m/s²),
  ``max_yaw_rate`` (rad/s), ``max_yaw_accel`` (rad/s²), ``max_lateral`` (m/s²; default half
  the tipping limit), ``leash`` (m).
- ``[motor]``: ``preset`` ("pololu_25d_hp_12v_47" | "pololu_micro_hpcb_6v_75" | "custom"), and
  for "custom" ``resistance`` (Ω), ``torque_constant`` (N·m/A at the output), ``efficiency``,
  ``friction_torque`` (N·m), ``rated_voltage`` (V) — given beside a preset, each overrides
  the preset's value; ``current_limit`` (A), ``deadband`` (duty fraction) and ``motors``
  (how many) for any.
- ``[battery]``: ``voltage`` (V, full), ``internal_resistance`` (Ω), ``empty_voltage`` (V),
  ``charge`` (0–1].
- ``[safety]``: ``tilt_cutoff_deg``, ``hold_time`` (s), ``rearm_tilt_deg``, ``rearm_time`` (s),
  ``low_battery`` (V; 0 none).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

from upright._checks import positive
from upright.actuate.motors import (
    POLOLU_25D_HP_12V_47,
    POLOLU_MICRO_HPCB_6V_75,
    Battery,
    BatteryMonitor,
    DCMotor,
    MotorDrive,
)
from upright.actuate.pwm import PwmMapper
from upright.actuate.safety import Safety
from upright.config.base import Table
from upright.errors import ParameterError
from upright.plants import DiffDriveRobot, WheeledRobot
from upright.presets import HOBBY

__all__ = ["BatteryTable", "DriveTable", "MotorTable", "SafetyTable", "WheeledRobotTable",
           "real_robot"]


class WheeledRobotTable(Table):
    """``[wheeled_robot]`` (defaults: the hobby robot)."""

    body_mass: float = HOBBY.robot.body_mass
    com_height: float = HOBBY.robot.com_height
    wheel_radius: float = HOBBY.robot.wheel_radius
    wheel_mass: float = HOBBY.robot.wheel_mass
    body_inertia: float | None = None
    wheel_inertia: float | None = None
    rotor_inertia: float = HOBBY.robot.rotor_inertia
    gear_ratio: float = HOBBY.robot.gear_ratio
    motors: int = HOBBY.robot.motors
    gravity: float = 9.81
    rolling_friction: float = 0.0
    gear_friction: float = 0.0
    track_width: float | None = None
    body_roll_inertia: float | None = None
    body_yaw_inertia: float | None = None
    wheel_diameter_inertia: float | None = None


TURNING_KEYS = ("body_roll_inertia", "body_yaw_inertia", "wheel_diameter_inertia")
"""The keys only the turning robot (``track_width`` given) has."""


class DriveTable(Table):
    """``[drive]``: what the turning robot's commands are limited to."""

    max_speed: float | None = None
    max_accel: float = 1.0
    max_yaw_rate: float = 3.0
    max_yaw_accel: float = 10.0
    max_lateral: float | None = None
    leash: float = 0.25


class MotorTable(Table):
    """``[motor]``."""

    preset: Literal["pololu_25d_hp_12v_47", "pololu_micro_hpcb_6v_75", "custom"] = (
        "pololu_25d_hp_12v_47")
    resistance: float | None = None
    torque_constant: float | None = None
    efficiency: float | None = None
    friction_torque: float | None = None
    rated_voltage: float | None = None
    current_limit: float | None = None
    deadband: float = 0.0


class BatteryTable(Table):
    """``[battery]`` (defaults: a 3S LiPo)."""

    voltage: float = HOBBY.battery.voltage
    internal_resistance: float = HOBBY.battery.internal_resistance
    empty_voltage: float | None = HOBBY.battery.empty_voltage
    charge: float = 1.0


class SafetyTable(Table):
    """``[safety]``."""

    tilt_cutoff_deg: float = 45.0
    hold_time: float = 0.05
    rearm_tilt_deg: float = 5.0
    rearm_time: float = 1.0
    low_battery: float = 0.0


PRESET_KEYS = ("resistance", "torque_constant", "efficiency", "friction_torque", "rated_voltage")
"""A custom motor's keys; given beside a preset, each overrides the preset's value (what an
identification or a Monte Carlo draw writes)."""

PRESETS = {"pololu_25d_hp_12v_47": POLOLU_25D_HP_12V_47,
           "pololu_micro_hpcb_6v_75": POLOLU_MICRO_HPCB_6V_75}


def real_robot(robot: WheeledRobotTable, motor: MotorTable | None, battery: BatteryTable | None,
               monitor: BatteryMonitor | None = None
               ) -> tuple[WheeledRobot | DiffDriveRobot, MotorDrive]:
    """The robot and its drive from the tables (the battery read by ``monitor``, what
    ``[hardware]`` wires); errors name the table and the key."""
    fields = robot.model_dump()
    try:
        plant: WheeledRobot | DiffDriveRobot
        if robot.track_width is not None:
            if robot.motors != 2:
                raise ParameterError("motors", robot.motors, "2 for a robot with a "
                                     "track_width (one motor a wheel), or no track_width")
            del fields["motors"]
            plant = DiffDriveRobot(**fields)
        else:
            for key in TURNING_KEYS:
                if fields[key] is not None:
                    raise ParameterError(key, fields[key], "a track_width (m) beside it: "
                                         "only the robot that turns has it")
            for key in (*TURNING_KEYS, "track_width"):
                del fields[key]
            plant = WheeledRobot(**fields)
    except ParameterError as error:
        raise error.within("wheeled_robot") from None
    m = motor or MotorTable()
    try:
        if m.preset == "custom":
            missing = [k for k in ("resistance", "torque_constant", "efficiency",
                                   "friction_torque", "rated_voltage") if getattr(m, k) is None]
            if missing:
                raise ParameterError(missing[0], None, "a number for preset = 'custom'")
            # the optional keys were checked present just above
            base = DCMotor(resistance=m.resistance,  # type: ignore[arg-type]  # not None: checked
                           torque_constant=m.torque_constant,  # type: ignore[arg-type]  # idem
                           efficiency=m.efficiency,  # type: ignore[arg-type]  # idem
                           friction_torque=m.friction_torque,  # type: ignore[arg-type]  # idem
                           rated_voltage=m.rated_voltage)  # type: ignore[arg-type]  # idem
        else:
            base = PRESETS[m.preset]
        changes: dict[str, Any] = {"deadband": m.deadband}
        for key in PRESET_KEYS:  # given beside a preset: they override its values
            if getattr(m, key) is not None:
                changes[key] = getattr(m, key)
        if m.current_limit is not None:
            changes["current_limit"] = m.current_limit
        dc = dataclasses.replace(base, **changes)
    except ParameterError as error:
        raise error.within("motor") from None
    b = battery or BatteryTable()
    try:
        cell = Battery(voltage=b.voltage, internal_resistance=b.internal_resistance,
                       empty_voltage=b.empty_voltage, charge=b.charge)
    except ParameterError as error:
        raise error.within("battery") from None
    motors = 2 if isinstance(plant, DiffDriveRobot) else plant.motors
    return plant, MotorDrive(dc, cell, plant.wheel_radius, motors, monitor=monitor)


def wrap(inner: Any, drive: MotorDrive | None, safety: SafetyTable | None, *,
         half_track: float | None = None, excitation: dict[str, Any] | None = None) -> Any:
    """The controller as it runs on the real robot: through the PWM mapper at the battery
    voltage the robot believes (its monitor's reading, or the fixed constant; a duty a wheel
    given the turning robot's ``half_track``), with the identification's ``excitation``
    (:class:`~upright.control.excitation.Excited`'s keywords) added to its command if given,
    then the safety."""
    controller = inner
    if drive is not None:
        controller = PwmMapper(inner, drive.motor, drive.battery_voltage(),
                               drive.wheel_radius, drive.motors, half_track=half_track)
    if excitation is not None:
        from upright.control.excitation import excited

        controller = excited(controller, **excitation)
    if safety is not None:
        try:
            positive("tilt_cutoff_deg", safety.tilt_cutoff_deg, "deg")
            positive("rearm_tilt_deg", safety.rearm_tilt_deg, "deg")
            controller = Safety(controller, tilt_cutoff=math.radians(safety.tilt_cutoff_deg),
                                hold_time=safety.hold_time,
                                rearm_tilt=math.radians(safety.rearm_tilt_deg),
                                rearm_time=safety.rearm_time, low_battery=safety.low_battery)
        except ParameterError as error:
            raise error.within("safety") from None
    return controller
