"""Disturbances: pushes on the body and torques on it, scheduled on the physics grid.

A horizontal force P on the body at height h above the axle enters through the generalised
forces Q_x = P, Q_θ = −P h cos θ (DESIGN.md); a positive P pushes towards +x. An impulse J (N·s)
changes the generalised momenta by (J, −J h cos θ) at once, so the velocities jump by
M(θ)⁻¹ (J, −J h cos θ). Magnitudes may be arrays of shape (B,) to push each robot of a batch
differently.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from upright._checks import nonnegative
from upright.errors import ParameterError

__all__ = ["ConstantForce", "ConstantTorque", "Disturbance", "Push", "force_tables", "tables"]


def _magnitude(field: str, value: Any, unit: str) -> Any:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim > 1 or not np.all(np.isfinite(array)):
        raise ParameterError(field, value, f"a finite number or a (B,) array ({unit})")
    return float(array) if array.ndim == 0 else array


def _interval(record: Any) -> None:
    """Check and set a frozen record's [start, end) (s)."""
    start = nonnegative("start", record.start, "s")
    end = float(record.end)
    if not end > start:
        raise ParameterError("end", record.end, f"a time after start = {start} s")
    object.__setattr__(record, "start", start)
    object.__setattr__(record, "end", end)


def _height(value: float | None) -> float | None:
    return None if value is None else nonnegative("height", value, "m")


@dataclass(frozen=True, eq=False)
class Push:
    """An impulse ``impulse`` (N·s, + towards +x) at time ``time`` (s), at ``height`` above the
    axle (default: the body's centre of mass). Applied at the first physics instant ≥ time."""

    time: float
    impulse: Any
    height: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", nonnegative("time", self.time, "s"))
        object.__setattr__(self, "impulse", _magnitude("impulse", self.impulse, "N*s"))
        object.__setattr__(self, "height", _height(self.height))

    @property
    def start(self) -> float:
        """When it acts (s)."""
        return self.time


@dataclass(frozen=True, eq=False)
class ConstantForce:
    """A horizontal force ``force`` (N) on the body at ``height`` over [start, end) (s).

    Acts on the physics substeps that begin inside the interval."""

    start: float
    end: float
    force: Any
    height: float | None = None

    def __post_init__(self) -> None:
        _interval(self)
        object.__setattr__(self, "force", _magnitude("force", self.force, "N"))
        object.__setattr__(self, "height", _height(self.height))


@dataclass(frozen=True, eq=False)
class ConstantTorque:
    """A torque ``torque`` (N·m) on the body over [start, end): a centre-of-mass offset
    (torque = m g δ for an offset δ towards −x) or a slope. Positive tips the body to θ > 0."""

    torque: Any
    start: float = 0.0
    end: float = math.inf

    def __post_init__(self) -> None:
        _interval(self)
        object.__setattr__(self, "torque", _magnitude("torque", self.torque, "N·m"))


Disturbance = Push | ConstantForce | ConstantTorque


def describe(d: Disturbance) -> dict[str, Any]:
    """A JSON-friendly record of a disturbance (for results and plots)."""
    def plain(value: Any) -> Any:
        return value.tolist() if isinstance(value, np.ndarray) else value

    if isinstance(d, Push):
        return {"kind": "push", "time": d.time, "impulse": plain(d.impulse), "height": d.height}
    if isinstance(d, ConstantForce):
        return {"kind": "force", "start": d.start, "end": d.end, "force": plain(d.force),
                "height": d.height}
    return {"kind": "torque", "start": d.start, "end": d.end if math.isfinite(d.end) else None,
            "torque": plain(d.torque)}


def _per_robot(value: Any, B: int) -> Any:
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (B,)).copy()


def _arm(height: float | None, heights: Any) -> Any:
    return heights.copy() if height is None else np.full(heights.size, height)


def force_tables(disturbances: Sequence[Disturbance], heights: Any) -> tuple[Any, ...]:
    """The constant forces and torques as the tables of
    :func:`upright.plants.integrate.generalised_forces`: ``f_on (nF, 2)`` [start, end) s,
    ``f_mag (nF, B)`` N, ``f_arm (nF, B)`` m, ``q_on (nT, 2)`` s, ``q_mag (nT, B)`` N·m, for
    robots whose centres of mass are at ``heights`` (B,)."""
    B = heights.size
    forces = [d for d in disturbances if isinstance(d, ConstantForce)]
    torques = [d for d in disturbances if isinstance(d, ConstantTorque)]
    f_on = np.array([[d.start, d.end] for d in forces]).reshape(-1, 2)
    f_mag = np.array([_per_robot(d.force, B) for d in forces]).reshape(-1, B)
    f_arm = np.array([_arm(d.height, heights) for d in forces]).reshape(-1, B)
    q_on = np.array([[d.start, d.end] for d in torques]).reshape(-1, 2)
    q_mag = np.array([_per_robot(d.torque, B) for d in torques]).reshape(-1, B)
    return (f_on, f_mag, f_arm, q_on, q_mag)


def tables(disturbances: Sequence[Disturbance], heights: Any, h: float) -> tuple[Any, ...]:
    """:func:`force_tables` and the impulses on the physics grid of step h: ``j_at (nJ,)``
    the physics index (the first instant ≥ the push's time), ``j_mag (nJ, B)`` N·s,
    ``j_arm (nJ, B)`` m (the tables of :func:`upright.plants.integrate.substeps`)."""
    B = heights.size
    pushes = [d for d in disturbances if isinstance(d, Push)]
    j_at = np.array([math.ceil(d.time / h - 1e-9) for d in pushes], dtype=np.int64)
    j_mag = np.array([_per_robot(d.impulse, B) for d in pushes]).reshape(-1, B)
    j_arm = np.array([_arm(d.height, heights) for d in pushes]).reshape(-1, B)
    return (*force_tables(disturbances, heights), j_at, j_mag, j_arm)
