"""Margins as a design requirement: LQR weights whose loops — the ones the robot runs, estimator,
mapper, believed battery and delay included — meet minimum margins, or which requirement
cannot be met and why.

:class:`Requirement` is classical practice by default: a gain margin of 2 (6 dB) both ways
(the loop stays stable for the duty reaching the plant anywhere from ½ to 2 times what it
commands), 30° of phase and two loop periods of delay. :func:`meet` searches the LQR's weights —
the logarithms of Q's diagonal and R, from the config's — for the largest worst slack over
every loop and requirement (a slack is the log of how far inside its limit a margin is; the
phase's, its excess over the limit in units of the limit) — and so that the design keeps its
pace: its slowest closed-loop pole (the position's return) at least half as fast as the
config's, or the search would buy margins with a robot that drifts. A design that meets the
requirement is kept as it is; else the search aims :data:`ENOUGH` inside every limit and,
that reached, prefers weights near the config's. The search is Nelder–Mead from the config's
weights, then from the weights with the position's and speed's weights scaled down and up
(the usual levers): a few hundred designs, each loop's margins about 10 ms at the search's
scan (:data:`SCAN`; measured: 8.5 s for the hobby robot's R = 0.1, unstable at 200 Hz, to
weights that meet the requirement).

The PID and cascade tables are not searched: their loops are not built yet (a PD on the tilt
plus a PI on the speed, written as the LQR's gains, is :meth:`DriveCascade.from_lqr`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.optimize import minimize

from upright._checks import FloatArray, positive
from upright.config.build import DesignConfig
from upright.errors import ConfigError
from upright.robust.margins import Margins, margins

__all__ = ["ENOUGH", "Requirement", "Tuned", "loops_of", "meet", "slacks"]

ENOUGH = 0.05
"""The worst slack beyond which the search prefers weights near the config's (5% inside)."""
SEARCH = 4.0
"""How far (decades) a weight may move from the config's."""


@dataclass(frozen=True)
class Requirement:
    """Minimum margins: ``gain`` both ways (down ≤ 1/gain, up ≥ gain), ``phase`` (degrees)
    and ``delay`` (loop periods)."""

    gain: float = 2.0
    phase: float = 30.0
    delay: float = 2.0

    def __post_init__(self) -> None:
        if not (isinstance(self.gain, int | float) and self.gain > 1.0
                and math.isfinite(self.gain)):
            raise ConfigError(f"--min-gain {self.gain}: expected a factor > 1 (2 is 6 dB)")
        positive("--min-phase", self.phase, "deg")
        if not self.phase < 90.0:
            raise ConfigError(f"--min-phase {self.phase}: expected degrees below 90")
        positive("--min-delay", self.delay, "periods")


def slacks(m: Margins, requirement: Requirement) -> dict[str, float]:
    """How far inside each limit the margins are (negative: not met; −inf: unstable)."""
    if not m.stable:
        return {"stable": -math.inf}
    down = math.inf if m.gain_down is None else math.log(1.0 / requirement.gain / m.gain_down)
    up = math.inf if m.gain_up is None else math.log(m.gain_up / requirement.gain)
    phase = (math.inf if m.phase is None else (m.phase - requirement.phase) / requirement.phase)
    delay = (math.inf if m.delay_periods is None
             else math.log(m.delay_periods / requirement.delay))
    return {"gain down": down, "gain up": up, "phase": phase, "delay": delay}


def loops_of(config: DesignConfig, estimators: tuple[str | None, ...]) -> list[tuple[str, Any]]:
    """The sampled loops the requirement holds on: each estimator's (None: the true state),
    and for the robot that turns both wheels' at once and each wheel's alone."""
    from upright.robust.loops import sampled_loop
    from upright.robust.turning import TURNING_LOOPS, turning_loop

    if config.turning:
        return [(f"{kind or 'state feedback'}, {broken}", turning_loop(config, kind, broken))
                for kind in estimators for broken in TURNING_LOOPS]
    return [(kind or "state feedback", sampled_loop(config, kind)) for kind in estimators]


