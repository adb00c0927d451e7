"""Reading a linear model: eigenvalues and modes, stability, controllability.

The reading follows the seed's Step 3 and Step 6: each eigenvalue λ of A (or of A − BK) is a mode
e^{λt}; its real part says whether it grows or decays and how fast (time constant 1/|Re λ|), its
imaginary part how fast it oscillates, and together they give the damping ratio ζ = −Re λ / |λ|.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from upright._checks import FloatArray, readonly
from upright.errors import ParameterError
from upright.interfaces import LinearModel

__all__ = [
    "Analysis",
    "Controllability",
    "Mode",
    "analyze",
    "controllability",
    "controllability_matrix",
    "modes",
    "observability",
    "observability_matrix",
    "sort_eigenvalues",
]

ComplexArray = NDArray[np.complex128]


@dataclass(frozen=True)
class Mode:
    """One mode e^{λt} of a continuous linear system.

    Attributes
    ----------
    eigenvalue : complex
        λ (1/s).
    kind : {"unstable", "marginal", "stable"}
        Re λ > 0 grows, Re λ = 0 neither grows nor decays (within a tolerance), Re λ < 0 decays.
    time_constant : float
        1/|Re λ| in seconds: the e-fold decay (stable) or growth (unstable) time; ``inf`` when
        Re λ = 0.
    frequency : float
        |Im λ| (rad/s), the damped oscillation frequency; 0 for a real eigenvalue.
    natural_frequency : float
        |λ| (rad/s).
    damping : float or None
        ζ = −Re λ / |λ|; None for λ = 0, where it is undefined.
    """

    eigenvalue: complex
    kind: str
    time_constant: float
    frequency: float
    natural_frequency: float
    damping: float | None

    def describe(self) -> str:
        """One sentence reading the mode, as the seed's Step 6 does."""
        lam = self.eigenvalue
        if self.kind == "marginal":
            if self.natural_frequency == 0.0:
                return "marginal: a free integrator, neither grows nor decays"
            return f"marginal: oscillates at {self.frequency:.3g} rad/s, never decays"
        verb = "grows" if self.kind == "unstable" else "decays"
        text = f"{self.kind}: {verb} ×e every {self.time_constant:.3g} s"
        if lam.imag != 0.0:
            period = 2.0 * math.pi / self.frequency
            text += f", one swing takes {period:.3g} s"
        return text


@dataclass(frozen=True, eq=False)
class Controllability:
    """The controllability matrix [B, AB, ..., A^{n−1}B] and what it says."""

    matrix: FloatArray
    rank: int
    condition_number: float

    @property
    def controllable(self) -> bool:
        """True when the rank is the number of states."""
        return self.rank == int(self.matrix.shape[0])


@dataclass(frozen=True, eq=False)
class Analysis:
    """What :func:`analyze` reads from a continuous linear model."""

    eigenvalues: ComplexArray
    modes: tuple[Mode, ...]
    controllability: Controllability

    @property
    def stable(self) -> bool:
        """Asymptotically stable: every mode decays (a marginal mode is not stable)."""
        return all(mode.kind == "stable" for mode in self.modes)

    @property
    def unstable_modes(self) -> tuple[Mode, ...]:
        """The modes that grow."""
        return tuple(mode for mode in self.modes if mode.kind == "unstable")

    def why(self) -> str:
        """Why the system is or is not stable, in one sentence."""
        if self.stable:
            slowest = max(self.modes, key=lambda mode: mode.time_constant)
            return (f"stable: every eigenvalue has Re < 0; the slowest mode "
                    f"(λ = {format_complex(slowest.eigenvalue)}) decays e-fold in "
                    f"{slowest.time_constant:.3g} s")
        growing = self.unstable_modes
        if growing:
            fastest = min(growing, key=lambda mode: mode.time_constant)
            return (f"unstable: λ = {format_complex(fastest.eigenvalue)} has Re > 0, so that "
                    f"mode grows e-fold every {fastest.time_constant:.3g} s")
        return "not asymptotically stable: some eigenvalues lie on the imaginary axis (Re = 0)"


def sort_eigenvalues(values: ArrayLike) -> ComplexArray:
    """Eigenvalues sorted by real part, then imaginary part (ascending)."""
    values = np.asarray(values, dtype=np.complex128).ravel()
    order = np.lexsort((values.imag, values.real))
    return readonly(values[order])


def _zero_tolerance(values: ComplexArray) -> float:
    """Re λ below this counts as 0: a double eigenvalue at 0 is found only to about √eps."""
    scale = max(1.0, float(np.max(np.abs(values)))) if values.size else 1.0
    return 1e-7 * scale


def modes(eigenvalues: ArrayLike) -> tuple[Mode, ...]:
    """Read each continuous-time eigenvalue as a :class:`Mode` (in the order given)."""
    values = np.asarray(eigenvalues, dtype=np.complex128).ravel()
    tol = _zero_tolerance(values)
    result = []
    for lam in values:
        re, im = float(lam.real), float(lam.imag)
        re_clean = 0.0 if abs(re) <= tol else re
        im_clean = 0.0 if abs(im) <= tol else im
        lam_clean = complex(re_clean, im_clean)
        kind = "unstable" if re_clean > 0 else ("stable" if re_clean < 0 else "marginal")
        size = abs(lam_clean)
        result.append(Mode(
            eigenvalue=lam_clean,
            kind=kind,
            time_constant=math.inf if re_clean == 0.0 else 1.0 / abs(re_clean),
            frequency=abs(im_clean),
            natural_frequency=size,
            damping=None if size == 0.0 else -re_clean / size,
        ))
    return tuple(result)


