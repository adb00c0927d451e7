"""Driving while balancing: speed and yaw-rate commands → a reference the robot can follow →
LQR on the 6 states with feed-forward → two motor torques, balance first.

The command r = (v_cmd, ω_cmd) (m/s, rad/s) is what a person or a script gives. It goes
through three stages, each a small piece that can be tested alone:

1. :class:`CommandShaper` limits it to what the robot can do — speed and yaw rate (and the
   outer wheel's speed |v| + b|ω| to the top speed: a turn at speed scales both, keeping the
   arc), their rates of change (the acceleration also to what half the motors' torque can
   give: the other half is kept to balance), and the lateral acceleration |v ω| at which a
   wheel would lift (:meth:`~upright.plants.diffdrive.DiffDriveRobot.lateral_limit`) — and
   integrates it into a reference state r_k = [x, v, θ, 0, ψ, ω] whose lean θ is the one
   the reference acceleration needs: to accelerate forward a balancing robot must first lean
   forward (θ < 0), which it can only do by rolling back a little.
2. :func:`feed_forward` gives that lean and the torques that hold the reference's
   acceleration and yaw acceleration, from the linearisation upright: the reference then
   satisfies the model, and the feedback only corrects errors.
3. :func:`mix` limits the torques to the motors' common limit with balance first: the mean
   torque (balance and speed) is kept whole while it fits and the difference (the turn) gets
   what is left.

:class:`DriveController` puts them together: u = mix(u_ff − K(x̂ − r_k)), K from the LQR on the
coupled 6-state linearisation. The reference is held on a leash: it never runs more than
``leash`` metres or radians ahead of the estimate, so that a robot that cannot keep up (at its
torque limit, or held) is not asked to catch up in a surge afterwards — the reference's own
anti-windup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray, finite_array, positive
from upright.actuate.motors import DCMotor
from upright.control.controllers import PID, CascadePID
from upright.control.design import lqr
from upright.control.retune import GainRamp
from upright.errors import ParameterError
from upright.interfaces import Bounds, LinearModel
from upright.plants.diffdrive import DiffDriveRobot

__all__ = ["RESERVE", "CommandShaper", "DriveCascade", "DriveController", "DriveLimits",
           "feed_forward", "feed_forward_terms", "mix", "wheel_limit"]


RESERVE = 0.35
"""The share of the motors' torque at standstill kept for balance, by the drive limits' top
speed (:meth:`DriveLimits.for_motors`) and by the command shaper's feed-forward
(:meth:`CommandShaper.accel_within`) alike: a robot at its top speed still has this much to
catch a lean."""


@dataclass(frozen=True)
class DriveLimits:
    """What a command is limited to: speed (m/s), acceleration (m/s²), yaw rate (rad/s), yaw
    acceleration (rad/s²) and lateral acceleration (m/s²; default half the robot's
    :meth:`~upright.plants.diffdrive.DiffDriveRobot.lateral_limit`, a margin for the turn's
    transients and the floor's grip)."""

    max_speed: float = 1.0
    max_accel: float = 1.0
    max_yaw_rate: float = 3.0
    max_yaw_accel: float = 10.0
    max_lateral: float | None = None

    @classmethod
    def for_motors(cls, motor: DCMotor, battery_voltage: float, wheel_radius: float, *,
                   motors_per_wheel: int = 1, reserve: float = RESERVE, **limits: float
                   ) -> DriveLimits:
        """Limits whose top speed the motors can hold with a ``reserve`` share of their
        torque at rest left to balance: a DC motor's torque falls with speed (the back-EMF),
        and a robot at its motors' free speed has none left to catch a lean. The other
        limits as given (``max_accel`` ...)."""
        from upright.actuate.motors import motor_torque

        if not 0.0 < reserve < 1.0:
            raise ParameterError("reserve", reserve, "a share of the torque in (0, 1)")
        V = positive("battery_voltage", battery_voltage, "V")
        r = positive("wheel_radius", wheel_radius, "m")
        q = [float(motors_per_wheel), motor.resistance, motor.torque_constant,
             motor.efficiency, motor.friction_torque, motor.current_limit, motor.deadband, V,
             0.0]
        held = reserve * motor_torque(q, 1.0, 0.0)
        free = V / motor.torque_constant  # no current: no torque (and friction takes some)
        low, high = 0.0, free
        for _ in range(60):  # bisect the speed at which full duty gives the reserve
            mid = 0.5 * (low + high)
            low, high = (mid, high) if motor_torque(q, 1.0, mid) > held else (low, mid)
        return cls(**{"max_speed": low * r, **limits})

    def __post_init__(self) -> None:
        for name, unit in (("max_speed", "m/s"), ("max_accel", "m/s^2"),
                           ("max_yaw_rate", "rad/s"), ("max_yaw_accel", "rad/s^2")):
            positive(name, getattr(self, name), unit)
        if self.max_lateral is not None:
            positive("max_lateral", self.max_lateral, "m/s^2")


def feed_forward(model: LinearModel, v: float, w: float, a: float, alpha: float
                 ) -> tuple[float, FloatArray]:
    """The lean θ (rad) and the torques [τ_L, τ_R] (N·m) with which the robot linearised
    upright (``model``, :meth:`~upright.plants.diffdrive.DiffDriveRobot.linearize`) moves at
    speed v and yaw rate w with acceleration a and yaw acceleration alpha: the solution of
    ẋ_ref = A x_ref + B u_ff for x_ref = [·, v, θ, 0, ·, w]."""
    return _feed_forward(feed_forward_terms(model), v, w, a, alpha)


def feed_forward_terms(model: LinearModel) -> tuple[float, ...]:
    """What :func:`feed_forward` needs of the model, once: the speed and pitch rows' 2 × 2
    matrix inverted — a = A₁₁v + A₁₂θ + b₁τ, 0 = A₃₁v + A₃₂θ + b₃τ with τ = τ_L + τ_R — as
    (M⁻¹₀₀, M⁻¹₀₁, M⁻¹₁₀, M⁻¹₁₁), then A₁₁, A₃₁, A₅₅ and B₅₁ (the exported C uses the same)."""
    A, B = model.A, model.B
    Minv = np.linalg.inv(np.array([[A[1, 2], B[1, 0]], [A[3, 2], B[3, 0]]]))
    return (float(Minv[0, 0]), float(Minv[0, 1]), float(Minv[1, 0]), float(Minv[1, 1]),
            float(A[1, 1]), float(A[3, 1]), float(A[5, 5]), float(B[5, 1]))


def _feed_forward(terms: tuple[float, ...], v: float, w: float, a: float, alpha: float
                  ) -> tuple[float, FloatArray]:
    m00, m01, m10, m11, A11, A31, A55, B51 = terms
    rhs0, rhs1 = a - A11 * v, -A31 * v
    theta = m00 * rhs0 + m01 * rhs1
    tau = m10 * rhs0 + m11 * rhs1
    delta = (alpha - A55 * w) / B51  # τ_R − τ_L
    return theta, np.array([(tau - delta) / 2.0, (tau + delta) / 2.0])


def wheel_limit(bounds: Bounds) -> float:
    """The torque (N·m) every wheel can have in either direction within ``bounds``."""
    return float(min(np.min(bounds.upper), -np.max(bounds.lower)))


def mix(u: ArrayLike, bounds: Bounds) -> FloatArray:
    """[τ_L, τ_R] within symmetric bounds, balance first: the mean (τ_L + τ_R)/2 is clipped to
    the limit, then the half-difference to what the mean leaves, so a turn never takes the
    torque that keeps the robot up. Unbounded inputs pass as they are."""
    tl, tr = np.asarray(u, dtype=np.float64).reshape(2)
    limit = wheel_limit(bounds)
    if not math.isfinite(limit):
        return np.array([tl, tr])
    mean = min(max((tl + tr) / 2.0, -limit), limit)
    room = limit - abs(mean)
    half = min(max((tr - tl) / 2.0, -room), room)
    return np.array([mean - half, mean + half])


class CommandShaper:
    """Commands → a reference the robot can follow (module docstring, stage 1)."""

    def __init__(self, robot: DiffDriveRobot, limits: DriveLimits | None = None, *,
                 model: LinearModel | None = None) -> None:
        self.robot = robot
        self.model = robot.linearize() if model is None else model
        self.terms = feed_forward_terms(self.model)
        self.half_track = robot.half_track
        self.per_speed = float(feed_forward(self.model, 1.0, 0.0, 0.0, 0.0)[1].sum())
        """The wheels' summed feed-forward torque per m/s of speed (N·m·s/m)."""
        self.per_accel = float(feed_forward(self.model, 0.0, 0.0, 1.0, 0.0)[1].sum())
        """The wheels' summed feed-forward torque per m/s² of acceleration (N·m·s²/m)."""
        self.limits = limits or DriveLimits()
        self.max_lateral = (self.limits.max_lateral if self.limits.max_lateral is not None
                            else 0.5 * robot.lateral_limit())
        self.reset()

    def reset(self, x0: ArrayLike | None = None) -> None:
        """Start at rest at x0's position and heading (default 0)."""
        x = np.zeros(6) if x0 is None else np.asarray(x0, dtype=np.float64)
        self.x, self.v, self.psi, self.w = float(x[0]), 0.0, float(x[4]), 0.0

    def accel_within(self, torque: float, share: float = 1.0 - RESERVE) -> float:
        """The acceleration (m/s²) whose feed-forward takes at most ``share`` of ``torque``
        (N·m, both motors together) at the reference's speed: the rest, :data:`RESERVE`, is
        left to balance (the feed-forward's torque is linear in the speed and the
        acceleration; designed on the duty it includes the back-EMF at the speed, so the same
        reserve as :meth:`DriveLimits.for_motors` lets the reference reach that top speed)."""
        spare = share * torque - abs(self.per_speed * self.v)
        return max(spare, 0.0) / abs(self.per_accel)

    def step(self, v_cmd: float, w_cmd: float, dt: float, torque: float = math.inf
             ) -> tuple[FloatArray, FloatArray]:
        """Advance the reference by dt towards the command, with ``torque`` (N·m, both wheels)
        the motors can give now; returns r_k (6,) and u_ff (2,). Speeding up is limited by the
        limits' ``max_accel`` and :meth:`accel_within` the torque, slowing down by the limits'
        alone."""
        lim = self.limits
        v_goal = min(max(v_cmd, -lim.max_speed), lim.max_speed)
        w_goal = min(max(w_cmd, -lim.max_yaw_rate), lim.max_yaw_rate)
        rim = abs(v_goal) + self.half_track * abs(w_goal)  # the outer wheel's speed
        if rim > lim.max_speed:  # both give way, the arc (v/ω) kept
            scale = lim.max_speed / rim
            v_goal, w_goal = v_goal * scale, w_goal * scale
        speeding_up = abs(v_goal) > abs(self.v) and v_goal * self.v >= 0.0
        top = (min(lim.max_accel, self.accel_within(torque)) if speeding_up
               else lim.max_accel)
        fastest = max(abs(v_goal), abs(self.v))
        if fastest * abs(w_goal) > self.max_lateral:  # the turn gives way, not the speed
            w_goal = math.copysign(self.max_lateral / fastest, w_goal)
        a = min(max((v_goal - self.v) / dt, -top), top)
        alpha = min(max((w_goal - self.w) / dt, -lim.max_yaw_accel), lim.max_yaw_accel)
        self.x += (self.v + 0.5 * a * dt) * dt
        self.psi += (self.w + 0.5 * alpha * dt) * dt
        self.v += a * dt
        self.w += alpha * dt
        theta, u_ff = _feed_forward(self.terms, self.v, self.w, a, alpha)
        return np.array([self.x, self.v, theta, 0.0, self.psi, self.w]), u_ff

    def leash(self, x_hat: FloatArray, length: float) -> None:
        """Hold the reference's position and heading within ``length`` of the estimate."""
        self.x = min(max(self.x, x_hat[0] - length), x_hat[0] + length)
        ahead = _wrap(self.psi - x_hat[4])
        if abs(ahead) > length:
            self.psi = float(x_hat[4] + math.copysign(length, ahead))


def _wrap(angle: float) -> float:
    """The angle in [−π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class DriveController:
    """Speed and yaw-rate commands for the turning robot (module docstring).

    Parameters
    ----------
    robot : DiffDriveRobot
    Q, R : array_like
        LQR weights on the 6 states [x, v, θ, θ̇, ψ, ψ̇] and the 2 torques.
        The defaults weigh the tilt 10× and the torques 100× (a newton-metre at a 4 cm wheel
        is 25 N): on the hobby robot the fastest closed-loop pole is then −45 1/s, which a
        200 Hz loop samples well (|λ|·dt = 0.23).
    limits : DriveLimits, optional
    leash : float
        How far (m, and rad for the heading) the reference may run ahead of the estimate.
    use_feed_forward : bool
        Whether the reference carries its lean and torques (default); without, the feedback
        alone follows a reference that is upright (to compare).
    model : LinearModel, optional
        The plant to design on and take the feed-forward from (default the robot's
        linearisation): on DC motors, :func:`~upright.actuate.pwm.damped_model`, whose
        back-EMF damping the feed-forward then overcomes at the reference's speed.

    ``step(x_hat, dt, bounds, r)`` takes r = (v_cmd, ω_cmd); without r it holds still.
    """

    def __init__(self, robot: DiffDriveRobot, Q: ArrayLike = (1.0, 1.0, 10.0, 1.0, 1.0, 1.0),
                 R: ArrayLike = (100.0, 100.0), *, limits: DriveLimits | None = None,
                 leash: float = 0.25, use_feed_forward: bool = True,
                 model: LinearModel | None = None) -> None:
        if not isinstance(robot, DiffDriveRobot):
            raise ParameterError("robot", type(robot).__name__, "a DiffDriveRobot")
        self.robot = robot
        self.design = lqr(robot.linearize() if model is None else model, Q, R)
        self.K: FloatArray = self.design.K
        self._rows = [[float(k) for k in row] for row in self.K]
        self._ramp: GainRamp | None = None
        self.shaper = CommandShaper(robot, limits, model=self.design.model)
        self.leash = positive("leash", leash, "m")
        self.use_feed_forward = bool(use_feed_forward)
        self.reset()

    def retune(self, K: ArrayLike, ticks: int) -> None:
        """New gains, reached over the next ``ticks`` ticks
        (:class:`~upright.control.retune.GainRamp`: the command changes by ΔK·e/ticks a tick,
        not by ΔK·e at once). The feed-forward and the command shaper stay as designed: new
        weights, not a new robot."""
        self._ramp = GainRamp(self._rows, finite_array("K", K, self.K.shape), ticks)

    def _retuned(self) -> None:
        """This tick's rows while a retune is under way."""
        assert self._ramp is not None
        gains, done = self._ramp.step()
        self._rows = [[float(k) for k in row] for row in gains]
        if done:
            self.K, self._ramp = gains, None

    def reset(self) -> None:
        """Back to rest; the reference starts where the first estimate is."""
        self.shaper.reset()
        self._started = False
        self.reference = np.zeros(6)

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds,
             r: ArrayLike | None = None) -> FloatArray:
        """u = mix(u_ff − K(x̂ − r_k)) for the command r = (v_cmd, ω_cmd); x̂ of shape (6,) or
        (1, 6) (one robot: the reference is its own), u of the same leading shape."""
        batch = np.ndim(x_hat) == 2
        if np.shape(x_hat)[-1:] != (6,) or (batch and np.shape(x_hat)[0] != 1):
            raise ParameterError("x_hat", np.shape(x_hat), "one robot's 6 states, shape (6,) "
                                 "or (1, 6)")
        x_hat = np.asarray(x_hat, dtype=np.float64).reshape(6)
        if not self._started:
            self.shaper.reset(x_hat)
            self._started = True
        v_cmd, w_cmd = (0.0, 0.0) if r is None else finite_array("r", r, (2,))
        self.shaper.leash(x_hat, self.leash)
        ref, u_ff = self.shaper.step(float(v_cmd), float(w_cmd), dt, 2.0 * wheel_limit(bounds))
        if not self.use_feed_forward:
            ref[2], u_ff = 0.0, np.zeros(2)
        self.reference = ref
        e = x_hat - ref
        e[4] = _wrap(e[4])
        e0, e1, e2, e3, e4, e5 = (float(v) for v in e)
        if self._ramp is not None:
            self._retuned()
        rows = self._rows
        feedback = [k[0] * e0 + k[1] * e1 + k[2] * e2 + k[3] * e3 + k[4] * e4 + k[5] * e5
                    for k in rows]  # summed in this order, as the exported C sums it
        u = mix([u_ff[0] - feedback[0], u_ff[1] - feedback[1]], bounds)
        return u[np.newaxis] if batch else u


