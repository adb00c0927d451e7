"""The config file's tables as pydantic models: the structure, the types, the defaults (the
seed's worked example and a pushed scenario). What the values mean together is checked by
:func:`upright.config.parse_config`."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import ConfigDict, Field, ValidationError, field_validator, model_validator
from pydantic_core import PydanticCustomError

from upright.config.base import Table
from upright.config.estimators import KINDS
from upright.config.real import (
    BatteryTable,
    DriveTable,
    MotorTable,
    SafetyTable,
    WheeledRobotTable,
)
from upright.config.runtime import ArduinoTable, HardwareTable, RuntimeTable

__all__ = [
    "ESTIMATORS",
    "SEED_Q",
    "SEED_R",
    "ActuatorTable",
    "CascadeTable",
    "CommandTable",
    "ConfigFile",
    "DistributionTable",
    "DisturbanceTable",
    "EncoderTable",
    "EstimatorTable",
    "ImuTable",
    "LqrTable",
    "PidTable",
    "PlaceTable",
    "RobotTable",
    "RobustTable",
    "ScenarioTable",
    "SensorsTable",
    "WaypointTable",
]

SEED_Q = (1.0, 1.0, 10.0, 1.0)
SEED_R = 1.0


class RobotTable(Table):
    """The ``[robot]`` table (defaults: the seed's worked example)."""

    base_mass: float = 0.5
    body_mass: float = 0.5
    com_height: float = 0.15
    body_inertia: float | None = None
    gravity: float = 9.81
    base_friction: float = 0.0
    pivot_friction: float = 0.0


class LqrTable(Table):
    """The ``[lqr]`` table (defaults: the seed's Q = diag(1, 1, 10, 1), R = 1)."""

    Q: list[float] | list[list[float]] = Field(default_factory=lambda: list(SEED_Q))
    R: float | list[float] | list[list[float]] = SEED_R


class ScenarioTable(Table):
    """The ``[scenario]`` table."""

    x0: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.1, 0.0])
    duration: float = 10.0
    rate: float = 200.0
    substeps: int = 10
    delay_ticks: int = 0
    seed: int = 0
    tilt_limit_deg: float = 90.0


class ActuatorTable(Table):
    """The ``[actuator]`` table: 5 N is what two small gearmotors give (see the README)."""

    max_force: float = 5.0


class PidTable(Table):
    """The ``[pid]`` table (a PID on the tilt)."""

    kp: float = 30.0
    ki: float = 10.0
    kd: float = 2.5
    derivative: Literal["filtered", "measured"] = "filtered"
    derivative_filter: float | None = None
    anti_windup: Literal["clamping", "back-calculation", "none"] = "clamping"
    output_limit: float | None = None


class CascadeTable(Table):
    """The ``[cascade]`` table: inner PD on the tilt, outer PD on the base position."""

    inner_kp: float = 40.0
    inner_ki: float = 0.0
    inner_kd: float = 5.0
    outer_kp: float = 0.25
    outer_ki: float = 0.0
    outer_kd: float = 0.3
    max_tilt_deg: float = 15.0
    outer_every: int = 1


class PlaceTable(Table):
    """The ``[place]`` table."""

    poles: list[float | list[float]] = Field(
        default_factory=lambda: list[float | list[float]]([-10.0, -8.0, [-2.0, 1.0], [-2.0, -1.0]]))


class DisturbanceTable(Table):
    """One ``[[disturbance]]``."""

    kind: Literal["push", "force", "torque"]
    time: float | None = None
    start: float | None = None
    end: float | None = None
    impulse: float | None = None
    force: float | None = None
    torque: float | None = None
    height: float | None = None


class CommandTable(Table):
    """One ``[[command]]`` of the turning robot: from ``time`` (s) on, ``speed`` (m/s) and
    ``yaw_rate`` (rad/s, left positive), held until the next."""

    time: float
    speed: float = 0.0
    yaw_rate: float = 0.0


class WaypointTable(Table):
    """One ``[[waypoint]]`` of the turning robot: a point (``x``, ``y``, m) on the floor to drive
    to, in turn, at ``speed`` (m/s), turning on the spot at ``yaw_rate`` (rad/s) to face it."""

    x: float
    y: float
    speed: float = 0.3
    yaw_rate: float = 0.7853981633974483


class ImuTable(Table):
    """``[sensors.imu]``."""

    part: Literal["mpu6050"] = "mpu6050"
    height: float = 0.1
    bandwidth: float = 94.0
    calibrated: bool = True
    gyro_range: int = 250
    accel_range: int = 2
    gyro_noise_density: float | None = None
    accel_noise_density: float | None = None


class EncoderTable(Table):
    """``[sensors.encoder]``."""

    counts_per_rev: float = 1000.0
    gear_ratio: float = 1.0
    wheel_radius: float = 0.04
    mount: Literal["motor", "rail"] = "motor"
    decoding: Literal[1, 2, 4] = 4


class SensorsTable(Table):
    """``[sensors]``."""

    imu: ImuTable = Field(default_factory=ImuTable)
    encoder: EncoderTable | None = Field(default_factory=EncoderTable)


ESTIMATORS = tuple(KINDS)
"""The estimators a config can name (the registry's, :data:`upright.config.estimators.KINDS`)."""


def _one_of(names: tuple[str, ...]) -> str:
    quoted = [repr(n) for n in names]
    return ", ".join(quoted[:-1]) + f" or {quoted[-1]}" if len(quoted) > 1 else quoted[0]


