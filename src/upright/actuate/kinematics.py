"""The wheels' kinematics the drive needs: each wheel's rate relative to the body, which its
motor turns at. Here, below the plants, because the PWM mapper and the motors read it and the
turning plant's model is written in the same terms (:mod:`upright.plants.diffdrive` imports it
from here)."""

from __future__ import annotations

from typing import Any

__all__ = ["wheel_speeds"]


def wheel_speeds(x: Any, wheel_radius: float, half_track: float) -> tuple[float, float]:
    """Each wheel's rotation rate relative to the body (rad/s; what its motor turns at):
    (v ∓ bψ̇)/r + θ̇, left then right (the compiled integrator's drive law writes the same)."""
    spin = x[1] / wheel_radius + x[3]
    turn = half_track / wheel_radius * x[5]
    return float(spin - turn), float(spin + turn)
