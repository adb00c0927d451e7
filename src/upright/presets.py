"""Robots to start from: the seed's worked example, and a hobby two-wheeler built from real parts.

The hobby robot: two Pololu 25D HP 12 V 47:1 gearmotors (#4845, 48-count encoders on the motor
shafts, 2248.86 counts per wheel turn), 80 mm wheels (r = 40 mm), an MPU-6050 on the body, a 3S
LiPo battery (12.6 V full, 9.9 V empty at 3.3 V a cell, ~0.15 Ω with its leads), a 200 Hz
loop. Masses and geometry are those of a typical build and are assumptions, not measurements:
a 0.9 kg body (battery included) with its centre of mass 10 cm above the axle, 40 g a wheel,
rotor inertia 2e-7 kg·m² a motor (typical of 25 mm motors; Pololu does not give it).

The hobby robot that turns (:data:`HOBBY_TURNING`) is the same robot with its wheels on a
16 cm track. Pololu's #4845 is 25 mm across and 67 mm long, and its 4 mm D shaft stands 12.5 mm
out of the gearbox (its product page): two end to end, shafts outward, with an 80 × 10 mm wheel
on each, put the contact points 2 × 67 + 2 × (12.5 − 5) = 149 mm apart, and a bracket or a
spacer each side makes it about 16 cm. Like the masses, a typical build, not a measurement.
Its body's roll and yaw inertias are those of a plate 2l = 20 cm high and 16 cm wide
(m(4l² + d²)/12 and m d²/12: 4.9e-3 and 1.9e-3 kg·m²), a fair guess for a battery pack low
between the motors; 1 mN·m·s/rad of gear friction. Its wheels stay on the floor below a
lateral acceleration of g b / h = 5.95 m/s².
"""

from __future__ import annotations

from dataclasses import dataclass

from upright.actuate.motors import POLOLU_25D_HP_12V_47, Battery, DCMotor
from upright.plants import DiffDriveRobot, Robot, WheeledRobot
from upright.sense.sensors import MPU6050, Imu, WheelEncoder

__all__ = ["HOBBY", "HOBBY_Q", "HOBBY_R", "HOBBY_TURNING", "SEED", "TURNING_Q", "TURNING_R",
           "HobbyRobot"]

SEED = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
"""The seed's Step 1: M = m = 0.5 kg, l = 0.15 m, I = m l²/3, g = 9.81."""


@dataclass(frozen=True)
class HobbyRobot:
    """A complete robot: the plant, its motors and battery, its sensors and its loop rate."""

    robot: WheeledRobot
    motor: DCMotor
    motors: int
    battery: Battery
    imu: Imu
    encoder: WheelEncoder
    rate: float


HOBBY = HobbyRobot(
    robot=WheeledRobot(body_mass=0.9, com_height=0.10, wheel_radius=0.04, wheel_mass=0.08,
                       rotor_inertia=2e-7, gear_ratio=46.85),
    motor=POLOLU_25D_HP_12V_47,
    motors=2,
    battery=Battery(voltage=12.6, internal_resistance=0.15, empty_voltage=9.9),
    imu=MPU6050(height=0.12),
    encoder=WheelEncoder(counts_per_rev=48, gear_ratio=46.85, wheel_radius=0.04),
    rate=200.0,
)

HOBBY_TURNING = DiffDriveRobot(
    body_mass=0.9, com_height=0.10, wheel_radius=0.04, wheel_mass=0.08, track_width=0.16,
    rotor_inertia=2e-7, gear_ratio=46.85, gear_friction=1e-3)
"""The hobby robot with its heading: the module docstring's 16 cm track."""

HOBBY_FORCE_SIGMA = 0.02
"""The model-based filters' unmodelled torque (N·m, σ of the force state's step) on a robot with
motors. A trade-off, measured in issue 24 on the init robots: a fixed battery belief (11.1 V
believed, 12.6 V full: 13.5% more torque than the filter is told) wants it large — at 0.02
the turning robot's EKF tilt estimate sits 4.8° wrong driving at 0.4 m/s, 6.3° at 0.6 m/s, at
0.08 within 0.01° — while a wrong centre of mass wants it small: at 0.02 the hobby design for a
centre of mass 30% high balances the true robot through the identification experiment, at
0.04 and above it falls (at 0.1, 20% high falls). Kept at 0.02: the measured battery
(``battery_monitor = "ina219"``) removes the first, and ``check`` warns of it."""

HOBBY_Q, HOBBY_R = (1000.0, 1.0, 10.0, 1.0), 100.0
"""The hobby robot's LQR weights, on the plant with its motors' back-EMF damping (the command
in N·m at standstill): Q_x = 1000 keeps the position's return to about 1 s (the slowest
closed-loop pole, −1.0 1/s; with Q_x = 1 the damping leaves it at −0.03) and R = 100 a peak
duty of about 0.3 from a 0.1 rad lean."""

TURNING_Q, TURNING_R = (1000.0, 1.0, 10.0, 1.0, 10.0, 1.0), (100.0, 100.0)
"""The robot that turns: the hobby weights on (x, v, θ, θ̇) and Q_ψ = 10, whose heading
returns in about 0.7 s (pole −1.5 1/s) with the motors' damping on the yaw."""
