"""Digital controllers: state feedback, PID done right, and the cascade real robots use.

Every controller follows the :class:`~upright.interfaces.Controller` protocol: ``reset()`` and
``step(x_hat, dt, bounds) -> u``. Each is told ``dt``; none reads a clock. They work on a batch:
``x_hat`` of shape (..., n) gives ``u`` of shape (..., 1), and the run state has the batch shape.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from upright._checks import FloatArray, finite_array, nonnegative, positive, readonly
from upright.errors import ParameterError
from upright.interfaces import Bounds

__all__ = ["PID", "CascadePID", "StateFeedback"]

AntiWindup = Literal["clamping", "back-calculation", "none"]
Derivative = Literal["filtered", "measured"]


class StateFeedback:
    """u = u_eq − K (x̂ − x_ref): full-state feedback, as the seed's u = −Kx.

    Parameters
    ----------
    K : array_like, shape (m, n) or (n,)
        The gain (e.g. ``lqr(...).K``).
    x_ref : array_like, shape (n,), optional
        The state to regulate to (default 0).
    u_eq : array_like, shape (m,), optional
        The equilibrium input (default 0).
    dt : float, optional
        The period a discrete design (``dlqr``) was made for; ``step`` refuses any other.

    The command is not clipped here: the actuator limits it, and the result records both.
    """

    def __init__(self, K: ArrayLike, x_ref: ArrayLike | None = None,
                 u_eq: ArrayLike | None = None, *, dt: float | None = None) -> None:
        gain = finite_array("K", K)
        if gain.ndim == 1:
            gain = readonly(gain.reshape(1, -1).copy())
        if gain.ndim != 2:
            raise ParameterError("K", K, f"an (m, n) matrix, got shape {gain.shape}")
        m, n = gain.shape
        self.K: FloatArray = gain
        self.x_ref = finite_array("x_ref", np.zeros(n) if x_ref is None else x_ref, (n,))
        self.u_eq = finite_array("u_eq", np.zeros(m) if u_eq is None else u_eq, (m,))
        self.dt = None if dt is None else positive("dt", dt, "s")
        self._KT = np.ascontiguousarray(self.K.T)
        self._offset = self.u_eq + self.x_ref @ self._KT  # u = offset − x̂ Kᵀ

    @property
    def offset(self) -> FloatArray:
        """u_eq + K x_ref, so that u = offset − K x̂ (what the compiled loops are given)."""
        return self._offset

    @classmethod
    def from_design(cls, design: Any, x_ref: ArrayLike | None = None) -> StateFeedback:
        """The controller of an ``lqr``, ``dlqr`` or ``place`` result (a discrete design
        keeps its period)."""
        return cls(design.K, x_ref, design.model.u_eq, dt=design.model.dt)

    def reset(self) -> None:
        """State feedback has no run state."""

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds) -> FloatArray:
        """u = u_eq − K (x̂ − x_ref)."""
        if self.dt is not None and abs(dt - self.dt) > 1e-12 * self.dt:
            raise ParameterError("dt", dt, f"the period the gain was designed for, {self.dt} s")
        # Σ_n x̂_n K_n summed in order n = 0, 1, …: the compiled loops sum the same way, so that
        # a run is the same to the last bit whichever loop runs it
        KT = self._KT
        acc = x_hat[..., 0:1] * KT[0]
        for n in range(1, KT.shape[0]):
            acc = acc + x_hat[..., n:n + 1] * KT[n]
        u: FloatArray = self._offset - acc
        return u


class PID:
    r"""A discrete PID on one measured state (the tilt by default), as the seed describes it.

    With e = setpoint − y (y = x̂[state_index]) the command is

        u = sat( k_p e + I + D ),   I ≈ k_i ∫ e dt,   D = −k_d ẏ_f

    - **Derivative on measurement** (no kick when the setpoint jumps): D uses −ẏ, not ė.
      ``derivative="filtered"`` differences y through a first-order low-pass,
      D(s) = −k_d s / (1 + s T_f) y, discretised by backward Euler:
      ẏ_f,k = α ẏ_f,k−1 + (1 − α)(y_k − y_k−1)/dt with α = T_f / (T_f + dt). The default
      T_f = T_d / 10 (T_d = k_d / k_p, the usual N = 10). ``derivative="measured"`` takes ẏ from
      x̂[rate_index] instead (the gyro's rate, or an estimator's), unfiltered.
    - **Saturation**: the output is limited to ``output_limits`` and to the actuator's bounds.
    - **Anti-windup** ``"clamping"`` (the seed's): the integrator stops while the output is
      saturated *and* the error pushes further into that saturation (e·(v − u) > 0, with v the
      unsaturated and u the saturated output); it resumes as soon as either stops being true,
      e.g. when e changes sign. ``"back-calculation"``: İ = k_i e + (u − v)/T_t with tracking
      time T_t (default √(T_i T_d), T_i = k_p/k_i; T_i where k_d = 0). ``"none"``: plain.
    - **Bumpless**: I holds the integral *term* (k_i already applied), so :meth:`retune` can
      change gains mid-run while keeping the output continuous, and ``reset(output=u0)`` starts
      from a given output (bumpless transfer from manual).

    Parameters
    ----------
    kp, ki, kd : float
        Gains (≥ 0; the seed's robot needs positive gains: a forward lean needs a forward push).
    setpoint : float
        The reference for y (run state: a cascade changes it every tick).
    state_index, rate_index : int
        Which entries of x̂ are y and ẏ (default tilt 2 and tilt rate 3).
    """

    def __init__(self, kp: float, ki: float = 0.0, kd: float = 0.0, *, setpoint: float = 0.0,
                 state_index: int = 2, rate_index: int = 3, derivative: Derivative = "filtered",
                 derivative_filter: float | None = None,
                 output_limits: tuple[float, float] = (-math.inf, math.inf),
                 anti_windup: AntiWindup = "clamping", tracking_time: float | None = None,
                 integral_limits: tuple[float, float] = (-math.inf, math.inf)) -> None:
        self.kp, self.ki, self.kd = _gains(kp, ki, kd)
        self.setpoint = _finite("setpoint", setpoint)
        self.state_index = _index("state_index", state_index)
        self.rate_index = _index("rate_index", rate_index)
        if derivative not in ("filtered", "measured"):
            raise ParameterError("derivative", derivative, "'filtered' or 'measured'")
        if anti_windup not in ("clamping", "back-calculation", "none"):
            raise ParameterError("anti_windup", anti_windup,
                                 "'clamping', 'back-calculation' or 'none'")
        self.derivative: Derivative = derivative
        self.anti_windup: AntiWindup = anti_windup
        self.derivative_filter = (nonnegative("derivative_filter", derivative_filter, "s")
                                  if derivative_filter is not None else None)
        self.output_limits = _limits("output_limits", output_limits)
        self.integral_limits = _limits("integral_limits", integral_limits)
        self.tracking_time = (positive("tracking_time", tracking_time, "s")
                              if tracking_time is not None else None)
        if anti_windup == "back-calculation" and self.ki > 0 and self.tracking_time is None:
            self.tracking_time = self._default_tracking_time()
        self.reset()

    # -- run state ----------------------------------------------------------------------------
    def reset(self, output: float | None = None) -> None:
        """Clear the integrator and the derivative filter. With ``output``, the first step
        sets the integrator so that the output equals it (a bumpless start)."""
        self.integral: Any = 0.0
        self._y_prev: Any = None
        self._rate: Any = 0.0
        self._error: Any = 0.0
        self._start = None if output is None else _finite("output", output)
        self.last_terms: dict[str, Any] = {}

    def retune(self, kp: float | None = None, ki: float | None = None,
               kd: float | None = None) -> None:
        """Change gains mid-run without a bump: the integrator absorbs the change of the
        proportional and derivative terms at the last measurement."""
        new = _gains(self.kp if kp is None else kp, self.ki if ki is None else ki,
                     self.kd if kd is None else kd)
        before = self.kp * self._error - self.kd * self._rate
        self.kp, self.ki, self.kd = new
        after = self.kp * self._error - self.kd * self._rate
        self.integral = self.integral + (before - after)
        if self.anti_windup == "back-calculation" and self.ki > 0:
            self.tracking_time = self._default_tracking_time()

    # -- the control law ----------------------------------------------------------------------
    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds) -> FloatArray:
        """One tick: the command for x̂_k, shape (..., 1)."""
        y = x_hat[..., self.state_index]
        e = self.setpoint - y
        if self.derivative == "measured":
            rate = x_hat[..., self.rate_index]
        elif self._y_prev is None:
            rate = np.zeros_like(y)
        else:
            T_f = self._filter_time()
            alpha = T_f / (T_f + dt)
            rate = alpha * self._rate + (1.0 - alpha) * (y - self._y_prev) / dt
        P = self.kp * e
        D = -self.kd * rate
        if self._start is not None:
            self.integral = self._start - P - D + np.zeros_like(y)
            self._start = None
        v = P + self.integral + D
        lower = np.maximum(self.output_limits[0], bounds.lower[..., 0])
        upper = np.minimum(self.output_limits[1], bounds.upper[..., 0])
        u = np.clip(v, lower, upper)
        self.last_terms = {"P": P, "I": self.integral, "D": D, "v": v, "u": u}
        self._integrate(e, v, u, dt)
        self._y_prev, self._rate, self._error = y, rate, e
        return np.asarray(u, dtype=np.float64)[..., np.newaxis]

    def _integrate(self, e: Any, v: Any, u: Any, dt: float) -> None:
        if self.ki == 0.0:
            return
        if self.anti_windup == "clamping":
            pushing_further = (u != v) & (e * (v - u) > 0)
            increment = np.where(pushing_further, 0.0, self.ki * e * dt)
        elif self.anti_windup == "back-calculation":
            assert self.tracking_time is not None
            increment = dt * (self.ki * e + (u - v) / self.tracking_time)
        else:
            increment = self.ki * e * dt
        self.integral = np.clip(self.integral + increment, *self.integral_limits)

    def _filter_time(self) -> float:
        if self.derivative_filter is not None:
            return self.derivative_filter
        return (self.kd / self.kp) / 10.0 if self.kp > 0 else 0.0

    def _default_tracking_time(self) -> float:
        Ti = self.kp / self.ki if self.kp > 0 else 1.0 / self.ki
        Td = self.kd / self.kp if self.kp > 0 else 0.0
        return math.sqrt(Ti * Td) if Td > 0 else Ti


class CascadePID:
    """An outer PID on the base sets the tilt the inner PID holds — as real balancing robots do.

    A PID on the tilt alone balances, but nothing brings the base back: it drifts. Here the
    outer loop measures the base (position with ``outer.state_index = 0``, or velocity with 1)
    and commands the lean that drives it back: to move the base towards −x the body must lean
    towards −x (θ > 0), so the tilt reference is θ_ref = −outer(e_base), and positive outer
    gains are stabilising. The outer output is limited to ±``max_tilt`` (rad), with the outer
    PID's own anti-windup; it runs every ``outer_every`` ticks (e.g. 8 at 200 Hz is the 40 ms of
    the Elegoo Tumbller).
    """

    def __init__(self, inner: PID, outer: PID, *, max_tilt: float = 0.2,
                 outer_every: int = 1) -> None:
        if not isinstance(inner, PID) or not isinstance(outer, PID):
            raise ParameterError("inner/outer", (inner, outer), "two PID controllers")
        self.inner, self.outer = inner, outer
        self.max_tilt = positive("max_tilt", max_tilt, "rad")
        if isinstance(outer_every, bool) or not isinstance(outer_every, int) or outer_every < 1:
            raise ParameterError("outer_every", outer_every, "an integer >= 1")
        self.outer_every = outer_every
        self.reset()

    @classmethod
    def from_state_feedback(cls, K: ArrayLike, *, max_tilt: float = 0.2,
                            outer_every: int = 1) -> CascadePID:
        """The cascade that equals u = −Kx while nothing saturates (e.g. an LQR's K).

        Inner PD on the tilt: k_p = k₃, k_d = k₄ (on the measured rate); outer PD on the
        position: k_p = −k₁/k₃, k_d = −k₂/k₃ (on the measured base velocity). Then
        u = k₃(θ_ref − θ) − k₄θ̇ with θ_ref = (−k₁x − k₂ẋ)/k₃ is exactly −Kx.
        """
        k = finite_array("K", K).ravel()
        if k.shape != (4,) or k[2] <= 0 or k[3] < 0 or k[0] > 0 or k[1] > 0:
            raise ParameterError("K", K, "a stabilising gain of the seed's robot: "
                                 "k1, k2 <= 0 < k3, k4 >= 0")
        inner = PID(float(k[2]), 0.0, float(k[3]), derivative="measured")
        outer = PID(float(-k[0] / k[2]), 0.0, float(-k[1] / k[2]), state_index=0, rate_index=1,
                    derivative="measured")
        return cls(inner, outer, max_tilt=max_tilt, outer_every=outer_every)

    def reset(self) -> None:
        """Reset both loops."""
        self.inner.reset()
        self.outer.reset()
        self._tick = 0
        self.tilt_reference: Any = 0.0

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds) -> FloatArray:
        """Outer loop (every ``outer_every`` ticks), then the inner loop."""
        if self._tick % self.outer_every == 0:
            lean = Bounds(lower=np.array([-self.max_tilt]), upper=np.array([self.max_tilt]))
            self.tilt_reference = -self.outer.step(x_hat, dt * self.outer_every, lean)[..., 0]
        self._tick += 1
        self.inner.setpoint = self.tilt_reference
        return self.inner.step(x_hat, dt, bounds)


def _gains(kp: float, ki: float, kd: float) -> tuple[float, float, float]:
    return (nonnegative("kp", kp), nonnegative("ki", ki), nonnegative("kd", kd))


def _finite(field: str, value: Any) -> Any:
    array = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(array)):
        raise ParameterError(field, value, "a finite number")
    return value if array.ndim else float(array)


def _index(field: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ParameterError(field, value, "a state index >= 0")
    return value


def _limits(field: str, value: tuple[float, float]) -> tuple[float, float]:
    try:
        lower, upper = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ParameterError(field, value, "(lower, upper)") from None
    if math.isnan(lower) or math.isnan(upper) or not lower < upper:
        raise ParameterError(field, value, "(lower, upper) with lower < upper")
    return lower, upper