class DriveCascade:
    """Hobby firmware's loops on the turning robot: a tilt PD (inner) under a speed PI that
    commands the lean (outer, every ``outer_every`` ticks), beside a steering PI on the yaw
    rate; the balance torque shared by the wheels and the steering torque between them, mixed
    balance first (:func:`mix`). The commands go through the same :class:`CommandShaper`,
    whose lean and torques it adds as the LQR does.

    :meth:`from_lqr` gives the loops the LQR's gains: the speed PI's integral is then the
    position error and the steering PI's the heading error (each held within the LQR's leash),
    so while nothing saturates the cascade is the LQR, up to the integrals' rectangle rule.

    Parameters
    ----------
    balance : CascadePID
        Inner PID on the tilt (state 2, rate 3), outer on the speed (``state_index=1``); its
        output is the two wheels' torque together (N·m).
    steering : PID
        On the yaw rate (``state_index=5``); its output is τ_R − τ_L (N·m).
    robot : DiffDriveRobot
    limits : DriveLimits, optional
    """

    def __init__(self, balance: CascadePID, steering: PID, robot: DiffDriveRobot, *,
                 limits: DriveLimits | None = None, model: LinearModel | None = None) -> None:
        if not isinstance(balance, CascadePID) or not isinstance(steering, PID):
            raise ParameterError("balance/steering", (balance, steering),
                                 "a CascadePID and a PID")
        if balance.outer.state_index != 1 or steering.state_index != 5:
            raise ParameterError("state_index", (balance.outer.state_index,
                                                 steering.state_index),
                                 "the speed (1) for the outer loop, the yaw rate (5) to steer")
        self.balance, self.steering, self.robot = balance, steering, robot
        self.shaper = CommandShaper(robot, limits, model=model)
        self.reset()

    @classmethod
    def from_lqr(cls, controller: DriveController, *, max_tilt: float = 0.35,
                 outer_every: int = 1) -> DriveCascade:
        """The loops with ``controller``'s LQR gains (the class docstring)."""
        K = controller.K
        k = 2.0 * K[0, :4]  # the two wheels' torque together
        inner = PID(float(k[2]), 0.0, float(k[3]), derivative="measured")
        # the integrals held within the LQR's leash: no windup while the robot is held back
        ki_outer, ki_steer = float(-k[0] / k[2]), float(2.0 * K[1, 4])
        leash = controller.leash
        outer = PID(float(-k[1] / k[2]), ki_outer, 0.0, state_index=1, anti_windup="none",
                    integral_limits=(-ki_outer * leash, ki_outer * leash))
        steer = PID(float(2.0 * K[1, 5]), ki_steer, 0.0, state_index=5, anti_windup="none",
                    integral_limits=(-ki_steer * leash, ki_steer * leash))
        return cls(CascadePID(inner, outer, max_tilt=max_tilt, outer_every=outer_every), steer,
                   controller.robot, limits=controller.shaper.limits,
                   model=controller.shaper.model)

    def reset(self) -> None:
        """Both loops and the reference back to rest."""
        self.balance.reset()
        self.steering.reset()
        self.shaper.reset()
        self.reference = np.zeros(6)

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds,
             r: ArrayLike | None = None) -> FloatArray:
        """[τ_L, τ_R] for the command r = (v_cmd, ω_cmd) (none: hold still)."""
        batch = np.ndim(x_hat) == 2
        x = np.asarray(x_hat, dtype=np.float64).reshape(-1)
        if x.shape != (6,):
            raise ParameterError("x_hat", np.shape(x_hat), "one robot's 6 states")
        v_cmd, w_cmd = (0.0, 0.0) if r is None else finite_array("r", r, (2,))
        limit = wheel_limit(bounds)
        ref, u_ff = self.shaper.step(float(v_cmd), float(w_cmd), dt, 2.0 * limit)
        self.reference = ref
        both = Bounds(lower=np.array([-2.0 * limit]), upper=np.array([2.0 * limit]))
        setpoints = np.array([0.0, ref[1], ref[2], 0.0, 0.0, ref[5]])
        tau = float(np.asarray(self.balance.step(x, dt, both, setpoints)).reshape(-1)[0])
        steer = float(np.asarray(self.steering.step(x, dt, Bounds.unbounded(1),
                                                    setpoints)).reshape(-1)[0])
        tau += float(u_ff.sum())
        steer += float(u_ff[1] - u_ff[0])
        u = mix([(tau - steer) / 2.0, (tau + steer) / 2.0], bounds)
        return u[np.newaxis] if batch else u
