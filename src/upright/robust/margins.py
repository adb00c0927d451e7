"""Stability margins of a loop broken at the plant input, by its eigenvalues and by its crossings.

A :class:`Loop` is the open loop from the plant's input w to the controller's output u, as a
state-space x⁺ = A x + B w (or ẋ = A x + B w), u = C x, closed by w = f u (f = 1 as built). Its
loop transfer function, in the negative-feedback convention, is L = −C (zI − A)⁻¹ B: the loop
is marginal where 1 + f L = 0 on the unit circle (discrete) or the imaginary axis (continuous).

:func:`margins` reports each margin as the smallest perturbation at the plant input that makes
the closed loop unstable, found where its eigenvalues cross the stability boundary (a scan,
then bisection to ``tol``):

- the gain margins: the real f below and above 1;
- the phase margin: the smallest rotation f = e^{jφ};
- the delay margin: the smallest extra latency τ of the plant's input, the sampled loop
  rebuilt exactly for it (:attr:`Loop.latency`; a continuous loop: the crossings' φ/ω);
- the disk margin (balanced, skew 0, as MATLAB's ``diskmargin``): the largest α such that
  every complex f = (1 + δ/2)/(1 − δ/2) with |δ| < α keeps the loop stable,
  α = 1/max_ω |S − ½| with S = 1/(1 + L).

:func:`crossings` gives the same loop's frequency-domain crossings — the gain crossovers
(|L| = 1, with their phase margin ∠L + 180° and the lag a delay must add) and the phase
crossovers (∠L = 180°, with the gain 1/|L| that puts −1 on the curve) — which python-control's
``stability_margins(..., returnall=True)`` also lists. For an open-loop unstable plant a
crossing is not a margin by itself: the closed loop is stable between the nearest crossing
gains below and above 1, and the phase margin is the smallest |∠L + 180°| over every gain
crossover, whatever its sign (a negative one is a rotation the other way: it is still the
distance to −1, not a sign of instability, which only the eigenvalues tell).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from upright._checks import FloatArray

__all__ = ["Crossings", "Loop", "Margins", "crossings", "margins"]

TOL = 1e-8
"""Bisection's relative tolerance on a margin (the issue asks 1e-6)."""


