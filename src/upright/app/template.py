"""``upright init``: a complete, commented config — every table, every key, its unit and default."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel

from upright.config.boards import BOARDS
from upright.config.real import (
    BatteryTable,
    DriveTable,
    MotorTable,
    SafetyTable,
    WheeledRobotTable,
)
from upright.config.runtime import HardwareTable, RuntimeTable
from upright.config.tables import (
    ActuatorTable,
    CascadeTable,
    EncoderTable,
    EstimatorTable,
    ImuTable,
    LqrTable,
    PidTable,
    PlaceTable,
    RobotTable,
    ScenarioTable,
)
from upright.presets import HOBBY_FORCE_SIGMA, HOBBY_Q, TURNING_Q, TURNING_R

__all__ = ["config_template"]

UNITS = {
    "base_mass": "kg", "body_mass": "kg", "com_height": "m, centre of mass above the axle",
    "body_inertia": "kg·m² about the centre of mass (default m l²/3)", "gravity": "m/s²",
    "base_friction": "N·s/m", "pivot_friction": "N·m·s/rad", "Q": "state weights (diagonal)",
    "R": "input weight", "x0": "[m, m/s, rad, rad/s]", "duration": "s", "rate": "Hz",
    "substeps": "physics steps per control period", "delay_ticks": "control periods",
    "seed": "the run's random seed", "tilt_limit_deg": "deg: the floor",
    "max_force": "N (0: no limit)", "kp": "per rad", "ki": "per rad·s", "kd": "per rad/s",
    "derivative": '"filtered" | "measured"', "derivative_filter": "s (default T_d/10)",
    "anti_windup": '"clamping" | "back-calculation" | "none"',
    "output_limit": "N or N·m (default none)", "max_tilt_deg": "deg",
    "outer_every": "control periods", "poles": "1/s; [re, im] for a complex pair",
    "part": '"mpu6050"', "height": "m above the axle", "bandwidth": "Hz (the DLPF)",
    "calibrated": "gyro bias after start-up calibration",
    "gyro_range": "°/s full scale: 250 | 500 | 1000 | 2000 (FS_SEL; the sketch writes it)",
    "accel_range": "g full scale: 2 | 4 | 8 | 16 (AFS_SEL)",
    "gyro_noise_density": "rad/s/√Hz (default: the datasheet's)",
    "accel_noise_density": "m/s²/√Hz (default: the datasheet's)",
    "counts_per_rev": "counts per motor revolution, every edge of both channels (the "
    "vendor's figure)", "gear_ratio": "motor turns per wheel turn",
    "decoding": "edges a cycle the reader counts: 4 (the Pi's driver, the Mega's sketch) | "
    "2 (the Uno's and Nano's sketch) | 1",
    "wheel_radius": "m", "mount": '"motor" | "rail"',
    "kind": '"ekf" | "kalman" | "steady_kalman" | "complementary" | "tilt_kalman" | '
            '"raw"', "tau": "s (complementary)",
    "q_angle": "tilt_kalman's Q_angle (the TKJ library's degree units)",
    "q_bias": "tilt_kalman's Q_bias (Q_gyro)", "r_measure": "tilt_kalman's R_measure",
    "velocity_filter": "s: the tilt filters' low-pass on the encoder's speed",
    "force_sigma": "N (N·m on a two-wheeler): the filters' unmodelled force",
    "wheel_mass": "kg, all wheels", "wheel_inertia": "kg·m², all wheels (default m_w r²/2)",
    "rotor_inertia": "kg·m² a motor", "motors": "how many", "rolling_friction": "N·s/m",
    "gear_friction": "N·m·s/rad", "preset": '"pololu_25d_hp_12v_47" | '
    '"pololu_micro_hpcb_6v_75" | "custom"',
    "resistance": "Ω (custom; beside a preset, overrides it)",
    "torque_constant": "N·m/A at the output (custom, or overrides)",
    "efficiency": "(0, 1] (custom, or overrides)",
    "friction_torque": "N·m (custom, or overrides)", "rated_voltage": "V (custom, or overrides)",
    "current_limit": "A (default none)", "deadband": "duty fraction",
    "voltage": "V, full", "internal_resistance": "Ω", "empty_voltage": "V",
    "charge": "(0, 1]", "tilt_cutoff_deg": "deg", "hold_time": "s", "rearm_tilt_deg": "deg",
    "rearm_time": "s", "low_battery": "V (0: none)",
    "max_late": "periods a tick may start late before the watchdog stops the motors",
    "sensor_timeout": "s without an IMU reading before the watchdog stops the motors",
    "block_rows": "telemetry rows per crash-safe block", "spin": "s busy-waited per deadline",
    "window": "s of ticks kept in memory (the log keeps every tick)",
    "on_log_failure": '"stop" (the motors, when the log cannot be written) | "continue"',
    "inner_kp": "per rad (the tilt loop)", "inner_ki": "per rad·s", "inner_kd": "per rad/s",
    "outer_kp": "rad of lean per m (the position loop)", "outer_ki": "rad per m·s",
    "outer_kd": "rad per m/s",
    "i2c_bus": "the MPU-6050's I²C bus", "imu_address": "0x68 (AD0 low) or 0x69",
    "forward_axis": 'the IMU axis along the body\'s forward: "+x" … "-z"',
    "up_axis": "the IMU axis along the body's up", "pitch_axis": "the IMU axis a lean to −x "
    "turns positively about", "calibration_samples": "gyro samples averaged at start-up",
    "left_encoder": "GPIO [A, B]", "right_encoder": "GPIO [A, B]",
    "wheel_counts_per_rev": "counts a wheel turn, every edge (default [sensors.encoder]'s "
    "counts_per_rev × gear_ratio)", "left_motor":
    "GPIO [forward, backward, pwm]", "right_motor": "GPIO [forward, backward, pwm]",
    "pwm_frequency": "Hz", "battery_monitor": '"fixed" | "ina219"',
    "battery_voltage": "V (fixed)", "battery_address": "the INA219's I²C address",
    "track_width": "m between the wheels' contact points (given: the robot that turns)",
    "body_roll_inertia": "kg·m² about the forward axis (default a plate's, m(4l²+d²)/12)",
    "body_yaw_inertia": "kg·m² about the body's up axis (default m d²/12)",
    "wheel_diameter_inertia": "kg·m², both wheels about a diameter (default m_w r²/4)",
    "max_speed": "m/s (default: where 35% of the motors' torque is left to balance)",
    "max_accel": "m/s²", "max_yaw_rate": "rad/s", "max_yaw_accel": "rad/s²",
    "max_lateral": "m/s² (default half the tipping limit g b / h)",
    "leash": "m (and rad) the reference may run ahead of the estimate",
    "x": "m, on the floor (the start at 0, facing +x)", "y": "m, on the floor (left of the start)",
}


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    return repr(float(value)) if isinstance(value, float) else str(value)


def _table(name: str, model: BaseModel) -> list[str]:
    lines = [f"[{name}]"]
    for key, value in model.model_dump().items():
        unit = UNITS.get(key, "")
        if value is None:
            lines.append(f"# {key} =   # {unit}")
        else:
            lines.append(f"{key} = {_value(value)}   # {unit}")
    return [*lines, ""]


def config_template(robot: Literal["seed", "hobby", "turning"] = "seed") -> str:
    """The text of a complete config for the seed's robot, the hobby two-wheeler, or the
    hobby robot that turns (its track, its drive limits and a square of commands)."""
    head = [f"# upright config — the {robot} robot. Every key is optional; the values shown",
            "# are the defaults. Units are SI unless the key says otherwise (…_deg).", ""]
    if robot == "turning":  # a top-level key comes before the tables
        return "\n".join([*head, "disturbance = []   # no push: the course alone "
                           "([[disturbance]] tables to add some)", "", *_turning()])
    if robot == "seed":
        plant = _table("robot", RobotTable()) + _table("actuator", ActuatorTable())
    else:
        plant = (_table("wheeled_robot", WheeledRobotTable()) + _table("motor", MotorTable())
                 + _table("battery", BatteryTable()) + _table("safety", SafetyTable()))
    # the hobby robot's weights, designed on the duty: Q_x = 1000 keeps a 1 s position return
    # (its slowest pole) with the motors' damping in the plant; R = 100 (N·m at standstill)
    lqr = LqrTable() if robot == "seed" else LqrTable(Q=list(HOBBY_Q), R=100.0)
    pid, cascade, place = _controllers(plant + _table("lqr", lqr))
    body = (plant + _table("lqr", lqr) + _table("scenario", ScenarioTable())
            + _table("pid", pid) + _table("cascade", cascade) + _table("place", place)
            + _table("sensors.imu", ImuTable() if robot == "seed" else ImuTable(height=0.12))
            + _table("sensors.encoder", EncoderTable() if robot == "seed" else EncoderTable(
                counts_per_rev=48.0, gear_ratio=46.85, wheel_radius=0.04))
            + _table("estimator", EstimatorTable() if robot == "seed"
                     else EstimatorTable(force_sigma=HOBBY_FORCE_SIGMA))
            + ["[[disturbance]]", 'kind = "push"   # "push" | "force" | "torque"',
               "time = 5.0   # s", f"impulse = {0.5 if robot == 'seed' else 0.3}   # N·s",
               "# height =   # m above the axle (default the centre of mass)", ""]
            + _table("runtime", RuntimeTable())
            + ["# [hardware]: `upright run` on the robot (not --sim) reads it"]
            + _table("hardware", HardwareTable())
            + _arduino()
            + _robust(robot))
    return "\n".join(head + body)


def _arduino() -> list[str]:
    """The [arduino] table: the Uno's default pins written out (the sketch's wiring)."""
    uno = BOARDS["uno"]
    (le, re_, lm, rm) = uno.defaults
    interrupts, pwm = ", ".join(map(str, uno.interrupts)), ", ".join(map(str, uno.pwm))
    return ["# [arduino]: the sketch `upright export --target arduino` writes (board, pins)",
            "[arduino]", 'board = "uno"   # "uno" | "nano" | "mega" (pins left out: its own)',
            f"left_encoder = {list(le)}   # [A, B]: A on an interrupt pin ({interrupts})",
            f"right_encoder = {list(re_)}   # [A, B]",
            f"left_motor = {list(lm)}   # [forward, backward, pwm]: pwm on a PWM pin ({pwm})",
            f"right_motor = {list(rm)}   # [forward, backward, pwm]",
            "battery_pin = 0   # the divider's analog input (A0)",
            "battery_divider = 0.0   # (R1 + R2) / R2; 0: not measured (the loop believes "
            "[battery] voltage)", ""]


def _robust(robot: str) -> list[str]:
    """The [robust] table ``upright robust`` runs as written: what a builder does not know
    exactly, as the parts and the measurements give it."""
    common = ["", "# [robust]: `upright robust` draws robots from these and runs the scenario",
              "# on each (docs/robust.md); the spreads are what measuring by hand gives",
              "[robust]", "samples = 200   # robots drawn",
              'com_height = {dist = "normal", rel_sigma = 0.1}   # found by balancing it on '
              "an edge: ±10%"]
    if robot == "seed":
        return [*common,
                'body_mass = {dist = "normal", rel_sigma = 0.03}   # a kitchen scale',
                'base_mass = {dist = "normal", rel_sigma = 0.03}   # the scale again', ""]
    return [*common,
            'body_mass = {dist = "normal", rel_sigma = 0.03}   # a kitchen scale',
            '"motor.torque_constant" = {dist = "normal", rel_sigma = 0.1}   # motor to motor',
            '"battery.charge" = {dist = "uniform", low = 0.3, high = 1.0}   # the pack as it '
            "runs down", ""]


def _controllers(lines: list[str]) -> tuple[PidTable, CascadeTable, PlaceTable]:
    """The [pid], [cascade] and [place] tables a config of this robot gets when it writes none:
    derived from the robot's LQR (:func:`upright.config.parse.derived_tables`), the seed's
    hand-tuned ones on the seed's robot."""
    import tomllib

    from upright.config.build import parse_config

    tables = parse_config(tomllib.loads("\n".join(lines)), source="template").tables
    assert tables is not None
    return tables.pid, tables.cascade, tables.place