def controllability_matrix(A: ArrayLike, B: ArrayLike) -> FloatArray:
    """[B, AB, A²B, ..., A^{n−1}B], shape (n, n·m)."""
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    blocks = [B]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return readonly(np.hstack(blocks))


def controllability(model: LinearModel) -> Controllability:
    """Rank and condition number (σ_max/σ_min, 2-norm) of the controllability matrix."""
    C = controllability_matrix(model.A, model.B)
    rank, condition = _rank_and_condition(np.linalg.svd(C, compute_uv=False), C.shape,
                                          model.n_states)
    return Controllability(matrix=C, rank=rank, condition_number=condition)


def _rank_and_condition(sigma: NDArray[np.floating], shape: tuple[int, ...], n: int
                        ) -> tuple[int, float]:
    """A matrix's rank from its singular values (numpy's ``matrix_rank`` tolerance: σ_max ×
    the larger dimension × ε) and its condition number σ_max/σ_n (∞ below full rank n)."""
    tolerance = max(shape) * np.finfo(np.float64).eps * (float(sigma[0]) if sigma.size else 0.0)
    rank = int(np.sum(sigma > tolerance))
    smallest = float(sigma[n - 1]) if sigma.size >= n else 0.0
    return rank, (math.inf if smallest == 0.0 or rank < n else float(sigma[0]) / smallest)


@dataclass(frozen=True, eq=False)
class Observability:
    """The observability matrix [C; CA; ...; CA^{n−1}] of a set of measurements and what it
    says: whether the state can be told from those measurements (and the input) alone."""

    matrix: FloatArray
    rank: int
    condition_number: float
    unobservable: FloatArray
    """Orthonormal directions of the state space the measurements cannot see (n × (n − rank))."""

    @property
    def observable(self) -> bool:
        """True when the rank is the number of states."""
        return self.rank == int(self.matrix.shape[1])


def observability_matrix(A: ArrayLike, C: ArrayLike) -> FloatArray:
    """[C; CA; CA²; ...; CA^{n−1}], shape (n·p, n): the dual of the controllability matrix
    (its transpose is :func:`controllability_matrix` of (Aᵀ, Cᵀ))."""
    A = np.asarray(A, dtype=np.float64)
    C = np.atleast_2d(np.asarray(C, dtype=np.float64))
    if C.shape[1] != A.shape[0]:
        raise ParameterError("C", C.shape, f"{A.shape[0]} columns, one per state")
    return readonly(controllability_matrix(A.T, C.T).T.copy())


def observability(model: LinearModel, C: ArrayLike) -> Observability:
    """Rank, condition number and unobservable directions of the observability matrix of the
    measurements y = C x of ``model``'s state: e.g. the seed's cart-pole seen by a tilt sensor
    alone (C = [0, 0, 1, 0]) cannot tell where the base is, nor how fast it rolls; with the
    base's position as well it is observable.

    Examples
    --------
    >>> from upright import Robot
    >>> model = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15).linearize()
    >>> observability(model, [[0, 0, 1, 0]]).rank
    2
    >>> observability(model, [[1, 0, 0, 0], [0, 0, 1, 0]]).observable
    True
    """
    O = observability_matrix(model.A, C)
    n = O.shape[1]
    _, sigma, Vt = np.linalg.svd(O)
    rank, condition = _rank_and_condition(sigma, O.shape, n)
    return Observability(matrix=O, rank=rank, condition_number=condition,
                         unobservable=readonly(Vt[rank:].T.copy()))


def analyze(model: LinearModel) -> Analysis:
    """Eigenvalues, modes, stability and controllability of a continuous linear model.

    Examples
    --------
    >>> from upright import Robot
    >>> a = analyze(Robot(base_mass=0.5, body_mass=0.5, com_height=0.15).linearize())
    >>> a.stable, a.controllability.rank
    (False, 4)
    >>> [round(float(lam.real), 2) for lam in a.eigenvalues]
    [-8.86, 0.0, 0.0, 8.86]
    """
    if model.is_discrete:
        raise ParameterError("model.dt", model.dt, "a continuous model (dt = None) for analyze()")
    eigenvalues = sort_eigenvalues(np.linalg.eigvals(model.A))
    found = modes(eigenvalues)
    cleaned = readonly(np.array([mode.eigenvalue for mode in found], dtype=np.complex128))
    return Analysis(eigenvalues=cleaned, modes=found, controllability=controllability(model))


def format_complex(value: complex) -> str:
    """λ for a message: ``8.859`` or ``-0.8371 + 0.4975i``."""
    value = complex(value)
    if value.imag == 0.0:
        return f"{value.real:.4g}"
    sign = "+" if value.imag > 0 else "-"
    return f"{value.real:.4g} {sign} {abs(value.imag):.4g}i"