@dataclass(frozen=True, eq=False)
class Loop:
    """x⁺ = A x + B w (``dt`` the period; None: ẋ = A x + B w), u = C x, closed by w = f u
    (w and u of one input, or several under one factor f: :meth:`L` and the disk margin are
    the single input's).

    ``latency(τ)`` rebuilds the loop with the plant's input arriving τ seconds later (the
    sampled loop's exact discretisation of the delay); None where it is not built."""

    A: FloatArray
    B: FloatArray
    C: FloatArray
    dt: float | None = None
    name: str = "loop"
    latency: Callable[[float], Loop] | None = field(default=None, repr=False)

    def closed(self, f: complex = 1.0) -> Any:
        """The closed loop's state matrix A + f B C (complex for a complex f)."""
        return self.A + f * (self.B @ self.C)

    def growth(self, f: complex = 1.0) -> float:
        """max |z| − 1 (discrete) or max Re s (continuous) of the closed loop under f: negative
        while it is stable."""
        eig = np.linalg.eigvals(self.closed(f))
        if self.dt is None:
            return float(np.max(eig.real))
        return float(np.max(np.abs(eig))) - 1.0

    def stable(self, f: complex = 1.0) -> bool:
        """Whether the loop closed with f is asymptotically stable."""
        return self.growth(f) < 0.0

    def L(self, omega: Any) -> Any:
        """L(jω) or L(e^{jω dt}) at the frequencies ``omega`` (rad/s)."""
        w = np.atleast_1d(np.asarray(omega, dtype=np.float64))
        s = np.exp(1j * w * self.dt) if self.dt is not None else 1j * w
        n = self.A.shape[0]
        M = s[:, None, None] * np.eye(n)[None] - self.A[None]
        X = np.linalg.solve(M, np.broadcast_to(self.B.astype(complex), (w.size, n, 1)))
        return -(self.C @ X)[:, 0, 0]

    def nyquist(self) -> float:
        """The top of the frequency axis: π/dt, or far beyond the fastest mode."""
        if self.dt is not None:
            return math.pi / self.dt
        fastest = max(float(np.max(np.abs(np.linalg.eigvals(self.A)))), 1.0)
        return 1e4 * fastest

    def grid(self, points: int = 3000) -> FloatArray:
        """Frequencies to scan (rad/s): log-spaced to :meth:`nyquist`, the top included."""
        top = self.nyquist()
        return np.unique(np.concatenate([np.geomspace(top * 1e-7, top, points),
                                         np.linspace(top / points, top, points // 4)]))


@dataclass(frozen=True)
class Crossings:
    """The frequency-domain crossings of a loop (rad/s; degrees)."""

    gain_crossover: tuple[float, ...]
    phase_margin: tuple[float, ...]  # ∠L + 180°, wrapped to (−180°, 180°]
    lag_delay: tuple[float, ...]  # s: ((∠L + 180°) mod 360°)/ω, the delay that reaches −1 there
    phase_crossover: tuple[float, ...]
    gain_margin: tuple[float, ...]  # 1/|L| at each phase crossover


@dataclass(frozen=True)
class Margins:
    """A loop's margins at the plant input (None: none within the search, e.g. no upper gain
    limit); all from the eigenvalues except where ``delay_route`` says otherwise."""

    stable: bool
    gain_down: float | None
    gain_up: float | None
    phase: float | None  # degrees
    delay: float | None  # s
    delay_periods: float | None  # delay / dt (None for a continuous loop)
    disk: float | None  # α
    disk_gain: tuple[float, float] | None  # (2 − α)/(2 + α), (2 + α)/(2 − α)
    disk_phase: float | None  # degrees: 2 atan(α/2)
    delay_route: str = "eigenvalues"
    dt: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """Plain numbers for JSON."""
        return {"stable": self.stable, "gain_down": self.gain_down, "gain_up": self.gain_up,
                "phase_deg": self.phase, "delay_s": self.delay,
                "delay_periods": self.delay_periods, "disk_alpha": self.disk,
                "disk_gain": None if self.disk_gain is None else list(self.disk_gain),
                "disk_phase_deg": self.disk_phase, "delay_route": self.delay_route}


def _first_unstable(stable: Callable[[float], bool], points: FloatArray, tol: float,
                    *, log: bool) -> float | None:
    """The first point of ``points`` (from a stable start) where ``stable`` fails, bisected
    back to the boundary to ``tol`` (relative)."""
    inside = float(points[0])
    for p in points[1:]:
        outside = float(p)
        if not stable(outside):
            while abs(outside - inside) > tol * max(abs(inside), abs(outside), 1e-300):
                middle = (math.sqrt(inside * outside) if log and inside > 0 and outside > 0
                          else 0.5 * (inside + outside))
                if stable(middle):
                    inside = middle
                else:
                    outside = middle
            return 0.5 * (inside + outside)
        inside = outside
    return None


def margins(loop: Loop, *, tol: float = TOL, gain_range: float = 1e4,
            max_delay_periods: float = 200.0, disk: bool = True, scan: float = 1.0
            ) -> Margins:
    """The loop's margins (see the module's docstring); an unstable loop has none; ``disk``
    False leaves the disk margin out (a third of the time: a search over designs). ``scan``
    is the density of the scans the boundaries are bisected from, relative to the default
    (241 gains a direction, 3.9% apart; the phase every 0.5°; the delay every period): a
    search over designs scans coarser (:func:`upright.robust.require.meet`: a quarter), and
    a band of instability narrower than a step, which a finer scan finds, is missed."""
    if not loop.stable():
        return Margins(False, None, None, None, None, None, None, None, None, dt=loop.dt)
    gains, phases = max(round(240 * scan), 8) + 1, max(round(360 * scan), 12) + 1
    up = _first_unstable(lambda f: loop.stable(f), np.geomspace(1.0, gain_range, gains), tol,
                         log=True)
    down = _first_unstable(lambda f: loop.stable(f), np.geomspace(1.0, 1.0 / gain_range, gains),
                           tol, log=True)
    phase = _first_unstable(lambda p: loop.stable(np.exp(-1j * math.radians(p))),
                            np.linspace(0.0, 180.0, phases), tol, log=False)
    if loop.dt is not None and loop.latency is not None:
        rebuilt = loop.latency
        dt = loop.dt
        delay = _first_unstable(lambda tau: rebuilt(tau).stable(),
                                np.linspace(0.0, max_delay_periods * dt,
                                            max(int(max_delay_periods * scan), 8) + 1), tol,
                                log=False)
        route = "eigenvalues"
    else:
        lags = [t for t in crossings(loop).lag_delay if math.isfinite(t)]
        delay, route = (min(lags) if lags else None), "crossings"
    # a loop broken at several inputs at once (one factor on all: the battery) has its gain,
    # phase and delay margins from the eigenvalues; its disk margin would be a MIMO one
    alpha = (disk_margin(loop, points=max(round(3000 * scan), 300))
             if disk and loop.B.shape[1] == 1 else None)
    disk_gain = disk_phase = None
    if alpha is not None:
        disk_gain = ((2 - alpha) / (2 + alpha), (2 + alpha) / (2 - alpha) if alpha < 2
                     else math.inf)
        disk_phase = math.degrees(2 * math.atan(alpha / 2))
    periods = None if delay is None or loop.dt is None else delay / loop.dt
    return Margins(True, down, up, phase, delay, periods, alpha, disk_gain, disk_phase,
                   route, loop.dt)


def disk_margin(loop: Loop, points: int = 3000) -> float | None:
    """The balanced disk margin α = 1/max_ω |S − ½| (the peak refined from a grid of about
    ``points`` frequencies, :meth:`Loop.grid`)."""
    def peak(w: float) -> float:
        L = loop.L(w)[0]
        return float(abs((1 - L) / (2 * (1 + L))))

    grid = loop.grid(points)
    values = np.abs((1 - (L := loop.L(grid))) / (2 * (1 + L)))
    i = int(np.argmax(values))
    best = float(values[i])
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    if hi > lo:
        found = minimize_scalar(lambda w: -peak(w), bounds=(lo, hi), method="bounded",
                                options={"xatol": 1e-12 * hi})
        best = max(best, -float(found.fun))
    return None if best == 0.0 else 1.0 / best


def crossings(loop: Loop) -> Crossings:
    """The loop's gain and phase crossovers on (0, nyquist] (refined by Brent's method); a
    real L at the top (discrete: ω = π/dt) counts as a phase crossover when it is negative."""
    grid = loop.grid()
    L = loop.L(grid)

    def magnitude(w: float) -> float:
        return float(np.log(abs(loop.L(w)[0])))

    def imaginary(w: float) -> float:
        return float(loop.L(w)[0].imag)

    gains = []
    logs = np.log(np.abs(L))
    for i in np.nonzero(np.sign(logs[:-1]) != np.sign(logs[1:]))[0]:
        gains.append(brentq(magnitude, grid[i], grid[i + 1], xtol=1e-14, rtol=1e-14))
    phases = []
    im = L.imag
    for i in np.nonzero(np.sign(im[:-1]) != np.sign(im[1:]))[0]:
        w = brentq(imaginary, grid[i], grid[i + 1], xtol=1e-14, rtol=1e-14)
        if loop.L(w)[0].real < 0:
            phases.append(w)
    if loop.dt is not None and L[-1].real < 0 and abs(L[-1].imag) < 1e-9 * abs(L[-1]):
        phases.append(float(grid[-1]))
    pm, lag = [], []
    for w in gains:
        angle = math.degrees(float(np.angle(loop.L(w)[0])))
        wrapped = (angle + 180.0 + 180.0) % 360.0 - 180.0
        pm.append(wrapped if wrapped != -180.0 else 180.0)
        lag.append(math.radians((angle + 180.0) % 360.0) / w)
    gm = [1.0 / abs(loop.L(w)[0]) for w in phases]
    return Crossings(tuple(gains), tuple(pm), tuple(lag), tuple(phases), tuple(gm))