@dataclass(frozen=True)
class Tuned:
    """What :func:`meet` found: the weights, each loop's margins and slacks with them, and
    with the config's own, and whether (and else why not) they meet the requirement."""

    Q: FloatArray
    R: FloatArray
    met: bool
    before: dict[str, dict[str, Any]]
    after: dict[str, dict[str, Any]]
    binding: str  # the loop and requirement with the least slack
    evaluations: int
    why: str = ""
    poles: list[complex] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Plain numbers for JSON."""
        return {"met": self.met, "Q": np.diag(self.Q).tolist(), "R": np.diag(self.R).tolist(),
                "binding": self.binding, "why": self.why, "evaluations": self.evaluations,
                "before": self.before, "after": self.after,
                "poles": [[p.real, p.imag] for p in self.poles]}


def _six_digits(M: FloatArray) -> FloatArray:
    """A diagonal weight matrix with each weight to six significant digits (what a config
    shows: the design written is the design judged)."""
    return np.diag([float(f"{v:.6g}") for v in np.diag(M)])


def _worst(found: dict[str, dict[str, Any]]) -> tuple[float, str]:
    worst, where = math.inf, ""
    for name, row in found.items():
        for key, value in row["slack"].items():
            if value < worst:
                worst, where = value, f"{name}: {key}"
    return worst, where


def _slowest(config: DesignConfig) -> float:
    """The slowest closed-loop pole's rate (1/s): how fast the position returns."""
    return float(np.min(np.abs(np.real(config.lqr().poles))))


SCAN, SEARCH_TOL = 0.25, 1e-4
"""The search's margins: scanned at a quarter of the default density and bisected to 1e-4
(the slacks it compares need a percent; measured on the hobby robot at R = 0.1, the search
took 8.5 s where the default's took 19.1 s, to weights as far inside). The design it keeps
is judged at the default's, and said unmet when the finer scan finds what the coarse one
missed."""


def _evaluate(config: DesignConfig, Q: FloatArray, R: FloatArray,
              estimators: tuple[str | None, ...], requirement: Requirement, *,
              disk: bool = False, pace: float = 0.0, coarse: bool = False
              ) -> dict[str, dict[str, Any]]:
    trial = replace(config, Q=Q, R=R)
    out: dict[str, dict[str, Any]] = {}
    if pace > 0.0:  # the design's pace: its slowest pole at least half the config's
        rate = _slowest(trial)
        out["pace"] = {"margins": {"slowest_pole": rate},
                       "slack": {"slowest pole": math.log(rate / pace) if rate > 0
                                 else -math.inf}}
    for name, loop in loops_of(trial, estimators):
        m = (margins(loop, disk=disk, scan=SCAN, tol=SEARCH_TOL) if coarse
             else margins(loop, disk=disk))
        out[name] = {"margins": m.as_dict(), "slack": slacks(m, requirement)}
    return out


