r"""A two-wheeled balancing robot that turns: left and right wheels on a track, pitch and heading.

**States** ``[x, x_dot, theta, theta_dot, psi, psi_dot]``: the distance the axle's midpoint has
travelled along its heading (m) and its speed v, the body's pitch θ as the seed's (θ > 0 leans
towards −x, backwards), the heading ψ (rad, counter-clockwise seen from above) and the yaw rate.
The planar pose (X, Y, ψ) follows from Ẋ = v cos ψ, Ẏ = v sin ψ (:meth:`pose_rate`).

**Inputs** ``[tau_left, tau_right]`` (N·m): each motor's torque between the body and its wheel,
positive driving that wheel forwards; its reaction acts on the body. The left wheel is at +d/2
along the axle (the robot's left), so τ_right > τ_left turns it left (ψ̇ > 0).

**Model** (Kane's method with the rolling constraints; ``tests/test_diffdrive.py`` derives it
again with Lagrange multipliers in sympy and compares at random states). The wheels roll without
slipping, forwards and sideways, so the robot has three degrees of freedom, v, θ̇ and ψ̇ — the
constraints are nonholonomic: a Lagrangian in x as an ordinary coordinate loses the v ψ̇ term
of the yaw equation. With b = d/2, C = I_xx − I_zz + m l², s = sin θ, c = cos θ, the pitch
and forward equations are :class:`~upright.plants.wheeled.WheeledRobot`'s with τ = τ_L + τ_R
and the turn's generalised forces added,

    Q_x = −m l s ψ̇²              (the body's centre of mass swings out of the turn)
    Q_θ = C s c ψ̇²               (and pitches the tilted body further)

and the yaw equation is

    J_ψ(θ) ψ̈ = (b/r)(τ_R − τ_L) + m l s v ψ̇ − 2 C s c θ̇ ψ̇ − b²(f_b + f_c/r²) ψ̇

with the yaw inertia J_ψ(θ) = I_zz + C s² + J_d + m_w b² + (J_w + 2 J_m N²) b²/r²: the body's
(I_zz upright, tending to I_xx + m l² lying down), the wheels' about a diameter (J_d, total), their
mass at ±b, and their spin and the rotors' (at N times the wheel's rate) as the wheels roll
±bψ̇ faster or slower. Rolling friction f_b and gear friction f_c (totals, as the
two-wheeler's) act half at each wheel on its own speed. The terms in s vanish upright; with
τ_L = τ_R and ψ̇ = 0 the model is exactly the two-wheeler's.

Both wheels stay on the ground while the lateral acceleration v ψ̇ is below what the track and
the centre-of-mass height allow, g b / h (:meth:`lateral_limit`, a quasi-static balance of
moments about the outer wheel's contact); beyond it the real robot tips over sideways and the
model no longer holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray, nonnegative, positive
from upright.actuate.kinematics import wheel_speeds
from upright.errors import ParameterError
from upright.interfaces import LinearModel
from upright.plants.wheeled import WheeledRobot, wheeled_accel

__all__ = ["DIFFDRIVE_STATE_NAMES", "DiffDriveRobot", "diffdrive_accel", "turn_forces",
           "wheel_speeds", "yaw_accel"]

DIFFDRIVE_STATE_NAMES = ("x", "x_dot", "theta", "theta_dot", "psi", "psi_dot")


def turn_forces(p: Any, yp: Any, theta: Any, r_: Any) -> tuple[Any, Any]:
    """The turn's generalised forces on x and θ, (−m l sin θ ψ̇², C sin θ cos θ ψ̇²)."""
    s, c = np.sin(theta), np.cos(theta)
    return -p[0] * p[1] * s * r_ * r_, yp[0] * s * c * r_ * r_


def yaw_accel(p: Any, yp: Any, v: Any, theta: Any, omega: Any, r_: Any, tau_l: Any,
              tau_r: Any, Qpsi: Any) -> Any:
    """ψ̈ (the module docstring's yaw equation), plain arithmetic for numpy and numba alike;
    ``p`` the two-wheeler's kernel parameters, ``yp`` = :attr:`DiffDriveRobot.yaw_params`
    [C, J₀, b/r, k_ψ] (J_ψ = J₀ + C sin²θ), ``r_`` = ψ̇."""
    m, l = p[0], p[1]
    C, J0, br, k = yp[0], yp[1], yp[2], yp[3]
    s, c = np.sin(theta), np.cos(theta)
    return ((br * (tau_r - tau_l) + m * l * s * v * r_ - 2.0 * C * s * c * omega * r_
             - k * r_ + Qpsi) / (J0 + C * s * s))


