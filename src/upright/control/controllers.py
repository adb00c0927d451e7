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
from upright._codes import CASCADE_LAW, PID_LAW, STATE_FEEDBACK
from upright.control._pid import PID_PARAMS, PID_STATE, cascade_update, pid_update
from upright.control.retune import GainRamp
from upright.errors import ParameterError
from upright.interfaces import Bounds

__all__ = ["PID", "PID_PARAMS", "PID_STATE", "CascadePID", "StateFeedback", "cascade_update",
           "pid_update"]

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
        self._ramp: GainRamp | None = None

    def retune(self, K: ArrayLike, ticks: int) -> None:
        """New gains while the loop runs, reached over the next ``ticks`` steps
        (:class:`~upright.control.retune.GainRamp`: a bumpless transfer)."""
        self._ramp = GainRamp(self.K, finite_array("K", K, self.K.shape), ticks)

    def _retuned(self) -> None:
        """This step's gains while a retune is under way."""
        assert self._ramp is not None
        gain, done = self._ramp.step()
        self.K = readonly(gain.copy())
        self._KT = np.ascontiguousarray(self.K.T)
        self._offset = self.u_eq + self.x_ref @ self._KT
        if done:
            self._ramp = None

    @property
    def offset(self) -> FloatArray:
        """u_eq + K x_ref, so that u = offset − K x̂ (what the compiled loops are given)."""
        return self._offset

    kind = STATE_FEEDBACK
    """The compiled engines' code for this law (:mod:`upright._codes`)."""

    def params(self) -> FloatArray:
        """The single-input law's parameters as the compiled engines read them:
        [offset, K₁ … K₄, u_eq] (u = offset − Σ K_n x̂_n)."""
        if self.K.shape != (1, 4):
            raise ParameterError("K", self.K.shape, "(1, 4): one input, the four states")
        return np.concatenate([[float(self.offset[0])], self.K[0], [float(self.u_eq[0])]])

    def initial_state(self) -> FloatArray:
        """No run state (one placeholder, as the engines' arrays have a column)."""
        return np.zeros(1)

    @classmethod
    def from_design(cls, design: Any, x_ref: ArrayLike | None = None) -> StateFeedback:
        """The controller of an ``lqr``, ``dlqr`` or ``place`` result (a discrete design
        keeps its period)."""
        return cls(design.K, x_ref, design.model.u_eq, dt=design.model.dt)

    def reset(self) -> None:
        """State feedback has no run state."""

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds,
             r: FloatArray | None = None) -> FloatArray:
        """u = u_eq − K (x̂ − x_ref); ``r``, when given, is x_ref for this tick."""
        if self.dt is not None and abs(dt - self.dt) > 1e-12 * self.dt:
            raise ParameterError("dt", dt, f"the period the gain was designed for, {self.dt} s")
        if self._ramp is not None:  # a retune under way
            self._retuned()
        # Σ_n x̂_n K_n summed in order n = 0, 1, …: the compiled loops sum the same way, so that
        # a run is the same to the last bit whichever loop runs it
        KT = self._KT
        acc = x_hat[..., 0:1] * KT[0]
        for n in range(1, KT.shape[0]):
            acc = acc + x_hat[..., n:n + 1] * KT[n]
        u: FloatArray = (self._offset if r is None else self.offset_at(r)) - acc
        return u

    def offset_at(self, r: ArrayLike) -> FloatArray:
        """u_eq + K r, summed in the order n = 0, 1, … as the compiled loops sum it: the
        offset when the reference state is r (shape (n,) or (..., n))."""
        ref = np.asarray(r, dtype=np.float64)
        if ref.shape[-1:] != (self.K.shape[1],):
            raise ParameterError("r", ref.shape, f"a reference state of shape (..., "
                                 f"{self.K.shape[1]})")
        KT = self._KT
        acc = ref[..., 0:1] * KT[0]
        for n in range(1, KT.shape[0]):
            acc = acc + ref[..., n:n + 1] * KT[n]
        offset: FloatArray = self.u_eq + acc
        return offset