class EstimatorTable(Table):
    """``[estimator]``."""

    kind: str = "ekf"
    """One of the registry's names (checked against it, as a Literal of them would be)."""
    tau: float = 1.0
    force_sigma: float = 0.3
    # tilt_kalman's, in the TKJ library's units (its angles in degrees) as firmware writes them;
    # the defaults are the Elegoo Tumbller's (Q_angle, Q_gyro, R_angle): the library's own
    # R_measure = 0.03 trusts the accelerometer's angle within a quarter of a second, which
    # leaves a design 9° of phase margin (docs/robust.md)
    q_angle: float = 0.001
    q_bias: float = 0.005
    r_measure: float = 0.5
    # s: the tilt filters' low-pass on the differenced encoder speed. Its lag sets their loops'
    # delay margin on the hobby robot (20 ms: 1.8 periods at 200 Hz; 5 ms: 3.0, docs/robust.md)
    velocity_filter: float = 0.005

    @field_validator("kind", mode="before")
    @classmethod
    def _a_known_estimator(cls, value: Any) -> Any:
        if not isinstance(value, str) or value not in KINDS:
            raise PydanticCustomError("literal_error", "Input should be {expected}",
                                      {"expected": _one_of(tuple(KINDS))})
        return value


class DistributionTable(Table):
    """One uncertain parameter of ``[robust]``: ``{dist = "normal", rel_sigma = 0.1}`` and the
    like. normal: ``mean`` (default: the config's value) and ``sigma`` or ``rel_sigma``;
    uniform: ``low`` and ``high``, or ``rel_range`` (± that fraction of the config's value) or
    ``range`` (± that much); choice: ``values``, equally likely."""

    dist: Literal["normal", "uniform", "choice"]
    mean: float | None = None
    sigma: float | None = None
    rel_sigma: float | None = None
    low: float | None = None
    high: float | None = None
    rel_range: float | None = None
    range: float | None = None
    values: list[float] | None = None


ROBUST_SETTINGS = ("samples", "seed", "duration", "controller", "estimator", "sensed", "chunk",
                   "worst")


class RobustTable(Table):
    """``[robust]``: how many Monte Carlo samples, of which run, and the uncertain parameters —
    every other key names a config key (``com_height``, ``battery.voltage``,
    ``disturbance[0].impulse``, ``x0[2]``) and holds its distribution."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False, strict=True, frozen=True)

    samples: int = 1000
    seed: int = 0
    duration: float | None = None  # None: the scenario's own (its pushes inside it)
    controller: str = "lqr"
    estimator: str | None = None
    sensed: bool = True
    chunk: int = 100
    worst: int = 5

    @model_validator(mode="before")
    @classmethod
    def _distributions(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        out = {}
        for key, value in data.items():
            if key in ROBUST_SETTINGS:
                out[key] = value
                continue
            if not isinstance(value, dict):
                raise ValueError(f"{key} = {value!r}: expected one of the settings "
                                 f"({', '.join(ROBUST_SETTINGS)}) or a parameter's distribution "
                                 "table, such as {dist = \"normal\", rel_sigma = 0.1}")
            try:
                out[key] = DistributionTable.model_validate(value)
            except ValidationError as error:
                first = error.errors()[0]
                where = ".".join(str(p) for p in first["loc"])
                what = ("unknown key" if first["type"] == "extra_forbidden"
                        else f"expected {first['msg'].removeprefix('Input should be ')}")
                raise ValueError(f"{key}.{where} = {first.get('input')!r}: {what} (a "
                                 "distribution takes dist, mean, sigma, rel_sigma, low, high, "
                                 "rel_range, range, values)") from None
        return out

    @property
    def parameters(self) -> dict[str, DistributionTable]:
        """The uncertain parameters, in the order written."""
        return dict(self.model_extra or {})


class ConfigFile(Table):
    """The whole file."""

    robot: RobotTable = Field(default_factory=RobotTable)
    lqr: LqrTable = Field(default_factory=LqrTable)
    scenario: ScenarioTable = Field(default_factory=ScenarioTable)
    actuator: ActuatorTable = Field(default_factory=ActuatorTable)
    pid: PidTable = Field(default_factory=PidTable)
    cascade: CascadeTable = Field(default_factory=CascadeTable)
    place: PlaceTable = Field(default_factory=PlaceTable)
    wheeled_robot: WheeledRobotTable | None = None
    motor: MotorTable | None = None
    battery: BatteryTable | None = None
    safety: SafetyTable | None = None
    sensors: SensorsTable | None = None
    estimator: EstimatorTable = Field(default_factory=EstimatorTable)
    disturbance: list[DisturbanceTable] = Field(
        default_factory=lambda: [DisturbanceTable(kind="push", time=5.0, impulse=0.5)])
    runtime: RuntimeTable = Field(default_factory=RuntimeTable)
    hardware: HardwareTable | None = None
    arduino: ArduinoTable | None = None
    drive: DriveTable | None = None
    command: list[CommandTable] = Field(default_factory=list)
    waypoint: list[WaypointTable] = Field(default_factory=list)
    robust: RobustTable | None = None


POLOLU_WHEEL_COUNTS = 48 * 46.85
"""Counts a wheel turn (every edge) with no encoder table: Pololu's 12-line encoder, 47:1."""


def wheel_counts(tables: ConfigFile) -> float:
    """Counts a wheel turn on every edge of both channels: ``[hardware]
    wheel_counts_per_rev`` where written, else ``[sensors.encoder]``'s counts_per_rev ×
    gear_ratio (the one source the simulator reads too)."""
    hardware = tables.hardware
    if hardware is not None and hardware.wheel_counts_per_rev is not None:
        return float(hardware.wheel_counts_per_rev)
    encoder = tables.sensors.encoder if tables.sensors is not None else None
    if encoder is not None:
        return float(encoder.counts_per_rev * encoder.gear_ratio)
    return POLOLU_WHEEL_COUNTS
