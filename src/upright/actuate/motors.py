"""DC gearmotors and batteries, from the datasheet to wheel torque (issue 5's first part).

Model (per motor; inductance neglected, L/R ≪ the loop period): the terminal voltage is
duty·V_battery, the current i = (V − K_e ω)/R through the winding's resistance against the
back-EMF of the output-shaft speed ω, and the output torque is η K_t i less a Coulomb friction
τ_c (opposing motion; at standstill it only holds up to τ_c). K_t = K_e in SI units, both at
the output shaft (the motor's constants × the gear ratio). With several motors and a battery
of internal resistance R_b, the terminal voltage sags with the total current.

:class:`MotorDrive` is the simulator's actuator: its drive law runs at every RK4 stage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from upright._checks import FloatArray, nonnegative, positive
from upright._codes import MOTOR
from upright.errors import ParameterError
from upright.interfaces import Bounds, DriveLaw

__all__ = [
    "POLOLU_25D_HP_12V_47",
    "POLOLU_MICRO_HPCB_6V_75",
    "Battery",
    "BatteryMonitor",
    "DCMotor",
    "MotorDrive",
    "from_datasheet",
    "motor_torque",
    "motor_torques",
]

KG_CM = 9.80665e-2  # N·m per kg·cm
WHEEL_80MM = 0.040  # m: the radius of Pololu's 80 × 10 mm wheel, for the 25D gearmotors
WHEEL_42MM = 0.021  # m: the radius of Pololu's 42 × 19 mm wheel, for micro metal gearmotors


@dataclass(frozen=True)
class DCMotor:
    """One brushed DC gearmotor, constants at the output shaft.

    Parameters
    ----------
    resistance : float
        R (Ω), > 0.
    torque_constant : float
        K_t = K_e at the output shaft (N·m/A = V·s/rad), > 0.
    efficiency : float
        η of the gearbox, in (0, 1].
    friction_torque : float
        Coulomb friction τ_c at the output (N·m), ≥ 0.
    rated_voltage : float
        The datasheet's voltage (V), > 0.
    current_limit : float
        |i| ≤ this (A), > 0 (inf: none).
    deadband : float
        |duty| below this gives no voltage (fraction of full duty, in [0, 1)).
    """

    resistance: float
    torque_constant: float
    efficiency: float
    friction_torque: float
    rated_voltage: float
    current_limit: float = math.inf
    deadband: float = 0.0

    def __post_init__(self) -> None:
        positive("resistance", self.resistance, "ohm")
        positive("torque_constant", self.torque_constant, "N·m/A")
        positive("rated_voltage", self.rated_voltage, "V")
        nonnegative("friction_torque", self.friction_torque, "N·m")
        if not (isinstance(self.efficiency, int | float) and 0.0 < self.efficiency <= 1.0):
            raise ParameterError("efficiency", self.efficiency, "a number in (0, 1]")
        if not (isinstance(self.current_limit, int | float) and self.current_limit > 0):
            raise ParameterError("current_limit", self.current_limit, "a number > 0 (A)")
        if not (isinstance(self.deadband, int | float) and 0.0 <= self.deadband < 1.0):
            raise ParameterError("deadband", self.deadband, "a fraction in [0, 1)")

    def current(self, voltage: float, speed: float) -> float:
        """i (A) at terminal voltage V and output speed ω (rad/s), within the current limit."""
        i = (voltage - self.torque_constant * speed) / self.resistance
        return min(max(i, -self.current_limit), self.current_limit)

    def torque(self, duty: float, speed: float, battery_voltage: float) -> float:
        """Output torque (N·m) at PWM duty ∈ [−1, 1] and output speed ω (rad/s)."""
        if not math.isfinite(duty):
            raise ParameterError("duty", duty, "a finite number in [-1, 1]")
        q = np.array([1.0, self.resistance, self.torque_constant, self.efficiency,
                      self.friction_torque, self.current_limit, self.deadband, battery_voltage,
                      0.0])
        return float(motor_torque(q, float(duty), float(speed)))

    def free_speed(self, voltage: float) -> float:
        """The no-load output speed (rad/s): η K_t i = τ_c with i = (V − K_e ω)/R."""
        K, R = self.torque_constant, self.resistance
        return (voltage - R * self.friction_torque / (self.efficiency * K)) / K

    def stall_torque(self, voltage: float) -> float:
        """The output torque at standstill (N·m)."""
        return max(self.torque(1.0, 0.0, voltage), 0.0)


@dataclass(frozen=True)
class Battery:
    """A battery: open-circuit voltage ``voltage`` (V) sagging through ``internal_resistance``
    (Ω) with the current drawn; ``charge`` ∈ (0, 1] scales the open-circuit voltage linearly
    between ``empty_voltage`` and ``voltage`` (a simple state-of-charge model)."""

    voltage: float
    internal_resistance: float = 0.0
    empty_voltage: float | None = None
    charge: float = 1.0

    def __post_init__(self) -> None:
        positive("voltage", self.voltage, "V")
        nonnegative("internal_resistance", self.internal_resistance, "ohm")
        if not (isinstance(self.charge, int | float) and 0.0 < self.charge <= 1.0):
            raise ParameterError("charge", self.charge, "a fraction in (0, 1]")
        if self.empty_voltage is not None:
            empty = positive("empty_voltage", self.empty_voltage, "V")
            if empty >= self.voltage:
                raise ParameterError("empty_voltage", empty, f"below voltage = {self.voltage}")

    @property
    def open_circuit(self) -> float:
        """The open-circuit voltage at this charge (V)."""
        empty = self.voltage if self.empty_voltage is None else self.empty_voltage
        return empty + self.charge * (self.voltage - empty)

    def terminal(self, current: float) -> float:
        """The voltage at the terminals while ``current`` (A) is drawn."""
        return self.open_circuit - self.internal_resistance * current


@dataclass(frozen=True)
class BatteryMonitor:
    """What the robot believes its battery's voltage is, the voltage its PWM mapper scales
    by: ``kind`` "fixed" — no monitor, the configured constant ``voltage`` (V) whatever the
    charge —, or "ina219" — a TI INA219 reading the bus voltage in 4 mV steps (datasheet,
    register 02h, bits 15:3; a 12-bit conversion takes 532 µs, so every tick of a 100–500 Hz loop
    reads a fresh one). It reads the open-circuit voltage at the run's charge: the sag under
    the motors' current is not in the reading (the mapper's duty is scaled by the voltage
    before the sag, as the motor model's battery term has it)."""

    kind: str = "ina219"
    voltage: float = 11.1
    lsb: float = 0.004

    def __post_init__(self) -> None:
        if self.kind not in ("fixed", "ina219"):
            raise ParameterError("battery_monitor", self.kind, '"fixed" or "ina219"')
        positive("battery_voltage", self.voltage, "V")
        positive("lsb", self.lsb, "V")

    def read(self, open_circuit: float) -> float:
        """The reading (V) when the battery's open-circuit voltage is ``open_circuit``."""
        if self.kind == "fixed":
            return float(self.voltage)
        return float(round(open_circuit / self.lsb) * self.lsb)