def _turning() -> list[str]:
    """The hobby robot that turns: the hobby config with a track, [drive] and a square."""
    from upright.presets import HOBBY_TURNING
    from upright.runtime.commands import ScriptCommands

    robot = WheeledRobotTable(track_width=HOBBY_TURNING.track_width,
                              gear_friction=HOBBY_TURNING.gear_friction)
    square = ScriptCommands.square(side=1.0, speed=0.3)
    commands: list[str] = ["# [[command]]: from time (s) on, speed (m/s) and yaw_rate (rad/s, "
                           "left positive), held until the next: a 1 m square", "# (or "
                           "[[waypoint]] tables: x, y (m), speed, yaw_rate, driven to in turn)",
                           ""]
    for t, v, w in square.table[1:]:
        commands += ["[[command]]", f"time = {round(float(t), 6)!r}   # s",
                     f"speed = {float(v)!r}   # m/s",
                     f"yaw_rate = {round(float(w), 9)!r}   # rad/s", ""]
    scenario = ScenarioTable(x0=[0.0] * 6, duration=float(round(square.duration + 6.0)),
                             substeps=5)
    return (_table("wheeled_robot", robot) + _table("motor", MotorTable())
            + _table("battery", BatteryTable()) + _table("safety", SafetyTable())
            + ["# [lqr]: Q weighs (x, ẋ, θ, θ̇, ψ, ψ̇), R the two torques"]
            + _table("lqr", LqrTable(Q=list(TURNING_Q), R=list(TURNING_R)))
            + _table("drive", DriveTable()) + _table("scenario", scenario)
            + _table("sensors.imu", ImuTable(height=0.12))
            + _table("sensors.encoder", EncoderTable(counts_per_rev=48.0, gear_ratio=46.85,
                                                     wheel_radius=0.04))
            + _table("estimator", EstimatorTable(force_sigma=HOBBY_FORCE_SIGMA))
            + commands + _table("runtime", RuntimeTable()))