class PID:
    r"""A discrete PID on one measured state (the tilt by default), as the seed describes it.

    With e = r − y (y = x̂[state_index], r the setpoint) the command is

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

    The arithmetic is :func:`pid_update` on floats: :meth:`update` runs it on one scalar (as
    fast as simple-pid), :meth:`step` on each robot of x̂, and the compiled engine compiles it.

    Parameters
    ----------
    kp, ki, kd : float
        Gains (≥ 0; the seed's robot needs positive gains: a forward lean needs a forward push).
    setpoint : float
        The reference for y when the loop gives none (``step``'s ``r``).
    state_index, rate_index : int
        Which entries of x̂ are y and ẏ (default tilt 2 and tilt rate 3).
    """

    kind = PID_LAW
    """The compiled engines' code for this law (:mod:`upright._codes`)."""

    def __init__(self, kp: float, ki: float = 0.0, kd: float = 0.0, *, setpoint: float = 0.0,
                 state_index: int = 2, rate_index: int = 3, derivative: Derivative = "filtered",
                 derivative_filter: float | None = None,
                 output_limits: tuple[float, float] = (-math.inf, math.inf),
                 anti_windup: AntiWindup = "clamping", tracking_time: float | None = None,
                 integral_limits: tuple[float, float] = (-math.inf, math.inf)) -> None:
        self.kp, self.ki, self.kd = _gains(kp, ki, kd)
        self.setpoint = float(_finite("setpoint", setpoint))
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

    def params(self) -> list[float]:
        """p of :func:`pid_update` (:data:`PID_PARAMS` floats)."""
        T_t = self.tracking_time if self.tracking_time is not None else 1.0
        return [self.kp, self.ki, self.kd, self.setpoint, float(self.state_index),
                float(self.rate_index), 1.0 if self.derivative == "measured" else 0.0,
                self.filter_time,
                {"clamping": 0.0, "back-calculation": 1.0, "none": 2.0}[self.anti_windup],
                T_t, *self.output_limits, *self.integral_limits]

    # -- run state ----------------------------------------------------------------------------
    def reset(self, output: float | None = None) -> None:
        """Clear the integrator and the derivative filter. With ``output``, the first step
        sets the integrator so that the output equals it (a bumpless start)."""
        self._start = None if output is None else float(_finite("output", output))
        self._p = self.params()
        self._states: list[list[float]] = []

    def initial_state(self) -> list[float]:
        """s of :func:`pid_update` at the start of a run (:data:`PID_STATE` floats)."""
        s = [0.0] * PID_STATE
        if self._start is not None:
            s[5], s[6] = 1.0, self._start
        return s

    def _state(self, B: int) -> list[list[float]]:
        if len(self._states) != B:
            self._states = [self.initial_state() for _ in range(B)]
        return self._states

    def _of(self, index: int) -> Any:
        """Entry ``index`` of every robot's state: a float for one robot, else an array."""
        states = self._states or [self.initial_state()]
        if len(states) == 1:
            return states[0][index]
        return np.array([s[index] for s in states])

    @property
    def integral(self) -> Any:
        """The integral term I (k_i already applied)."""
        return self._of(0)

    @property
    def _error(self) -> Any:
        return self._of(4)

    @property
    def _rate(self) -> Any:
        return self._of(3)

    @property
    def last_terms(self) -> dict[str, Any]:
        """The last step's P, I, D, unsaturated v and command u (empty before a step)."""
        if not self._states or self._states[0][2] == 0.0:
            return {}
        return {"P": self._of(7), "I": self._of(10), "D": self._of(8), "v": self._of(9),
                "u": self._of(11)}

    def retune(self, kp: float | None = None, ki: float | None = None,
               kd: float | None = None) -> None:
        """Change gains mid-run without a bump: the integrator absorbs the change of the
        proportional and derivative terms at the last measurement."""
        new = _gains(self.kp if kp is None else kp, self.ki if ki is None else ki,
                     self.kd if kd is None else kd)
        for s in self._states:
            before = self.kp * s[4] - self.kd * s[3]
            after = new[0] * s[4] - new[2] * s[3]
            s[0] = s[0] + (before - after)
        self.kp, self.ki, self.kd = new
        if self.anti_windup == "back-calculation" and self.ki > 0:
            self.tracking_time = self._default_tracking_time()
        self._p = self.params()

    # -- the control law ----------------------------------------------------------------------
    def update(self, y: float, dt: float, lower: float = -math.inf, upper: float = math.inf,
               *, rate: float = 0.0, setpoint: float | None = None) -> float:
        """One tick on a scalar measurement y (``rate``: ẏ for the measured derivative): the
        command. The first robot's state, as :meth:`step` with one robot."""
        states = self._states or self._state(1)
        return pid_update(self._p, states[0], y, rate,
                          self.setpoint if setpoint is None else setpoint, dt, lower, upper)

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds,
             r: FloatArray | None = None) -> FloatArray:
        """One tick: the command for x̂_k (shape (..., 4)), shape (..., 1). ``r``, the
        reference state (shape (4,) or (..., 4)), sets the setpoint of y, r[state_index]."""
        X = np.asarray(x_hat, dtype=np.float64)
        rows = X.reshape(-1, X.shape[-1])
        B = rows.shape[0]
        states = self._state(B)
        p, i, j = self._p, self.state_index, self.rate_index
        lower = np.broadcast_to(np.asarray(bounds.lower, dtype=np.float64)[..., 0], (B,))
        upper = np.broadcast_to(np.asarray(bounds.upper, dtype=np.float64)[..., 0], (B,))
        ref = (None if r is None
               else np.broadcast_to(np.asarray(r, dtype=np.float64)[..., i], (B,)))
        u = np.empty(B)
        for b in range(B):
            row = rows[b]
            u[b] = pid_update(p, states[b], float(row[i]), float(row[j]),
                              self.setpoint if ref is None else float(ref[b]), dt,
                              float(lower[b]), float(upper[b]))
        return u.reshape(*X.shape[:-1], 1)

    @property
    def filter_time(self) -> float:
        """The derivative filter's time constant (s): ``derivative_filter``, or
        (kd / kp) / 10 when it is not given (0 without a proportional gain)."""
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
    the Elegoo Tumbller). The tilt reference is the inner PID's reference input r, not an
    attribute written into it (:func:`cascade_update`).
    """

    kind = CASCADE_LAW
    """The compiled engines' code for this law (:mod:`upright._codes`)."""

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
        self._ticks: list[list[float]] = []

    def _own_state(self) -> list[float]:
        """cs of :func:`cascade_update` at the start of a run: [ticks, tilt reference]."""
        return [0.0, 0.0]

    def params(self) -> list[float]:
        """The compiled engines' parameters: the inner PID's, the outer's, the tilt limit and
        the outer loop's period in ticks."""
        return [*self.inner.params(), *self.outer.params(), self.max_tilt,
                float(self.outer_every)]

    def initial_state(self) -> list[float]:
        """The compiled engines' run state at the start: the inner PID's, the outer's, then
        the cascade's own [ticks, tilt reference]."""
        return [*self.inner.initial_state(), *self.outer.initial_state(), *self._own_state()]

    @property
    def tilt_reference(self) -> Any:
        """The tilt the outer loop last commanded (rad)."""
        if len(self._ticks) == 1:
            return self._ticks[0][1]
        return np.array([c[1] for c in self._ticks]) if self._ticks else 0.0

    def step(self, x_hat: FloatArray, dt: float, bounds: Bounds,
             r: FloatArray | None = None) -> FloatArray:
        """Outer loop (every ``outer_every`` ticks), then the inner loop, for each robot.

        ``r``, the reference state (shape (4,) or (..., 4)), is the outer loop's setpoint
        (r[outer.state_index], the base position by default) and a lean added to the tilt it
        commands (r[inner.state_index]); without it the two PIDs' own setpoints. With
        r = (x_r, 0, θ_r, 0) the cascade of :meth:`from_state_feedback` is u = −K(x − r)."""
        X = np.asarray(x_hat, dtype=np.float64)
        rows = X.reshape(-1, X.shape[-1])
        B = rows.shape[0]
        inner_states, outer_states = self.inner._state(B), self.outer._state(B)
        if len(self._ticks) != B:
            self._ticks = [self._own_state() for _ in range(B)]
        lower = np.broadcast_to(np.asarray(bounds.lower, dtype=np.float64)[..., 0], (B,))
        upper = np.broadcast_to(np.asarray(bounds.upper, dtype=np.float64)[..., 0], (B,))
        i, o = self.inner.state_index, self.outer.state_index
        if r is None:
            r_outer = np.full(B, self.outer.setpoint)
            r_inner = np.full(B, self.inner.setpoint)
        else:
            ref = np.broadcast_to(np.asarray(r, dtype=np.float64), (B, X.shape[-1]))
            r_outer, r_inner = ref[:, o], ref[:, i]
        u = np.empty(B)
        for b in range(B):
            u[b] = cascade_update(self.inner._p, inner_states[b], self.outer._p,
                                  outer_states[b], self._ticks[b], rows[b],
                                  float(r_outer[b]), float(r_inner[b]), dt,
                                  float(lower[b]), float(upper[b]), self.max_tilt,
                                  self.outer_every)
        return u.reshape(*X.shape[:-1], 1)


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
