"""The seed's robot: a body balanced on a driven base (a cart-pole), seed equations 1 and 2."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray, nonnegative, positive
from upright.errors import ParameterError
from upright.interfaces import SEED_STATE_NAMES, LinearModel

__all__ = ["Robot", "cartpole_accel", "cartpole_jacobian"]

LARGEST = 1e100
"""The largest parameter a robot takes (SI): beyond it the model's products overflow double
precision (a centre of mass 1e300 m high raised OverflowError in the default inertia)."""


def cartpole_accel(p: Any, v: Any, theta: Any, omega: Any, F: Any, Qx: Any, Qth: Any
                   ) -> tuple[Any, Any]:
    """ẍ and θ̈ of the seed's equations 1 and 2 with frictions, solved exactly.

    The single source of the robot's physics: :meth:`Robot.dynamics` calls it on numpy arrays,
    and the simulator's compiled integrator calls the same function compiled by numba on floats.
    ``p = [M, m, l, I, g, b, c]`` (:attr:`Robot.kernel_params`).
    """
    M, m, l, I, g, b, c = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    s, co = np.sin(theta), np.cos(theta)
    r1 = F - b * v - m * l * omega * omega * s + Qx
    r2 = m * g * l * s - c * omega + Qth
    a11, a22, a12 = M + m, I + m * l * l, m * l * co
    det = a11 * a22 - a12 * a12
    return (a22 * r1 + a12 * r2) / det, (a11 * r2 + a12 * r1) / det


def cartpole_jacobian(p: Any, v: float, theta: float, omega: float, F: float, A: Any,
                      B: Any) -> None:
    """Write ∂f/∂x into A (4 × 4) and ∂f/∂F into B (4 × 1) at (x, F), in closed form.

    With ẍ = (a₂₂r₁ + a₁₂r₂)/D, θ̈ = (a₁₁r₂ + a₁₂r₁)/D (a₁₂ = m l cos θ,
    D = a₁₁a₂₂ − a₁₂², r₁ = F − bẋ − m l θ̇² sin θ, r₂ = m g l sin θ − cθ̇), by the quotient
    rule. Plain float arithmetic, so the extended Kalman filter's compiled step uses it too.
    """
    M, m, l, I, g, b, c = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    s, co = math.sin(theta), math.cos(theta)
    a11, a22, a12 = M + m, I + m * l * l, m * l * co
    D = a11 * a22 - a12 * a12
    r1 = F - b * v - m * l * omega * omega * s
    r2 = m * g * l * s - c * omega
    xdd, thdd = (a22 * r1 + a12 * r2) / D, (a11 * r2 + a12 * r1) / D
    d_a12, d_D = -m * l * s, 2.0 * a12 * m * l * s  # ∂/∂θ
    d_r1, d_r2 = -m * l * omega * omega * co, m * g * l * co
    w_r1, w_r2 = -2.0 * m * l * omega * s, -c  # ∂/∂θ̇
    for i in range(4):
        for j in range(4):
            A[i, j] = 0.0
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    A[1, 1] = -a22 * b / D
    A[3, 1] = -a12 * b / D
    A[1, 2] = (a22 * d_r1 + d_a12 * r2 + a12 * d_r2 - xdd * d_D) / D
    A[3, 2] = (a11 * d_r2 + d_a12 * r1 + a12 * d_r1 - thdd * d_D) / D
    A[1, 3] = (a22 * w_r1 + a12 * w_r2) / D
    A[3, 3] = (a11 * w_r2 + a12 * w_r1) / D
    B[0, 0] = 0.0
    B[1, 0] = a22 / D
    B[2, 0] = 0.0
    B[3, 0] = a12 / D


@dataclass(frozen=True)
class Robot:
    r"""The seed's self-balancing robot: a rigid body on a pivot above a base driven by a force.

    **States** (DESIGN.md order)

    ===  ==========  =====  ==========================================================
    i    name        unit   meaning
    ===  ==========  =====  ==========================================================
    0    x           m      base position along the floor
    1    x_dot       m/s    base velocity
    2    theta       rad    body tilt from upright; θ > 0 leans the body towards −x
    3    theta_dot   rad/s  tilt rate
    ===  ==========  =====  ==========================================================

    **Input**: ``F`` (N), the horizontal drive force on the base; F > 0 pushes the base towards +x
    and makes θ̈ grow (the base runs out from under the body); to catch a body leaning towards −x
    (θ > 0) the base must move towards −x, so a stabilising gain on θ is positive.

    **Equations** (the seed's 1 and 2, with viscous base friction b and pivot friction c)::

        (M + m) ẍ − m l θ̈ cos θ + m l θ̇² sin θ = F − b ẋ
        (I + m l²) θ̈ − m l ẍ cos θ − m g l sin θ = −c θ̇

    solved exactly for ẍ and θ̈ (no small-angle approximation). The body's centre of mass is at
    (x − l sin θ, l cos θ); it touches the floor at |θ| = π/2. Optional external generalised forces
    ``w = (Q_x, Q_θ)`` enter on the right-hand sides (a horizontal push P at height h on the body
    gives Q_x = P, Q_θ = −P h cos θ).

    **Linearisation** about upright (θ = θ̇ = 0, F = 0), with p = I(M + m) + M m l² (seed eq. 4)::

        ẍ = [−(I + m l²) b ẋ + m² g l² θ − m l c θ̇ + (I + m l²) F] / p      (seed eq. 5)
        θ̈ = [−m l b ẋ + m g l (M + m) θ − (M + m) c θ̇ + m l F] / p         (seed eq. 6)

    Parameters
    ----------
    base_mass : float
        M, mass of the wheels and base (kg), > 0.
    body_mass : float
        m, mass of the body (kg), > 0.
    com_height : float
        l, height of the body's centre of mass above the axle (m), > 0.
    body_inertia : float, optional
        I, the body's moment of inertia about its own centre of mass (kg·m²), > 0. Default m l²/3,
        as in the seed's example (a thin rod of length l, pivoted at one end, has m l²/3 about the
        pivot; the seed uses that value for I, and so do we by default).
    gravity : float, optional
        g (m/s²), > 0, default 9.81.
    base_friction : float, optional
        b, viscous friction on the base (N·s/m), ≥ 0, default 0.
    pivot_friction : float, optional
        c, viscous friction at the pivot (N·m·s/rad), ≥ 0, default 0.

    Examples
    --------
    >>> robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
    >>> round(robot.p, 6)
    0.009375
    >>> robot.linearize().B[:, 0].round(3).tolist()
    [0.0, 1.6, 0.0, 8.0]

    Version history: 0.1 — first version.
    """

    base_mass: float
    body_mass: float
    com_height: float
    body_inertia: float | None = None
    gravity: float = 9.81
    base_friction: float = 0.0
    pivot_friction: float = 0.0

    kernel_kind: ClassVar[int] = 0  # upright.plants.integrate.CARTPOLE
    state_names: ClassVar[tuple[str, ...]] = SEED_STATE_NAMES
    input_names: ClassVar[tuple[str, ...]] = ("F",)
    reference_names: ClassVar[tuple[str, ...]] = SEED_STATE_NAMES
    """What the reference r_k of a run holds: a state to regulate to."""
    accel = staticmethod(cartpole_accel)

    def __post_init__(self) -> None:
        values: dict[str, Any] = {
            "base_mass": positive("base_mass", self.base_mass, "kg"),
            "body_mass": positive("body_mass", self.body_mass, "kg"),
            "com_height": positive("com_height", self.com_height, "m"),
            "gravity": positive("gravity", self.gravity, "m/s^2"),
            "base_friction": nonnegative("base_friction", self.base_friction, "N*s/m"),
            "pivot_friction": nonnegative("pivot_friction", self.pivot_friction, "N·m·s/rad"),
        }
        for name, value in list(values.items()):
            if value > LARGEST:  # its squares and products must stay finite
                raise ParameterError(name, value, f"a real robot's SI value, at most "
                                     f"{LARGEST:g}")
        if self.body_inertia is None:
            values["body_inertia"] = values["body_mass"] * values["com_height"] ** 2 / 3.0
        else:
            values["body_inertia"] = positive("body_inertia", self.body_inertia, "kg·m²")
            if values["body_inertia"] > LARGEST:
                raise ParameterError("body_inertia", values["body_inertia"],
                                     f"a real robot's SI value, at most {LARGEST:g}")
        for name, value in values.items():
            object.__setattr__(self, name, value)

    # -- derived quantities -------------------------------------------------------------------
    @property
    def I(self) -> float:  # noqa: E743 - the seed's symbol for the body inertia
        """I, the body inertia about its centre of mass (kg·m²)."""
        assert self.body_inertia is not None  # set in __post_init__
        return self.body_inertia

    @property
    def total_mass(self) -> float:
        """M + m (kg)."""
        return self.base_mass + self.body_mass

    @property
    def pivot_inertia(self) -> float:
        """I + m l², the body's inertia about the pivot (kg·m²)."""
        return self.I + self.body_mass * self.com_height**2

    @property
    def p(self) -> float:
        """p = I(M + m) + M m l², the seed's common denominator (eq. 4), kg²·m²."""
        M, m, l = self.base_mass, self.body_mass, self.com_height
        return self.I * (M + m) + M * m * l**2

    @property
    def parameters(self) -> dict[str, float]:
        """All parameters by name, SI, the inertia resolved."""
        return {
            "base_mass": self.base_mass,
            "body_mass": self.body_mass,
            "com_height": self.com_height,
            "body_inertia": self.I,
            "gravity": self.gravity,
            "base_friction": self.base_friction,
            "pivot_friction": self.pivot_friction,
        }

    # -- the one dynamics function ------------------------------------------------------------
    @property
    def kernel_params(self) -> FloatArray:
        """The parameters as the vector ``p`` that :func:`cartpole_accel` reads."""
        return np.array([self.base_mass, self.body_mass, self.com_height, self.I, self.gravity,
                         self.base_friction, self.pivot_friction])

    def dynamics(self, x: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> FloatArray:
        """The state derivative ẋ = f(x, u) of the nonlinear model.

        Parameters
        ----------
        x : array_like, shape (..., 4)
            State(s) ``[x, x_dot, theta, theta_dot]``; leading axes are a batch.
        u : array_like, broadcastable to shape (..., 1)
            Drive force F (N) on the base.
        w : array_like, broadcastable to shape (..., 2), optional
            External generalised forces ``(Q_x in N, Q_θ in N·m)``.

        Returns
        -------
        ndarray, shape (..., 4)
            ``[ẋ, ẍ, θ̇, θ̈]``.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != (4,):
            raise ValueError(f"x has shape {x.shape}: expected (..., 4)")
        batch = x.shape[:-1]
        F = np.broadcast_to(np.asarray(u, dtype=np.float64), (*batch, 1))[..., 0]
        W = np.broadcast_to(np.asarray(0.0 if w is None else w, dtype=np.float64), (*batch, 2))
        xdd, thdd = cartpole_accel(self.kernel_params, x[..., 1], x[..., 2], x[..., 3], F,
                                   W[..., 0], W[..., 1])
        return np.stack([x[..., 1], xdd, x[..., 3], thdd], axis=-1)

    def jacobian(self, x: ArrayLike, u: float) -> tuple[FloatArray, FloatArray]:
        """∂f/∂x (4 × 4) and ∂f/∂u (4 × 1) of :meth:`dynamics` at (x, u), in closed form
        (:func:`cartpole_jacobian`). At upright it equals :meth:`linearize`."""
        _, v, theta, omega = (float(value) for value in np.asarray(x, dtype=np.float64))
        A = np.zeros((4, 4))
        B = np.zeros((4, 1))
        cartpole_jacobian(self.kernel_params, v, theta, omega, float(u), A, B)
        return A, B

    def energy(self, x: ArrayLike) -> FloatArray:
        """Total mechanical energy T + V (J) of state(s) ``x``, the pivot's height as V = 0."""
        x = np.asarray(x, dtype=np.float64)
        v, theta, omega = x[..., 1], x[..., 2], x[..., 3]
        m, l = self.body_mass, self.com_height
        kinetic = (0.5 * self.total_mass * v**2 - m * l * np.cos(theta) * v * omega
                   + 0.5 * self.pivot_inertia * omega**2)
        return np.asarray(kinetic + m * self.gravity * l * np.cos(theta))

    def linearize(self) -> LinearModel:
        """The continuous linear model about upright (x = 0, F = 0), closed form (seed eqs 4–6)."""
        M, m, l, g = self.base_mass, self.body_mass, self.com_height, self.gravity
        b, c, p, J = self.base_friction, self.pivot_friction, self.p, self.pivot_inertia
        A = np.array([
            [0.0, 1.0, 0.0, 0.0],
            [0.0, -J * b / p, m**2 * g * l**2 / p, -m * l * c / p],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, -m * l * b / p, m * g * l * (M + m) / p, -(M + m) * c / p],
        ])
        A[A == 0.0] = 0.0  # no "-0.0" where a friction is zero
        B = np.array([[0.0], [J / p], [0.0], [m * l / p]])
        return LinearModel(A=A, B=B, x_eq=np.zeros(4), u_eq=np.zeros(1), dt=None,
                           state_names=SEED_STATE_NAMES, input_names=("F",))