def from_datasheet(*, voltage: float, free_rpm: float, free_current: float, stall_kg_cm: float,
                   stall_current: float) -> DCMotor:
    """A :class:`DCMotor` that reproduces a datasheet's no-load and stall points exactly.

    R = V/I_stall; K = (V − R I_free)/ω_free; the no-load current is what friction costs,
    τ_c = η K I_free; and the stall torque η K I_stall − τ_c gives η.
    """
    R = voltage / stall_current
    w_free = free_rpm * 2.0 * math.pi / 60.0
    K = (voltage - R * free_current) / w_free
    eta = stall_kg_cm * KG_CM / (K * (stall_current - free_current))
    return DCMotor(resistance=R, torque_constant=K, efficiency=min(eta, 1.0),
                   friction_torque=eta * K * free_current, rated_voltage=voltage)


POLOLU_25D_HP_12V_47 = from_datasheet(voltage=12.0, free_rpm=220.0, free_current=0.30,
                                      stall_kg_cm=15.0, stall_current=5.0)
"""Pololu #4845, 47:1 (46.85:1) 25D HP 12 V with a 48 CPR encoder: 220 RPM and 300 mA free,
15 kg·cm and 5.0 A at stall, at 12 V (pololu.com/product/4845)."""

POLOLU_MICRO_HPCB_6V_75 = from_datasheet(voltage=6.0, free_rpm=450.0, free_current=0.16,
                                         stall_kg_cm=1.0, stall_current=1.5)
