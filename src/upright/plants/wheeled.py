"""A two-wheeled self-balancing robot: a body on an axle, driven by motor torque between them."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray, nonnegative, positive
from upright.errors import ParameterError
from upright.interfaces import SEED_STATE_NAMES, LinearModel

__all__ = ["WheeledRobot", "wheeled_accel", "wheeled_jacobian"]


def wheeled_accel(p: Any, v: Any, theta: Any, omega: Any, tau: Any, Qx: Any, Qth: Any
                  ) -> tuple[Any, Any]:
    """ẍ and θ̈ of the two-wheeled robot (Lagrangian, exact), plain arithmetic for numpy and
    numba alike. ``p`` = :attr:`WheeledRobot.kernel_params`; tau the total wheel torque (N·m)."""
    m, l, g, r, A11, A12c, A22, b, c = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]
    s, co = np.sin(theta), np.cos(theta)
    rel = v / r + omega  # the wheels' rotation relative to the body (what the motors turn)
    r1 = tau / r - b * v - c * rel / r + Qx - m * l * omega * omega * s
    r2 = tau - c * rel + Qth + m * g * l * s
    a12 = A12c - m * l * co
    D = A11 * A22 - a12 * a12
    return (A22 * r1 - a12 * r2) / D, (A11 * r2 - a12 * r1) / D


def wheeled_jacobian(p: Any, v: float, theta: float, omega: float, tau: float, A: Any,
                     B: Any) -> None:
    """Write ∂f/∂x into A (4 × 4) and ∂f/∂τ into B (4 × 1), in closed form (quotient rule on
    :func:`wheeled_accel`)."""
    m, l, g, r, A11, A12c, A22, b, c = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]
    s, co = math.sin(theta), math.cos(theta)
    rel = v / r + omega
    r1 = tau / r - b * v - c * rel / r - m * l * omega * omega * s
    r2 = tau - c * rel + m * g * l * s
    a12 = A12c - m * l * co
    D = A11 * A22 - a12 * a12
    xdd, thdd = (A22 * r1 - a12 * r2) / D, (A11 * r2 - a12 * r1) / D
    a12_t = m * l * s
    D_t = -2.0 * a12 * a12_t
    r1_v, r2_v = -b - c / (r * r), -c / r
    r1_w, r2_w = -c / r - 2.0 * m * l * omega * s, -c
    r1_t, r2_t = -m * l * omega * omega * co, m * g * l * co
    for i in range(4):
        for j in range(4):
            A[i, j] = 0.0
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    A[1, 1] = (A22 * r1_v - a12 * r2_v) / D
    A[3, 1] = (A11 * r2_v - a12 * r1_v) / D
    A[1, 2] = (A22 * r1_t - a12_t * r2 - a12 * r2_t - xdd * D_t) / D
    A[3, 2] = (A11 * r2_t - a12_t * r1 - a12 * r1_t - thdd * D_t) / D
    A[1, 3] = (A22 * r1_w - a12 * r2_w) / D
    A[3, 3] = (A11 * r2_w - a12 * r1_w) / D
    B[0, 0] = 0.0
    B[1, 0] = (A22 / r - a12) / D
    B[2, 0] = 0.0
    B[3, 0] = (A11 - a12 / r) / D


@dataclass(frozen=True)
class WheeledRobot:
    r"""A two-wheeled balancing robot: the body pivots on the axle, motors on the body turn the
    wheels, and the wheels roll without slipping.

    **States** as the seed's (DESIGN.md): ``[x, x_dot, theta, theta_dot]`` — the axle's
    position along the floor (m) and velocity, the body's tilt from upright (θ > 0 leans
    towards −x) and its rate.

    **Input**: ``tau`` (N·m), the total torque the motors apply to the wheels (all motors
    together), positive driving the robot towards +x. Its reaction acts on the body:
    the generalised forces are Q_x = τ/r and Q_θ = +τ (virtual work τ·δ(x/r + θ), x/r + θ being
    the wheels' rotation relative to the body, which is what the motors and encoders turn).

    **Model** (Lagrange, exact). With the rotors spinning at N·(ẋ/r + θ̇) relative to the body,
    the kinetic energy T = ½M₁₁ẋ² + M₁₂(θ)ẋθ̇ + ½M₂₂θ̇² has

        M₁₁ = m_w + J_w/r² + m + n J_m N²/r²
        M₁₂ = −m l cos θ + n J_m N(N − 1)/r
        M₂₂ = I + m l² + n J_m (N − 1)²

    (n motors of rotor inertia J_m, gear ratio N; wheels of total mass m_w and inertia J_w), and

        M₁₁ẍ + M₁₂θ̈ + m l θ̇² sin θ = τ/r − b ẋ − c(ẋ/r + θ̇)/r
        M₁₂ẍ + M₂₂θ̈ − m g l sin θ  = τ − c(ẋ/r + θ̇)

    with rolling friction b (N·s/m) and gear friction c (N·m·s/rad, on the relative rotation).
    With no wheel or rotor inertia, m_w = M and the reaction on the body removed, this is the
    seed's cart-pole with F = τ/r (a test checks it).

    Parameters
    ----------
    body_mass, com_height : float
        m (kg) and l (m, centre of mass above the axle).
    body_inertia : float, optional
        I about the body's centre of mass (kg·m²); default m l²/3 as the seed's.
    wheel_radius, wheel_mass : float
        r (m) and m_w (kg, all wheels together).
    wheel_inertia : float, optional
        J_w about the axle (kg·m², all wheels); default m_w r²/2 (solid discs).
    rotor_inertia, gear_ratio, motors : float, float, int
        J_m per motor (kg·m², default 0), N (≥ 1, default 1) and n (default 2).
    gravity, rolling_friction, gear_friction : float
        g (9.81), b (0), c (0).

    Version history: 0.1 — first version.
    """

    body_mass: float
    com_height: float
    wheel_radius: float
    wheel_mass: float
    body_inertia: float | None = None
    wheel_inertia: float | None = None
    rotor_inertia: float = 0.0
    gear_ratio: float = 1.0
    motors: int = 2
    gravity: float = 9.81
    rolling_friction: float = 0.0
    gear_friction: float = 0.0

    kernel_kind: ClassVar[int] = 1  # upright.plants.integrate.WHEELED
    state_names: ClassVar[tuple[str, ...]] = SEED_STATE_NAMES
    input_names: ClassVar[tuple[str, ...]] = ("tau",)
    reference_names: ClassVar[tuple[str, ...]] = SEED_STATE_NAMES
    """What the reference r_k of a run holds: a state to regulate to."""
    accel = staticmethod(wheeled_accel)

    def __post_init__(self) -> None:
        values: dict[str, Any] = {
            "body_mass": positive("body_mass", self.body_mass, "kg"),
            "com_height": positive("com_height", self.com_height, "m"),
            "wheel_radius": positive("wheel_radius", self.wheel_radius, "m"),
            "wheel_mass": positive("wheel_mass", self.wheel_mass, "kg"),
            "rotor_inertia": nonnegative("rotor_inertia", self.rotor_inertia, "kg·m²"),
            "gravity": positive("gravity", self.gravity, "m/s^2"),
            "rolling_friction": nonnegative("rolling_friction", self.rolling_friction, "N*s/m"),
            "gear_friction": nonnegative("gear_friction", self.gear_friction, "N·m·s/rad"),
        }
        ratio = positive("gear_ratio", self.gear_ratio)
        if ratio < 1.0:
            raise ParameterError("gear_ratio", self.gear_ratio, "a reduction >= 1")
        values["gear_ratio"] = ratio
        if isinstance(self.motors, bool) or not isinstance(self.motors, int) or self.motors < 1:
            raise ParameterError("motors", self.motors, "an integer >= 1")
        m, l = values["body_mass"], values["com_height"]
        values["body_inertia"] = (m * l * l / 3.0 if self.body_inertia is None
                                  else positive("body_inertia", self.body_inertia, "kg·m²"))
        r, mw = values["wheel_radius"], values["wheel_mass"]
        values["wheel_inertia"] = (mw * r * r / 2.0 if self.wheel_inertia is None
                                   else positive("wheel_inertia", self.wheel_inertia, "kg·m²"))
        for name, value in values.items():
            object.__setattr__(self, name, value)

    # -- derived quantities -------------------------------------------------------------------
    @property
    def I(self) -> float:  # noqa: E743 - the body inertia, the seed's symbol
        """The body's inertia about its centre of mass (kg·m²)."""
        assert self.body_inertia is not None
        return self.body_inertia

    @property
    def reflected_inertia(self) -> float:
        """n J_m N², the rotors' inertia seen at the wheels (kg·m²)."""
        return self.motors * self.rotor_inertia * self.gear_ratio**2

    @property
    def kernel_params(self) -> FloatArray:
        """[m, l, g, r, M₁₁, M₁₂ constant part, M₂₂, b, c] for :func:`wheeled_accel`."""
        m, l, r, N = self.body_mass, self.com_height, self.wheel_radius, self.gear_ratio
        assert self.wheel_inertia is not None
        nJ = self.motors * self.rotor_inertia
        A11 = self.wheel_mass + self.wheel_inertia / r**2 + m + nJ * N**2 / r**2
        A12c = nJ * N * (N - 1.0) / r
        A22 = self.I + m * l**2 + nJ * (N - 1.0) ** 2
        return np.array([m, l, self.gravity, r, A11, A12c, A22, self.rolling_friction,
                         self.gear_friction])

    @property
    def parameters(self) -> dict[str, float]:
        """All parameters by name, SI, the defaults resolved."""
        return {name: float(getattr(self, name)) for name in (
            "body_mass", "com_height", "body_inertia", "wheel_radius", "wheel_mass",
            "wheel_inertia", "rotor_inertia", "gear_ratio", "motors", "gravity",
            "rolling_friction", "gear_friction")}

    # -- the one dynamics function ------------------------------------------------------------
    def dynamics(self, x: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> FloatArray:
        """ẋ = f(x, τ) for states of shape (..., 4); u broadcastable to (..., 1) in N·m; w
        optional external generalised forces (Q_x N, Q_θ N·m), shape (..., 2)."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != (4,):
            raise ValueError(f"x has shape {x.shape}: expected (..., 4)")
        batch = x.shape[:-1]
        tau = np.broadcast_to(np.asarray(u, dtype=np.float64), (*batch, 1))[..., 0]
        W = np.broadcast_to(np.asarray(0.0 if w is None else w, dtype=np.float64), (*batch, 2))
        xdd, thdd = wheeled_accel(self.kernel_params, x[..., 1], x[..., 2], x[..., 3], tau,
                                  W[..., 0], W[..., 1])
        return np.stack([x[..., 1], xdd, x[..., 3], thdd], axis=-1)

    def jacobian(self, x: ArrayLike, u: float) -> tuple[FloatArray, FloatArray]:
        """∂f/∂x (4 × 4) and ∂f/∂τ (4 × 1) at (x, τ), closed form."""
        _, v, theta, omega = (float(value) for value in np.asarray(x, dtype=np.float64))
        A, B = np.zeros((4, 4)), np.zeros((4, 1))
        wheeled_jacobian(self.kernel_params, v, theta, omega, float(u), A, B)
        return A, B

    def linearize(self) -> LinearModel:
        """The continuous linear model about upright (x = 0, τ = 0), in closed form."""
        A, B = self.jacobian(np.zeros(4), 0.0)
        A[A == 0.0] = 0.0
        return LinearModel(A=A, B=B, x_eq=np.zeros(4), u_eq=np.zeros(1), dt=None,
                           state_names=SEED_STATE_NAMES, input_names=("tau",))

    def energy(self, x: ArrayLike) -> FloatArray:
        """T + V (J), V = 0 at the axle's height."""
        x = np.asarray(x, dtype=np.float64)
        v, theta, omega = x[..., 1], x[..., 2], x[..., 3]
        p = self.kernel_params
        m, l, A11, A12c, A22 = p[0], p[1], p[4], p[5], p[6]
        M12 = A12c - m * l * np.cos(theta)
        kinetic = 0.5 * A11 * v**2 + M12 * v * omega + 0.5 * A22 * omega**2
        return np.asarray(kinetic + m * self.gravity * l * np.cos(theta))