def meet(config: DesignConfig, estimators: tuple[str | None, ...] | None = None,
         requirement: Requirement | None = None, *, max_evaluations: int = 400) -> Tuned:
    """LQR weights for ``config`` whose loops through ``estimators`` (default: the true state
    and the config's estimator, when it has sensors) meet ``requirement`` (default classical
    practice), searched from the config's (the module docstring)."""
    from upright.config.tables import ConfigFile

    requirement = requirement or Requirement()
    if estimators is None:
        tables = config.tables or ConfigFile()
        estimators = (None, tables.estimator.kind) if tables.sensors is not None else (None,)
    Q0, R0 = np.diag(config.Q).astype(float), np.diag(config.R).astype(float)
    if np.any(Q0 < 0) or np.any(R0 <= 0) or not np.allclose(config.Q, np.diag(Q0)):
        raise ConfigError("--require: searches a diagonal Q (weights >= 0) and R; the config's "
                          "[lqr] has off-diagonal entries")
    free = Q0 > 0  # a zero weight stays zero: the user left that state out
    start = np.concatenate([np.log10(Q0[free]), np.log10(R0)])
    count = [0]
    cache: dict[tuple[float, ...], tuple[float, dict[str, dict[str, Any]]]] = {}

    def weights(v: FloatArray) -> tuple[FloatArray, FloatArray]:
        q = Q0.copy()
        q[free] = 10.0 ** v[:int(free.sum())]
        return np.diag(q), np.diag(10.0 ** v[int(free.sum()):])

    def score(v: FloatArray) -> float:
        key = tuple(np.round(v, 6))
        if key in cache:
            return cache[key][0]
        if np.max(np.abs(v - start)) > SEARCH:
            return 1e6
        Q, R = weights(v)
        count[0] += 1
        try:
            found = _evaluate(config, Q, R, estimators, requirement, pace=pace, coarse=True)
        except Exception:  # weights the LQR or a filter cannot be built with: not a candidate
            cache[key] = (1e6, {})
            return 1e6
        worst, _ = _worst(found)
        value = (-max(min(worst, ENOUGH), -10.0)
                 + 1e-3 * float(np.sum((v - start) ** 2)))  # near the config's when it is met
        cache[key] = (value, found)
        return value

    pace = 0.5 * _slowest(config)
    before = _evaluate(config, config.Q, config.R, estimators, requirement, disk=True,
                       pace=pace)
    best = start
    if _worst(before)[0] < 0.0:  # not met: search (a design that meets it is kept)
        starts = [start]
        nq = int(free.sum())
        for shift in (-1.0, 1.0):  # the position's and speed's weights down and up a decade
            s = start.copy()
            s[:min(2, nq)] += shift
            starts.append(s)
        for s in starts:
            if count[0] >= max_evaluations:
                break
            result = minimize(score, s, method="Nelder-Mead",
                              options={"maxfev": max(max_evaluations - count[0], 1),
                                       "xatol": 1e-3, "fatol": 1e-5,
                                       "initial_simplex": s + 0.5 * np.vstack(
                                           [np.zeros(len(s)), np.eye(len(s))])})
            if score(result.x) < score(best):
                best = result.x
            if _worst(cache[tuple(np.round(best, 6))][1])[0] >= ENOUGH:
                break
    Q, R = weights(best) if best is not start else (config.Q, config.R)
    after = before
    if best is not start:  # judged as --out writes them: six digits, unless that loses it
        exact = Q, R
        Q, R = _six_digits(Q), _six_digits(R)
        after = _evaluate(config, Q, R, estimators, requirement, disk=True, pace=pace)
        if _worst(after)[0] < 0.0:
            Q, R = exact
            after = _evaluate(config, Q, R, estimators, requirement, disk=True, pace=pace)
    worst, where = _worst(after)
    met = worst >= 0.0
    why = "" if met else _why(where, after, requirement)
    poles = list(replace(config, Q=Q, R=R).lqr().poles)
    return Tuned(Q=np.asarray(Q, float), R=np.asarray(R, float), met=met, before=before,
                 after=after, binding=where, evaluations=count[0], why=why, poles=poles)


def _why(where: str, found: dict[str, dict[str, Any]], requirement: Requirement) -> str:
    loop, key = where.rsplit(": ", 1)
    m = found[loop]["margins"]
    if key == "slowest pole":
        return (f"the weights that meet the margins slow the design below half its pace (the "
                f"slowest pole {m['slowest_pole']:.3g} 1/s): the margins cost the response; a "
                "faster rate, another estimator or a lower requirement")
    if key == "stable":
        return f"{loop}: no weights searched keep the loop stable"
    shown = {"gain down": f"gain down {m['gain_down']:.3g} (≤ {1 / requirement.gain:.3g} asked)",
             "gain up": f"gain up {m['gain_up']:.3g} (≥ {requirement.gain:.3g} asked)",
             "phase": f"phase {m['phase_deg']:.3g}° (≥ {requirement.phase:.3g}° asked)",
             "delay": f"delay {m['delay_periods']:.3g} periods (≥ {requirement.delay:.3g} "
                      "asked)"}[key]
    limits = {"gain down": "the estimator's lag and the plant's instability set how little gain "
                           "still holds it",
              "gain up": "the sampled loop's fastest mode (the speed estimate's differencing "
                         "and filter on the tilt filters, the rate) sets the upper gain",
              "phase": "the estimator's lag eats phase at the crossover",
              "delay": "the loop's crossover is too fast for the estimator's lag and the rate"}
    return (f"{loop}: the best weights found leave {shown}: {limits[key]}; a faster rate, "
            "another estimator or a lower requirement")
