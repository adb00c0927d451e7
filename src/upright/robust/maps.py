"""Survival maps: how far the design is from falling, as the pushes, initial states and
parameters that it survives.

- :func:`largest_push`: the largest impulse of the config's first push the robot survives,
  by bisection (for the nominal robot, or for each of a study's samples);
- :func:`region_of_attraction`: a grid over (θ₀, θ̇₀) from rest, each cell a full-stack run;
- :func:`parameter_map`: a grid over two config keys (say push size × centre-of-mass height),
  the other parameters nominal, each cell a full-stack run.

Every cell is the study's design driving the true robot through the whole stack; its run's
seed derives from the study's seed and the cell's index, so a map is reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from upright._checks import FloatArray
from upright.errors import ConfigError, ParameterError
from upright.robust.monte_carlo import Study, on_threads, run_document

__all__ = ["Grid", "largest_push", "parameter_map", "push_key", "region_of_attraction"]


def _seed(study: Study, *parts: int) -> int:
    return int(np.random.default_rng([study.settings.seed, *parts]).integers(2**63 - 1))


def push_key(study: Study) -> str:
    """The key of the config's first push's impulse (``disturbance[i].impulse``)."""
    pushes = [i for i, d in enumerate(study.nominal().design.tables.disturbance  # type: ignore[union-attr]  # a study's config has its tables
                                      ) if d.kind == "push"]
    if not pushes:
        raise ConfigError("the largest push: the config has no [[disturbance]] of kind "
                          "\"push\" (its time and height are the push's)")
    return f"disturbance[{pushes[0]}].impulse"


def _survives(study: Study, values: dict[str, float], run_seed: int,
              nominal: Any = None) -> dict[str, Any]:
    row, _ = run_document(study, study.with_values(values), run_seed, dict(values),
                          nominal=nominal)
    return row


def largest_push(study: Study, values: dict[str, float] | None = None, *,
                 run_seed: int | None = None, rel_tol: float = 0.01,
                 high: float = 1.0, nominal: Any = None) -> float:
    """The largest impulse (N·s) of the first push that the robot ``values`` describes (the
    nominal one by default; other keys as in :meth:`Study.with_values`) survives: doubled from
    ``high`` until it falls, then bisected to ``rel_tol``. 0 when even no push falls.
    ``nominal``: the design's blocks to run (a thread's own copy; the study's by default)."""
    key = push_key(study)
    given = dict(values or {})
    seed = _seed(study, 2**31) if run_seed is None else run_seed

    def up(impulse: float) -> bool:
        return bool(_survives(study, {**given, key: impulse}, seed, nominal)["survived"])

    if not up(0.0):
        return 0.0
    low = 0.0
    while up(high):
        low, high = high, 2.0 * high
        if high > 1e6:
            return math.inf
    while high - low > rel_tol * max(low, 1e-12):
        middle = 0.5 * (low + high)
        if up(middle):
            low = middle
        else:
            high = middle
        if low == 0.0 and high < 1e-9:
            break
    return low


@dataclass(frozen=True)
class Grid:
    """A map: the survival (1 up, 0 fell) and peak tilt of each cell, rows along ``y``."""

    x_key: str
    y_key: str
    x: FloatArray
    y: FloatArray
    survived: FloatArray
    peak_tilt_deg: FloatArray

    def as_dict(self) -> dict[str, Any]:
        """Plain lists for JSON."""
        return {"x_key": self.x_key, "y_key": self.y_key, "x": self.x.tolist(),
                "y": self.y.tolist(), "survived": self.survived.tolist(),
                "peak_tilt_deg": self.peak_tilt_deg.tolist(),
                "fraction_survived": float(np.mean(self.survived))}


def largest_pushes(study: Study, drawn: list[dict[str, float]], progress: Any = None,
                   threads: int | None = None) -> list[float]:
    """:func:`largest_push` of each robot ``drawn`` describes, on ``threads`` threads
    (None: the default; the pushes do not depend on them,
    :func:`~upright.robust.monte_carlo.on_threads`); ``progress(1)`` after each."""
    def one(values: dict[str, float], nominal: Any) -> float:
        push = largest_push(study, values, nominal=nominal)
        if progress is not None:
            progress(1)
        return push

    return on_threads(study, drawn, one, threads)


def _grid(study: Study, x_key: str, xs: FloatArray, y_key: str, ys: FloatArray,
          fixed: dict[str, float], tag: int, progress: Any = None,
          threads: int | None = None) -> Grid:
    """The cells' runs, on ``threads`` threads (None: the default; the map does not depend
    on them, :func:`~upright.robust.monte_carlo.on_threads`)."""
    cells = [(j, i) for j in range(ys.size) for i in range(xs.size)]

    def cell(where: tuple[int, int], nominal: Any) -> dict[str, Any]:
        j, i = where
        row = _survives(study, {**fixed, x_key: float(xs[i]), y_key: float(ys[j])},
                        _seed(study, tag, j * xs.size + i), nominal)
        if progress is not None:
            progress(1)
        return row

    rows = on_threads(study, cells, cell, threads)
    up = np.array([float(r["survived"]) for r in rows]).reshape(ys.size, xs.size)
    tilt = np.array([r["peak_tilt_deg"] for r in rows]).reshape(ys.size, xs.size)
    return Grid(x_key, y_key, xs, ys, up, tilt)


MAX_POINTS = 101
"""Points an axis of a map may have (101 × 101: 10,201 runs)."""


def check_points(points: Any) -> int:
    """``points`` as the number of points an axis of a map has, else a ParameterError."""
    if isinstance(points, bool) or not isinstance(points, int | np.integer) or not (
            2 <= points <= MAX_POINTS):
        raise ParameterError("points", points, f"an integer from 2 to {MAX_POINTS} (points "
                             "an axis: a map runs points² robots)")
    return int(points)


def region_of_attraction(study: Study, *, theta_deg: float = 40.0, rate_deg: float = 200.0,
                         points: int = 21, progress: Any = None) -> Grid:
    """Which initial tilts and tilt rates (degrees, from rest elsewhere) the design recovers
    from, without the config's pushes; ``progress(1)`` after each cell."""
    n = study.nominal().design.tables.disturbance  # type: ignore[union-attr]  # a study's config has its tables
    fixed = {f"disturbance[{i}].{field}": 0.0 for i, d in enumerate(n)
             for field in (("impulse",) if d.kind == "push" else
                           ("force",) if d.kind == "force" else ("torque",))}
    fixed.update({"scenario.x0[0]": 0.0, "scenario.x0[1]": 0.0})
    points = check_points(points)
    thetas = np.radians(np.linspace(-theta_deg, theta_deg, points))
    rates = np.radians(np.linspace(-rate_deg, rate_deg, points))
    grid = _grid(study, "scenario.x0[2]", thetas, "scenario.x0[3]", rates, fixed, 2**32,
                 progress)
    return Grid("theta0_deg", "theta_dot0_deg_s", np.degrees(thetas), np.degrees(rates),
                grid.survived, grid.peak_tilt_deg)


def parameter_map(study: Study, x_key: str, x_range: tuple[float, float], y_key: str,
                  y_range: tuple[float, float], *, points: int = 11,
                  progress: Any = None) -> Grid:
    """Survival over a grid of two config keys (their ranges inclusive), the rest nominal;
    ``progress(1)`` after each cell."""
    points = check_points(points)
    xs = np.linspace(*x_range, points)
    ys = np.linspace(*y_range, points)
    return _grid(study, x_key, xs, y_key, ys, {}, 2**33, progress)