"""Pololu 75:1 (75.81:1) micro metal gearmotor HPCB 6 V: Pololu gives the 12 V #5215 as 450 RPM
and 80 mA free, 1.0 kg·cm and 0.75 A at stall, and states that the 6 V HPCB performs the same at
6 V with twice the current (pololu.com/product/5215)."""


def motor_torque(q: Any, duty: float, speed: float) -> float:
    """Total output torque (N·m) of n identical motors at PWM duty and output speed ω (rad/s).

    q = [n, R, K, η, τ_c, current limit, deadband, V_open-circuit, R_battery]. The battery's
    terminal voltage sags with the current the PWM draws (duty × motor current, for n motors):
    i = (d V_oc − K ω) / (R + n R_b d²), limited, then τ = n(η K i ∓ τ_c). Plain float arithmetic
    for numba: the simulator's drive law (compiled in :mod:`upright.plants.integrate`) and
    :meth:`DCMotor.torque` share it.
    """
    n, R, K, eta, tc, ilim, db, Voc, Rb = q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8]
    # limits as conditionals: the same choice in Python and compiled, signed zeros included
    d = -1.0 if duty < -1.0 else (1.0 if duty > 1.0 else duty)
    if abs(d) < db:
        d = 0.0
    i = (d * Voc - K * speed) / (R + n * Rb * d * d)
    i = -ilim if i < -ilim else (ilim if i > ilim else i)
    drive = eta * K * i
    if speed > 0.0:
        torque = drive - tc
    elif speed < 0.0:
        torque = drive + tc
    else:
        left = abs(drive) - tc
        torque = math.copysign(left if left > 0.0 else 0.0, drive)
    return float(n * torque)


def motor_torques(q: Any, duty_l: float, duty_r: float, speed_l: float, speed_r: float
                  ) -> tuple[float, float]:
    """The left and right wheels' torques (N·m) of the turning robot: n/2 motors a wheel
    (q as :func:`motor_torque`'s, n = q[0]) on one battery, at their duties and output
    speeds. The battery's terminal voltage V is shared: with i_j = (d_j V − K ω_j)/R and
    V = V_oc − R_b (n/2) Σ d_j i_j,

        V = (V_oc + (n/2)(R_b K / R) Σ d_j ω_j) / (1 + (n/2)(R_b / R) Σ d_j²),

    so a turn's unequal duties sag it for both wheels; with equal duties and speeds each
    wheel's torque is half of :func:`motor_torque`'s. Plain float arithmetic for numba."""
    n, R, K, eta, tc, ilim, db, Voc, Rb = q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8]
    half = 0.5 * n
    dl = -1.0 if duty_l < -1.0 else (1.0 if duty_l > 1.0 else duty_l)
    dr = -1.0 if duty_r < -1.0 else (1.0 if duty_r > 1.0 else duty_r)
    if abs(dl) < db:
        dl = 0.0
    if abs(dr) < db:
        dr = 0.0
    V = ((Voc + half * Rb * K * (dl * speed_l + dr * speed_r) / R)
         / (1.0 + half * Rb * (dl * dl + dr * dr) / R))
    il = (dl * V - K * speed_l) / R
    ir = (dr * V - K * speed_r) / R
    il = -ilim if il < -ilim else (ilim if il > ilim else il)
    ir = -ilim if ir < -ilim else (ilim if ir > ilim else ir)
    # each against Coulomb friction as motor_torque's (written out: numba compiles this whole)
    fl, fr = eta * K * il, eta * K * ir
    tl = (fl - math.copysign(tc, speed_l) if speed_l != 0.0
          else math.copysign(max(abs(fl) - tc, 0.0), fl))
    tr = (fr - math.copysign(tc, speed_r) if speed_r != 0.0
          else math.copysign(max(abs(fr) - tc, 0.0), fr))
    return float(half * tl), float(half * tr)