def diffdrive_accel(p: Any, yp: Any, v: Any, theta: Any, omega: Any, r_: Any, tau_l: Any,
                    tau_r: Any, Qx: Any, Qth: Any, Qpsi: Any) -> tuple[Any, Any, Any]:
    """ẍ, θ̈ and ψ̈: the two-wheeler's :func:`~upright.plants.wheeled.wheeled_accel` under
    τ_L + τ_R and the :func:`turn_forces`, and :func:`yaw_accel` (the compiled integrator
    composes the same three functions, :mod:`upright.plants.integrate`)."""
    qx, qt = turn_forces(p, yp, theta, r_)
    xdd, thdd = wheeled_accel(p, v, theta, omega, tau_l + tau_r, Qx + qx, Qth + qt)
    return xdd, thdd, yaw_accel(p, yp, v, theta, omega, r_, tau_l, tau_r, Qpsi)


@dataclass(frozen=True)
class DiffDriveRobot:
    r"""The two-wheeled robot with heading (module docstring: the model and its conventions).

    Parameters
    ----------
    body_mass, com_height, wheel_radius, wheel_mass, rotor_inertia, gear_ratio, gravity,
    rolling_friction, gear_friction, body_inertia, wheel_inertia
        As :class:`~upright.plants.wheeled.WheeledRobot`'s (wheel mass and inertia, rolling
        and gear friction are totals of both wheels; one motor a wheel). ``body_inertia`` is
        I_yy, about the axle's direction through the centre of mass (default m l²/3).
    track_width : float
        d (m), between the wheels' contact points.
    body_roll_inertia, body_yaw_inertia : float, optional
        I_xx (about the forward axis) and I_zz (about the body's up axis) through the centre of
        mass (kg·m²); default those of a thin plate 2l high and d wide, as the pitch
        inertia's default is: m(4l² + d²)/12 and m d²/12.
    wheel_diameter_inertia : float, optional
        J_d, both wheels about a diameter (kg·m²); default m_w r²/4 (thin discs).

    Version history: 0.1 — first version.
    """

    body_mass: float
    com_height: float
    wheel_radius: float
    wheel_mass: float
    track_width: float
    body_inertia: float | None = None
    body_roll_inertia: float | None = None
    body_yaw_inertia: float | None = None
    wheel_inertia: float | None = None
    wheel_diameter_inertia: float | None = None
    rotor_inertia: float = 0.0
    gear_ratio: float = 1.0
    gravity: float = 9.81
    rolling_friction: float = 0.0
    gear_friction: float = 0.0
    planar: WheeledRobot = field(init=False, repr=False, compare=False)

    kernel_kind: ClassVar[int] = 2  # upright._codes.DIFFDRIVE
    state_names: ClassVar[tuple[str, ...]] = DIFFDRIVE_STATE_NAMES
    input_names: ClassVar[tuple[str, ...]] = ("tau_left", "tau_right")
    reference_names: ClassVar[tuple[str, ...]] = ("speed", "yaw_rate")
    """What the reference r_k of a run holds: the commands, m/s and rad/s."""
    accel = staticmethod(diffdrive_accel)

    def __post_init__(self) -> None:
        planar = WheeledRobot(
            body_mass=self.body_mass, com_height=self.com_height,
            wheel_radius=self.wheel_radius, wheel_mass=self.wheel_mass,
            body_inertia=self.body_inertia, wheel_inertia=self.wheel_inertia,
            rotor_inertia=self.rotor_inertia, gear_ratio=self.gear_ratio, motors=2,
            gravity=self.gravity, rolling_friction=self.rolling_friction,
            gear_friction=self.gear_friction)
        set_ = object.__setattr__
        set_(self, "planar", planar)
        for name, value in planar.parameters.items():
            if name != "motors":
                set_(self, name, value)
        m, l = planar.body_mass, planar.com_height
        d = positive("track_width", self.track_width, "m")
        set_(self, "track_width", d)
        defaults = {"body_roll_inertia": m * (4 * l * l + d * d) / 12.0,
                    "body_yaw_inertia": m * d * d / 12.0,
                    "wheel_diameter_inertia": planar.wheel_mass * planar.wheel_radius**2 / 4.0}
        for name, default in defaults.items():
            given = getattr(self, name)
            set_(self, name, default if given is None else positive(name, given, "kg·m²"))
        nonnegative("rotor_inertia", self.rotor_inertia, "kg·m²")
        if not math.isfinite(self.yaw_inertia(math.pi / 2)) or self.yaw_inertia(0.0) <= 0.0:
            raise ParameterError("body_yaw_inertia", self.body_yaw_inertia,
                                 "inertias whose yaw inertia is positive and finite")

    # -- derived quantities -------------------------------------------------------------------
    @property
    def half_track(self) -> float:
        """b = d/2 (m)."""
        return self.track_width / 2.0

    @property
    def C(self) -> float:
        """I_xx − I_zz + m l²: how the tilt couples pitch and yaw (kg·m²)."""
        assert self.body_roll_inertia is not None and self.body_yaw_inertia is not None
        return self.body_roll_inertia - self.body_yaw_inertia + self.body_mass * self.com_height**2

    def yaw_inertia(self, theta: float = 0.0) -> float:
        """J_ψ(θ), the whole robot's inertia about the vertical through the axle's midpoint as
        the wheels roll (kg·m²): J₀ + C sin²θ."""
        return float(self.yaw_params[1] + self.C * math.sin(theta) ** 2)

    @property
    def kernel_params(self) -> FloatArray:
        """The two-wheeler's parameters
        (:attr:`~upright.plants.wheeled.WheeledRobot.kernel_params`)."""
        return self.planar.kernel_params

    @property
    def yaw_params(self) -> FloatArray:
        """[C, J₀, b/r, k_ψ] for :func:`diffdrive_accel`: J₀ = J_ψ(0), k_ψ = b²(f_b + f_c/r²)."""
        assert self.body_yaw_inertia is not None and self.wheel_diameter_inertia is not None
        p, b, r = self.planar, self.half_track, self.wheel_radius
        assert p.wheel_inertia is not None
        spin = p.wheel_inertia + 2.0 * p.rotor_inertia * p.gear_ratio**2
        J0 = (self.body_yaw_inertia + self.wheel_diameter_inertia + p.wheel_mass * b * b
              + spin * b * b / (r * r))
        k = b * b * (p.rolling_friction + p.gear_friction / (r * r))
        return np.array([self.C, J0, b / r, k])

    @property
    def parameters(self) -> dict[str, float]:
        """All parameters by name, SI, the defaults resolved."""
        names = [n for n in self.planar.parameters if n != "motors"]
        names += ["track_width", "body_roll_inertia", "body_yaw_inertia",
                  "wheel_diameter_inertia"]
        return {name: float(getattr(self, name)) for name in names}

    def lateral_limit(self, theta: float = 0.0) -> float:
        """The lateral acceleration (m/s²) at which the inner wheel leaves the ground: g b / h,
        h the whole robot's centre-of-mass height above the floor at tilt θ."""
        m, mw, r = self.body_mass, self.wheel_mass, self.wheel_radius
        h = (m * (r + self.com_height * math.cos(theta)) + mw * r) / (m + mw)
        return self.gravity * self.half_track / h

    def tips_over(self, speed: float, yaw_rate: float) -> bool:
        """Whether a steady turn at ``speed`` (m/s) and ``yaw_rate`` (rad/s) asks for more
        lateral acceleration, |v ψ̇|, than :meth:`lateral_limit` upright."""
        return abs(speed * yaw_rate) > self.lateral_limit()

    # -- the one dynamics function ------------------------------------------------------------
    def dynamics(self, x: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> FloatArray:
        """ẋ = f(x, u) for states of shape (..., 6) and torques (..., 2) [τ_L, τ_R] N·m;
        ``w`` optional external generalised forces (Q_x N, Q_θ N·m, Q_ψ N·m), shape (..., 3)."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != (6,):
            raise ValueError(f"x has shape {x.shape}: expected (..., 6)")
        batch = x.shape[:-1]
        U = np.broadcast_to(np.asarray(u, dtype=np.float64), (*batch, 2))
        W = np.broadcast_to(np.asarray(0.0 if w is None else w, dtype=np.float64), (*batch, 3))
        xdd, thdd, psidd = diffdrive_accel(
            self.planar.kernel_params, self.yaw_params, x[..., 1], x[..., 2], x[..., 3],
            x[..., 5], U[..., 0], U[..., 1], W[..., 0], W[..., 1], W[..., 2])
        return np.stack([x[..., 1], xdd, x[..., 3], thdd, x[..., 5], psidd], axis=-1)

    def pose_rate(self, x: ArrayLike) -> FloatArray:
        """(Ẋ, Ẏ): the axle midpoint's velocity on the floor, v (cos ψ, sin ψ)."""
        x = np.asarray(x, dtype=np.float64)
        return np.stack([x[..., 1] * np.cos(x[..., 4]), x[..., 1] * np.sin(x[..., 4])], axis=-1)

    def mass_matrix(self, theta: float) -> FloatArray:
        """M(θ) of T = ½ uᵀ M u with u = (v, θ̇, ψ̇)."""
        p = self.planar.kernel_params
        m, l, A11, A12c, A22 = p[0], p[1], p[4], p[5], p[6]
        a12 = A12c - m * l * math.cos(theta)
        return np.array([[A11, a12, 0.0], [a12, A22, 0.0], [0.0, 0.0, self.yaw_inertia(theta)]])

    def energy(self, x: ArrayLike) -> float:
        """T + V (J), V = m g l cos θ: constant with no torque, no friction, no disturbance."""
        x = np.asarray(x, dtype=np.float64)
        u = x[[1, 3, 5]]
        return float(0.5 * u @ self.mass_matrix(float(x[2])) @ u
                     + self.body_mass * self.gravity * self.com_height * math.cos(x[2]))

    # -- linearisation ------------------------------------------------------------------------
    def jacobian(self, x: ArrayLike, u: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """∂f/∂x (6 × 6) and ∂f/∂u (6 × 2) at (x, u), in closed form."""
        x = np.asarray(x, dtype=np.float64).reshape(6)
        tl, tr = np.asarray(u, dtype=np.float64).reshape(2)
        p, yp = self.planar.kernel_params, self.yaw_params
        m, l, g, r, A11, A12c, A22, fb, fc = p
        C, J0, br, k = yp
        v, th, om, ps = x[1], x[2], x[3], x[5]
        s, c = math.sin(th), math.cos(th)
        tau = tl + tr
        rel = v / r + om
        r1 = tau / r - fb * v - fc * rel / r - m * l * s * (om * om + ps * ps)
        r2 = tau - fc * rel + m * g * l * s + C * s * c * ps * ps
        a12 = A12c - m * l * c
        D = A11 * A22 - a12 * a12
        xdd, thdd = (A22 * r1 - a12 * r2) / D, (A11 * r2 - a12 * r1) / D
        a12_t, D_t = m * l * s, -2.0 * a12 * m * l * s

        def planar(d1: float, d2: float) -> tuple[float, float]:  # a change of r1 and r2
            return (A22 * d1 - a12 * d2) / D, (A11 * d2 - a12 * d1) / D

        A, B = np.zeros((6, 6)), np.zeros((6, 2))
        A[0, 1] = A[2, 3] = A[4, 5] = 1.0
        A[1, 1], A[3, 1] = planar(-fb - fc / (r * r), -fc / r)
        A[1, 3], A[3, 3] = planar(-fc / r - 2.0 * m * l * s * om, -fc)
        A[1, 5], A[3, 5] = planar(-2.0 * m * l * s * ps, 2.0 * C * s * c * ps)
        r1_t = -m * l * c * (om * om + ps * ps)
        r2_t = m * g * l * c + C * (c * c - s * s) * ps * ps
        A[1, 2] = (A22 * r1_t - a12_t * r2 - a12 * r2_t - xdd * D_t) / D
        A[3, 2] = (A11 * r2_t - a12_t * r1 - a12 * r1_t - thdd * D_t) / D
        B[1, 0], B[3, 0] = planar(1.0 / r, 1.0)
        B[1, 1], B[3, 1] = B[1, 0], B[3, 0]
        J = J0 + C * s * s
        F3 = br * (tr - tl) + m * l * s * v * ps - 2.0 * C * s * c * om * ps - k * ps
        A[5, 1] = m * l * s * ps / J
        A[5, 2] = (m * l * c * v * ps - 2.0 * C * (c * c - s * s) * om * ps
                   - F3 / J * 2.0 * C * s * c) / J
        A[5, 3] = -2.0 * C * s * c * ps / J
        A[5, 5] = (m * l * s * v - 2.0 * C * s * c * om - k) / J
        B[5, 0], B[5, 1] = -br / J, br / J
        return A, B

    def linearize(self, x: ArrayLike | None = None, u: ArrayLike | None = None) -> LinearModel:
        """The linear model at (x, u), upright and at rest by default: (A, B) of
        :meth:`jacobian`. Upright and driving straight, yaw decouples from pitch; in a turn, or
        tilted, it does not."""
        x0 = np.zeros(6) if x is None else np.asarray(x, dtype=np.float64).reshape(6)
        u0 = np.zeros(2) if u is None else np.asarray(u, dtype=np.float64).reshape(2)
        A, B = self.jacobian(x0, u0)
        return LinearModel(A=A, B=B, x_eq=x0, u_eq=u0, state_names=DIFFDRIVE_STATE_NAMES,
                           input_names=self.input_names)
