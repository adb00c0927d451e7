"""Controller design on a linear model: LQR (continuous, discrete), pole placement, Bryson's rule.

Sign convention (the seed's and scipy's): u = −K x, so the closed loop is A − B K.
Cost (the seed's): J = ∫₀^∞ (xᵀQx + uᵀRu) dt, minimised by K = R⁻¹BᵀP where P solves the CARE
AᵀP + PA − PBR⁻¹BᵀP + Q = 0, and the minimum is J* = x₀ᵀPx₀ (no factor ½). The discrete design
minimises Σₖ (xₖᵀQxₖ + uₖᵀRuₖ) on the zero-order-hold model, with the same x₀ᵀPx₀ as its minimum.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from upright._checks import FloatArray, positive, readonly
from upright.control.analysis import (
    ComplexArray,
    controllability,
    controllability_matrix,
    format_complex,
    sort_eigenvalues,
)
from upright.errors import DesignError, ParameterError
from upright.interfaces import LinearModel

__all__ = [
    "LqrDesign",
    "PlaceDesign",
    "PoleSensitivity",
    "Weights",
    "bryson",
    "discretize",
    "dlqr",
    "gain_sweep",
    "lqr",
    "place",
    "pole_sensitivity",
    "zero_order_hold",
]


# -- records ----------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class LqrDesign:
    """The result of :func:`lqr` or :func:`dlqr`.

    Attributes
    ----------
    K : ndarray, shape (m, n)
        The gain of u = −K x.
    P : ndarray, shape (n, n)
        The Riccati solution; the optimal cost from x₀ is x₀ᵀPx₀.
    Q, R : ndarray
        The weights used, as full matrices.
    poles : ndarray of complex, shape (n,)
        Eigenvalues of A − BK, sorted by real then imaginary part (z-plane for a discrete design).
    model : LinearModel
        The model designed on (discrete for :func:`dlqr`).
    """

    K: FloatArray
    P: FloatArray
    Q: FloatArray
    R: FloatArray
    poles: ComplexArray
    model: LinearModel

    @property
    def dt(self) -> float | None:
        """The sample period of a discrete design, None for a continuous one."""
        return self.model.dt

    @property
    def continuous_poles(self) -> ComplexArray:
        """The poles as s-plane values: ``poles`` itself, or ln(z)/dt for a discrete design."""
        if self.model.dt is None:
            return self.poles
        return sort_eigenvalues(np.log(self.poles.astype(np.complex128)) / self.model.dt)

    def cost(self, x0: ArrayLike) -> float:
        """The optimal cost x₀ᵀPx₀ from the initial deviation ``x0``."""
        x0 = _state(x0, self.model.n_states, "x0")
        return float(x0 @ self.P @ x0)


@dataclass(frozen=True, eq=False)
class PlaceDesign:
    """The result of :func:`place`: the gain, the requested and the achieved poles."""

    K: FloatArray
    requested: ComplexArray
    poles: ComplexArray
    model: LinearModel

    @property
    def dt(self) -> float | None:
        """The sample period of a discrete design, None for a continuous one."""
        return self.model.dt


@dataclass(frozen=True, eq=False)
class Weights:
    """LQR weights Q (n × n) and R (m × m)."""

    Q: FloatArray
    R: FloatArray


@dataclass(frozen=True, eq=False)
class PoleSensitivity:
    """How the closed-loop poles move with each gain: ``dpoles[j, r, i]`` = ∂λ_j / ∂K[r, i]."""

    poles: ComplexArray
    dpoles: ComplexArray


# -- weights ----------------------------------------------------------------------------------
def weight_Q(Q: ArrayLike, n: int) -> FloatArray:
    """Q as an n × n symmetric positive semidefinite matrix; a length-n vector is its diagonal."""
    array = _real_array("Q", Q)
    if array.shape == (n,):
        array = np.diag(array)
    if array.shape != (n, n):
        raise ParameterError("Q", Q, f"a diagonal of {n} numbers or a {n}x{n} matrix, "
                                     f"got shape {array.shape}")
    scale = max(1.0, float(np.max(np.abs(array))))
    if not np.allclose(array, array.T, rtol=0.0, atol=1e-10 * scale):
        raise ParameterError("Q", Q, "a symmetric matrix")
    smallest = float(np.min(np.linalg.eigvalsh(array)))
    if smallest < -1e-10 * scale:
        raise ParameterError("Q", Q, f"a positive semidefinite matrix (its smallest eigenvalue "
                                     f"is {smallest:.3g})")
    return readonly(0.5 * (array + array.T))


def weight_R(R: ArrayLike, m: int) -> FloatArray:
    """R as an m × m symmetric positive definite matrix; a scalar or a length-m vector is its
    diagonal."""
    array = _real_array("R", R)
    if array.ndim == 0 or array.shape == (m,):
        array = np.diag(np.broadcast_to(array, (m,)))
    if array.shape != (m, m):
        raise ParameterError("R", R, f"a number > 0, a diagonal of {m} or a {m}x{m} matrix, "
                                     f"got shape {array.shape}")
    scale = max(1.0, float(np.max(np.abs(array))))
    if not np.allclose(array, array.T, rtol=0.0, atol=1e-10 * scale):
        raise ParameterError("R", R, "a symmetric matrix")
    if float(np.min(np.linalg.eigvalsh(array))) <= 0.0:
        raise ParameterError("R", R, "a positive definite matrix (R > 0)")
    return readonly(0.5 * (array + array.T))


def bryson(max_state: ArrayLike, max_input: ArrayLike) -> Weights:
    """Bryson's rule: Q_ii = 1/x_i,max², R_jj = 1/u_j,max².

    Each weight makes its largest acceptable deviation cost 1. A state whose deviation does not
    matter may be given as ``inf`` (weight 0).

    Examples
    --------
    >>> w = bryson([0.5, 1.0, 0.1, 1.0], 5.0)
    >>> w.Q.diagonal().round(2).tolist(), w.R.tolist()
    ([4.0, 1.0, 100.0, 1.0], [[0.04]])
    """
    state = np.atleast_1d(_real_array("max_state", max_state, allow_inf=True))
    if state.ndim != 1 or np.any(~(state > 0)):
        raise ParameterError("max_state", max_state, "a list of numbers > 0 (inf: no weight)")
    inputs = np.atleast_1d(_real_array("max_input", max_input))
    if inputs.ndim != 1 or np.any(inputs <= 0):
        raise ParameterError("max_input", max_input, "finite numbers > 0")
    return Weights(Q=readonly(np.diag(1.0 / state**2)), R=readonly(np.diag(1.0 / inputs**2)))


# -- discretisation ---------------------------------------------------------------------------
def discretize(model: LinearModel, dt: float) -> LinearModel:
    """Zero-order-hold discretisation: x_{k+1} = A_d x_k + B_d u_k with u held over each period.

    A_d = e^{A dt}, B_d = ∫₀^dt e^{A s} ds B, computed exactly from one matrix exponential.
    """
    _continuous(model, "discretize")
    dt = positive("dt", dt, "s")
    A_d, B_d = zero_order_hold(model.A, model.B, dt)
    return model.replace(A=A_d, B=B_d, dt=dt)


def zero_order_hold(A: ArrayLike, B: ArrayLike, dt: float) -> tuple[FloatArray, FloatArray]:
    """(e^{A dt}, ∫₀^dt e^{A s} ds B) of a continuous pair, from one matrix exponential: what
    :func:`discretize` makes of a model, for a pair that is not one (a plant with filters)."""
    A, B = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A * dt
    block[:n, n:] = B * dt
    E = scipy.linalg.expm(block)
    return E[:n, :n], E[:n, n:]


# -- LQR --------------------------------------------------------------------------------------
def lqr(model: LinearModel, Q: ArrayLike, R: ArrayLike) -> LqrDesign:
    """Continuous LQR: P from the CARE (scipy), K = R⁻¹BᵀP.

    Parameters
    ----------
    model : LinearModel
        A continuous model (``dt`` None); (A, B) must be stabilisable and (A, Q) detectable.
    Q : array_like, shape (n,) or (n, n)
        State weight, symmetric positive semidefinite; a vector is its diagonal.
    R : array_like, scalar, shape (m,) or (m, m)
        Input weight, symmetric positive definite.

    Examples
    --------
    >>> from upright import Robot
    >>> d = lqr(Robot(base_mass=0.5, body_mass=0.5, com_height=0.15).linearize(), [1, 1, 10, 1], 1)
    >>> d.K.round(2).tolist()
    [[-1.0, -2.0, 24.6, 3.07]]
    """
    _continuous(model, "lqr")
    Qm, Rm = weight_Q(Q, model.n_states), weight_R(R, model.n_inputs)
    _check_stabilizable(model)
    _check_detectable(model, Qm)
    P = _riccati("CARE", lambda: scipy.linalg.solve_continuous_are(model.A, model.B, Qm, Rm))
    K = np.asarray(np.linalg.solve(Rm, model.B.T @ P), dtype=np.float64)
    return _lqr_record(model, K, P, Qm, Rm)


def dlqr(model: LinearModel, Q: ArrayLike, R: ArrayLike, dt: float) -> LqrDesign:
    """Discrete LQR at the loop's period ``dt``: ZOH discretisation, then the DARE.

    K = (R + B_dᵀPB_d)⁻¹ B_dᵀPA_d; the poles are eigenvalues of A_d − B_dK (z-plane).
    """
    _continuous(model, "dlqr")
    Qm, Rm = weight_Q(Q, model.n_states), weight_R(R, model.n_inputs)
    sampled = discretize(model, dt)
    _check_stabilizable(sampled)
    _check_detectable(sampled, Qm)
    Ad, Bd = sampled.A, sampled.B
    P = _riccati("DARE", lambda: scipy.linalg.solve_discrete_are(Ad, Bd, Qm, Rm))
    K = np.asarray(np.linalg.solve(Rm + Bd.T @ P @ Bd, Bd.T @ P @ Ad), dtype=np.float64)
    return _lqr_record(sampled, K, P, Qm, Rm)


def _lqr_record(model: LinearModel, K: FloatArray, P: FloatArray, Q: FloatArray,
                R: FloatArray) -> LqrDesign:
    P = 0.5 * (P + P.T)
    poles = sort_eigenvalues(np.linalg.eigvals(model.A - model.B @ K))
    if not np.all(np.isfinite(K)):  # pragma: no cover - the checks above should prevent it
        raise DesignError(f"the Riccati solution gave a non-finite gain K = {K.tolist()}")
    stable = np.all(np.abs(poles) < 1.0) if model.is_discrete else np.all(poles.real < 0.0)
    if not stable:
        raise DesignError(f"the Riccati solution does not stabilise the model (closed-loop "
                          f"poles {[format_complex(p) for p in poles]}): the problem is too "
                          "ill-conditioned; rescale Q and R or the model's units")
    return LqrDesign(K=readonly(K), P=readonly(P), Q=Q, R=R, poles=poles, model=model)


def _riccati(name: str, solve: Callable[[], Any]) -> FloatArray:
    try:
        P = solve()
    except (np.linalg.LinAlgError, ValueError) as error:
        raise DesignError(f"the {name} has no stabilising solution: {error}") from None
    return np.asarray(P, dtype=np.float64)


# -- pole placement ---------------------------------------------------------------------------
def place(model: LinearModel, poles: ArrayLike) -> PlaceDesign:
    """Pole placement: K such that eig(A − BK) = ``poles``.

    With one input the gain is unique, and found from the determinant lemma:
    det(λI − A + BK) = det(λI − A)(1 + K(λI − A)⁻¹B), so each wanted λ gives one linear equation
    K (λI − A)⁻¹B = −1 (its real and imaginary parts for a complex pair). A pole that is also an
    eigenvalue of A, or more inputs, go to scipy's ``place_poles`` (Kautz–Nichols–Van Dooren).

    The pair (A, B) must be controllable. Complex poles must come in conjugate pairs, and no pole
    may be requested more often than rank(B) (once, for the robot's single input). The achieved
    poles are checked against the requested ones (relative 1e-6), so an ill-conditioned placement
    is an error rather than a silently different controller.
    """
    n, m = model.n_states, model.n_inputs
    try:
        wanted = np.asarray(poles, dtype=np.complex128).ravel()
    except (TypeError, ValueError):
        raise ParameterError("poles", poles, f"{n} numbers (complex allowed)") from None
    if wanted.shape != (n,):
        raise ParameterError("poles", poles, f"{n} poles, got {wanted.size}")
    if not np.all(np.isfinite(wanted)):
        raise ParameterError("poles", poles, "finite values")
    if not _conjugate_closed(wanted):
        raise ParameterError("poles", poles, "complex poles in conjugate pairs")
    rank_B = int(np.linalg.matrix_rank(model.B))
    for value in wanted:
        count = int(np.sum(np.abs(wanted - value) <= 1e-9 * max(1.0, abs(value))))
        if count > rank_B:
            raise ParameterError("poles", poles,
                                 f"no pole repeated more than rank(B) = {rank_B} times "
                                 f"({format_complex(value)} appears {count} times); "
                                 "spread them slightly")
    reach = controllability(model)
    if not reach.controllable:
        raise DesignError(f"model (A, B) is not controllable: controllability matrix rank "
                          f"{reach.rank} of {n}, so place() cannot move every pole")
    K = _single_input_gain(model.A, model.B, wanted) if m == 1 else None
    if K is None:
        import scipy.signal  # imported when first needed: it costs about a second

        result = scipy.signal.place_poles(model.A, model.B, _scipy_pole_order(wanted))
        K = np.asarray(result.gain_matrix, dtype=np.float64).reshape(m, n)
    achieved = sort_eigenvalues(np.linalg.eigvals(model.A - model.B @ K))
    error = _match_error(wanted, achieved)
    if error > 1e-6:
        raise DesignError(f"place() achieved poles {achieved.round(6).tolist()} instead of "
                          f"{wanted.tolist()} (relative error {error:.2g} > 1e-6): the "
                          "placement is ill-conditioned")
    return PlaceDesign(K=readonly(K), requested=sort_eigenvalues(wanted), poles=achieved,
                       model=model)


def pole_sensitivity(model: LinearModel, K: ArrayLike) -> PoleSensitivity:
    """∂λ_j/∂K[r, i] for every closed-loop pole λ_j of A − BK and every gain K[r, i].

    First-order eigenvalue perturbation: with right and left eigenvectors v_j, w_j of A − BK,
    ∂λ_j/∂K[r, i] = −(w_jᴴ B[:, r]) v_j[i] / (w_jᴴ v_j). Every column has several non-zero
    entries: one gain moves all the poles at once, which is the seed's point about why pole
    placement is trial and error. The closed-loop poles must be distinct.
    """
    n, m = model.n_states, model.n_inputs
    Km = _gain(K, m, n)
    values, left, right = scipy.linalg.eig(model.A - model.B @ Km, left=True, right=True)
    order = np.lexsort((values.imag, values.real))
    values, left, right = values[order], left[:, order], right[:, order]
    dpoles = np.empty((n, m, n), dtype=np.complex128)
    for j in range(n):
        w, v = left[:, j], right[:, j]
        denominator = np.vdot(w, v)
        if abs(denominator) < 1e-10 * np.linalg.norm(w) * np.linalg.norm(v):
            raise DesignError(f"the closed-loop pole {format_complex(values[j])} is repeated "
                              "(defective): its sensitivity is unbounded")
        dpoles[j] = -np.outer(np.conj(w) @ model.B, v) / denominator
    return PoleSensitivity(poles=readonly(values.astype(np.complex128)), dpoles=readonly(dpoles))


def gain_sweep(model: LinearModel, K: ArrayLike, index: int, scales: ArrayLike) -> ComplexArray:
    """The closed-loop poles as one gain K[0, index] is scaled by each of ``scales``.

    Returns an array of shape (len(scales), n), each row sorted: how all four poles move when
    one gain changes.
    """
    n, m = model.n_states, model.n_inputs
    Km = _gain(K, m, n)
    if not (isinstance(index, int | np.integer) and 0 <= index < n):
        raise ParameterError("index", index, f"an integer from 0 to {n - 1}")
    rows = []
    for scale in np.asarray(scales, dtype=np.float64).ravel():
        changed = Km.copy()
        changed[0, index] *= scale
        rows.append(sort_eigenvalues(np.linalg.eigvals(model.A - model.B @ changed)))
    return readonly(np.array(rows, dtype=np.complex128))


# -- checks -----------------------------------------------------------------------------------
def _continuous(model: LinearModel, who: str) -> None:
    if not isinstance(model, LinearModel):
        raise ParameterError("model", model, "a LinearModel (e.g. robot.linearize())")
    if model.is_discrete:
        raise ParameterError("model.dt", model.dt, f"a continuous model (dt = None) for {who}()")


def _unstable_eigenvalues(model: LinearModel) -> ComplexArray:
    values = np.linalg.eigvals(model.A).astype(np.complex128)
    tol = 1e-7 * max(1.0, float(np.max(np.abs(values))))
    if model.is_discrete:
        unstable: ComplexArray = values[np.abs(values) >= 1.0 - tol]
    else:
        unstable = values[values.real >= -tol]
    return unstable


def _pbh_rank(block: FloatArray) -> int:
    return int(np.linalg.matrix_rank(block, tol=1e-9 * max(1.0, float(np.abs(block).max()))))


def _check_stabilizable(model: LinearModel) -> None:
    """PBH test on the modes that need moving; a controllable pair passes at once (the rank of
    the controllability matrix is the better-conditioned test when it succeeds)."""
    n = model.n_states
    if controllability(model).controllable:
        return
    for lam in _unstable_eigenvalues(model):
        block = np.hstack([model.A - lam * np.eye(n), model.B.astype(np.complex128)])
        if _pbh_rank(block) < n:
            rank = controllability(model).rank
            raise DesignError(f"model (A, B) is not stabilisable: the mode "
                              f"λ = {format_complex(lam)} cannot "
                              f"be moved by B (controllability matrix rank {rank} of {n})")


def _check_detectable(model: LinearModel, Q: FloatArray) -> None:
    """PBH test on the modes the cost must see; an observable (A, Q) passes at once."""
    n = model.n_states
    if np.linalg.matrix_rank(controllability_matrix(model.A.T, Q)) == n:  # duality
        return
    # each row of Q scaled to its largest entry (a row scaling keeps the rank): weights
    # spanning many decades (1 and 1e13) are each seen, not lost under the largest's
    # tolerance, as a PBH block of the raw Q lost them (the refusal named a mode Q weighs)
    largest = np.max(np.abs(Q), axis=1, keepdims=True)
    scaled = np.divide(Q, largest, out=np.zeros_like(Q, dtype=np.float64), where=largest > 0)
    for lam in _unstable_eigenvalues(model):
        block = np.vstack([model.A - lam * np.eye(n), scaled.astype(np.complex128)])
        if _pbh_rank(block) < n:
            raise DesignError(f"(A, Q) is not detectable: Q = {_show_matrix(Q)} gives no weight "
                              f"to the mode λ = {format_complex(lam)}, so the LQR cannot see "
                              "it; weight the states of that mode in Q")


def _show_matrix(M: FloatArray) -> str:
    if np.count_nonzero(M - np.diag(np.diag(M))) == 0:
        return "diag(" + ", ".join(f"{v:g}" for v in np.diag(M)) + ")"
    return str(M.tolist())


def _gain(K: ArrayLike, m: int, n: int) -> FloatArray:
    Km = _real_array("K", K)
    if Km.shape == (n,) and m == 1:
        Km = Km.reshape(1, n)
    if Km.shape != (m, n):
        raise ParameterError("K", K, f"shape ({m}, {n}), got shape {Km.shape}")
    return Km


def _state(x: ArrayLike, n: int, name: str) -> FloatArray:
    array = _real_array(name, x)
    if array.shape != (n,):
        raise ParameterError(name, x, f"shape ({n},), got shape {array.shape}")
    return array


def _real_array(name: str, value: ArrayLike, *, allow_inf: bool = False) -> FloatArray:
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "real numbers") from None
    bad = np.isnan(array) if allow_inf else ~np.isfinite(array)
    if np.any(bad):
        raise ParameterError(name, value, "finite numbers (no inf or nan)")
    return array


def _single_input_gain(A: FloatArray, B: FloatArray, poles: ComplexArray) -> FloatArray | None:
    """The single-input gain placing ``poles`` (see :func:`place`), or None where a pole is
    (nearly) an eigenvalue of A and the equations do not hold."""
    n = A.shape[0]
    scale = max(1.0, float(np.max(np.abs(np.linalg.eigvals(A)))))
    rows: list[FloatArray] = []
    rhs: list[float] = []
    for value in poles:
        if value.imag < -1e-12 * max(1.0, abs(value)):
            continue  # its conjugate gives the same two equations
        try:
            w = np.linalg.solve(value * np.eye(n) - A, B[:, 0].astype(np.complex128))
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(w)) or np.linalg.norm(w) > 1e8 * scale:
            return None
        rows.append(w.real)
        rhs.append(-1.0)
        if abs(value.imag) > 1e-12 * max(1.0, abs(value)):
            rows.append(w.imag)
            rhs.append(0.0)
    if len(rows) != n:
        return None
    try:
        k = np.linalg.solve(np.array(rows), np.array(rhs))
    except np.linalg.LinAlgError:
        return None
    return k.reshape(1, n)


def _conjugate_closed(values: ComplexArray) -> bool:
    scale = max(1.0, float(np.max(np.abs(values))))
    return bool(_match_error(values, np.conj(values)) <= 1e-9 * scale)


def _scipy_pole_order(values: ComplexArray) -> ComplexArray:
    """scipy wants exactly conjugate pairs; snap near-real poles to real."""
    tol = 1e-12 * max(1.0, float(np.max(np.abs(values))))
    cleaned: ComplexArray = np.where(np.abs(values.imag) <= tol, values.real + 0j, values)
    return cleaned


def _match_error(wanted: ComplexArray, achieved: ComplexArray) -> float:
    """Largest relative distance after matching each wanted value to its nearest unused one."""
    remaining = list(np.asarray(achieved, dtype=np.complex128))
    worst = 0.0
    for value in wanted:
        distances = [abs(value - other) for other in remaining]
        best = int(np.argmin(distances))
        worst = max(worst, distances[best] / max(1.0, abs(value)))
        remaining.pop(best)
    return worst if math.isfinite(worst) else math.inf