class MotorDrive:
    """The actuator of a two-wheeled robot: n DC gearmotors on a battery, commanded by PWM duty
    ∈ [−1, 1]; at every physics substep the wheels' torque follows from the duty and the
    wheels' speed relative to the body, (ẋ/r + θ̇) (so the available torque falls with speed:
    saturation is a voltage limit, not a torque limit). On the turning robot the command is
    two duties [left, right], half the motors a wheel (:func:`motor_torques`), each wheel at its
    own speed ((v ∓ bψ̇)/r + θ̇)."""

    def __init__(self, motor: DCMotor, battery: Battery, wheel_radius: float,
                 motors: int = 2, *, monitor: BatteryMonitor | None = None) -> None:
        self.motor, self.battery, self.monitor = motor, battery, monitor
        self.wheel_radius = positive("wheel_radius", wheel_radius, "m")
        if isinstance(motors, bool) or not isinstance(motors, int) or motors < 1:
            raise ParameterError("motors", motors, "an integer >= 1")
        self.motors = motors

    def drive_law(self) -> DriveLaw:
        """DC motors on the battery (:class:`~upright.interfaces.DriveLaw` kind 1)."""
        return DriveLaw(kind=MOTOR, q=self.drive_params())

    def drive_params(self) -> FloatArray:
        """q of :func:`motor_torque`, and the wheel radius."""
        m, b = self.motor, self.battery
        return np.array([self.motors, m.resistance, m.torque_constant, m.efficiency,
                         m.friction_torque, m.current_limit, m.deadband, b.open_circuit,
                         b.internal_resistance, self.wheel_radius])

    @staticmethod
    def drive(q: Any, duty: float, v: float, theta: float, omega: float) -> float:
        """The wheels' total torque at this stage of the integration."""
        return motor_torque(q, duty, v / q[9] + omega)

    def reset(self, rng: Any = None) -> None:
        """No run state."""

    def battery_voltage(self) -> float:
        """What the robot reads of its battery: its :class:`BatteryMonitor`'s reading, or
        without one the open-circuit voltage at this charge exactly (the sag under load is in
        the drive law)."""
        if self.monitor is None:
            return self.battery.open_circuit
        return self.monitor.read(self.battery.open_circuit)

    def terminal_voltage(self, duties: Any, speeds: Any) -> float:
        """What the robot's monitor reads at the battery's terminals while the motors run at
        ``duties`` (one, or [left, right]) and output ``speeds`` (rad/s): the open-circuit
        voltage less the sag of the current the PWM draws (:func:`motor_torque`'s and
        :func:`motor_torques`' battery), through an INA219 monitor's 4 mV steps; exactly
        without one, or with a fixed one (whose constant is what the mapper believes, not a
        reading: a log's column is the divider's or monitor's reading of the terminals)."""
        q = self.drive_params()
        n, R, K, ilim, db, Voc, Rb = q[0], q[1], q[2], q[5], q[6], q[7], q[8]
        d = [0.0 if abs(v) < db else min(max(float(v), -1.0), 1.0)
             for v in np.atleast_1d(duties)]
        w = [float(v) for v in np.atleast_1d(speeds)]
        if len(d) == 1:
            i = min(max((d[0] * Voc - K * w[0]) / (R + n * Rb * d[0] ** 2), -ilim), ilim)
            V = Voc - n * Rb * d[0] * i
        else:
            half = 0.5 * n
            V = ((Voc + half * Rb * K * (d[0] * w[0] + d[1] * w[1]) / R)
                 / (1.0 + half * Rb * (d[0] ** 2 + d[1] ** 2) / R))
        return V if self.monitor is None or self.monitor.kind == "fixed" else self.monitor.read(V)

    def bounds(self, m: int) -> Bounds:
        """Duty in [−1, 1]."""
        return Bounds(lower=np.full(m, -1.0), upper=np.full(m, 1.0))

    def apply(self, u: FloatArray) -> FloatArray:
        """The duty, clipped to [−1, 1]."""
        return np.asarray(np.minimum(np.maximum(u, -1.0), 1.0), dtype=np.float64)
