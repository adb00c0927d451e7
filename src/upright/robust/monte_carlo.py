"""Monte Carlo over a config's uncertain parameters: the design as written, run against robots
drawn from the ``[robust]`` table's distributions.

Each sample is the nominal design — its LQR gains, its PWM mapper's motor numbers, its
estimator and its model — driving a true robot whose parameters (robot, motors, battery,
sensors, delay, initial state, pushes: any numeric key of the config) are drawn for that
sample, through the full stack: sensors with their noise, bias and scale, the estimator, the
controller, saturation, the motors, the nonlinear plant. A sample's random numbers come from
``numpy.random.default_rng([seed, index])`` alone — its parameters, then its run's seed — so a
sample is the same whichever process, worker or chunk runs it.

:func:`summarize` gives the survival probability with its 95% Wilson interval, the
distributions of peak tilt, drift and effort, the parameters that matter most (Spearman's rank
correlation with survival and with the peak tilt) and the worst samples.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import re
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from upright.config.build import DesignConfig, parse_config, plant_config
from upright.config.controllers import KINDS as CONTROLLER_KINDS
from upright.config.tables import DistributionTable, RobustTable
from upright.errors import ConfigError, ParameterError, UprightError
from upright.robust.summary import ran, summarize, wilson
from upright.sim.results import SimResult

__all__ = ["COLUMNS", "MAX_DEFAULT_THREADS", "Parameter", "Study", "default_threads",
           "on_threads", "ran", "run_document", "run_sample", "sample_rows", "summarize",
           "wilson"]  # ran, summarize and wilson: upright.robust.summary's, kept here

COLUMNS = ("index", "survived", "status", "peak_tilt_deg", "drift_m", "effort_rms",
           "effort_peak", "fall_time", "run_seed")
"""A sample's columns besides its parameters (named by their keys as written)."""

_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


@dataclass(frozen=True)
class Parameter:
    """One uncertain parameter: the key as written, its place in the config, its nominal
    value and its distribution."""

    key: str
    path: tuple[str | int, ...]
    nominal: float
    table: DistributionTable
    integer: bool = False

    def draw(self, rng: np.random.Generator) -> float:
        """One value (a fresh draw from ``rng``)."""
        t = self.table
        if t.dist == "normal":
            mean = self.nominal if t.mean is None else t.mean
            sigma = t.sigma if t.sigma is not None else abs(mean) * float(t.rel_sigma or 0.0)
            value = float(rng.normal(mean, sigma))
        elif t.dist == "uniform":
            if t.low is not None and t.high is not None:
                low, high = t.low, t.high
            else:
                half = (t.range if t.range is not None
                        else abs(self.nominal) * float(t.rel_range or 0.0))
                low, high = self.nominal - half, self.nominal + half
            value = float(rng.uniform(low, high))
        else:
            values = t.values or []
            value = float(values[int(rng.integers(len(values)))])
        return float(round(value)) if self.integer else value


def _check_distribution(key: str, t: DistributionTable, nominal: float | None) -> None:
    where = f"robust.{key}"
    if t.dist == "normal":
        if (t.sigma is None) == (t.rel_sigma is None):
            raise ConfigError(f"{where}: a normal distribution takes sigma or rel_sigma (one)")
        spread = t.sigma if t.sigma is not None else t.rel_sigma
        if spread is None or spread < 0:
            raise ConfigError(f"{where}: sigma = {spread}: expected a number >= 0")
        if t.mean is None and nominal is None:
            raise ConfigError(f"{where}: the config has no value for it: give mean")
    elif t.dist == "uniform":
        given = [t.low is not None and t.high is not None, t.rel_range is not None,
                 t.range is not None]
        if sum(given) != 1:
            raise ConfigError(f"{where}: a uniform distribution takes low and high, rel_range "
                              "or range (one of them)")
        if given[0] and not (t.low is not None and t.high is not None and t.low <= t.high):
            raise ConfigError(f"{where}: low = {t.low}, high = {t.high}: expected low <= high")
        for name in ("rel_range", "range"):
            if getattr(t, name) is not None and getattr(t, name) < 0:
                raise ConfigError(f"{where}.{name} = {getattr(t, name)}: expected a number >= 0")
        if not given[0] and nominal is None:
            raise ConfigError(f"{where}: the config has no value for it: give low and high")
    elif not t.values:
        raise ConfigError(f"{where}: a choice takes values = [...], at least one")


def _split(key: str) -> tuple[str | int, ...]:
    """``disturbance[0].impulse`` → ("disturbance", 0, "impulse")."""
    parts: list[str | int] = []
    for piece in key.split("."):
        match = _PART.match(piece)
        if not match:
            raise ConfigError(f"robust.{key}: not a config key (table.key, list[i])")
        parts.append(match.group(1))
        parts += [int(i) for i in re.findall(r"\[(\d+)\]", match.group(2))]
    return tuple(parts)


def _leaves(node: Any, prefix: tuple[str | int, ...] = ()) -> list[tuple[tuple[str | int, ...],
                                                                          Any]]:
    if isinstance(node, dict):
        return [leaf for key, value in node.items() for leaf in _leaves(value, (*prefix, key))]
    if isinstance(node, list):
        return [leaf for i, value in enumerate(node) for leaf in _leaves(value, (*prefix, i))]
    return [(prefix, node)]


def _get(node: Any, path: tuple[str | int, ...]) -> Any:
    for part in path:
        node = node[part]
    return node


def _set(node: Any, path: tuple[str | int, ...], value: Any, defaults: Any = None) -> None:
    """node[path] = value, copying each table and list on the way (copy on write: the
    document ``node`` was shallow-copied from is left as it was); one the document does not
    have is first copied from ``defaults`` (the parsed tables: what the config gets when it
    does not write them)."""
    for depth, part in enumerate(path[:-1]):
        child = node[part] if not (isinstance(part, str) and part not in node) else None
        if child is None and defaults is not None:
            try:
                child = _get(defaults, path[:depth + 1])
            except (KeyError, IndexError, TypeError):
                child = None
        child = (dict(child) if isinstance(child, dict) else list(child)
                 if isinstance(child, list) else {})
        node[part] = child
        node = child
    node[path[-1]] = value


def _resolve(key: str, data: dict[str, Any], tables: dict[str, Any]) -> tuple[str | int, ...]:
    """Where ``key`` lives: a full path as written, or a bare name (``com_height``,
    ``x0[2]``) found once among the written tables (their defaults included)."""
    path = _split(key)
    written = {k: v for k, v in tables.items() if k in data and k != "robust"}
    inactive = "robot" if "wheeled_robot" in data else "wheeled_robot"
    full = {k: v for k, v in tables.items() if v is not None and k not in ("robust", inactive)}
    if isinstance(path[0], str) and path[0] in full:  # a table's key (its default, if unwritten)
        try:
            _get(full, path)
            return path
        except (KeyError, IndexError, TypeError):
            raise ConfigError(f"robust.{key}: [{path[0]}] has no such key") from None
    found = [p for p, _ in _leaves(written) if p[-len(path):] == path and len(p) > len(path)]
    if len(found) == 1:
        return found[0]
    if not found:
        among = (f"the tables the file writes ({', '.join(sorted(written))})" if written
                 else "the file's tables (it writes none: give the key in full, such as "
                 "robot.com_height)")
        raise ConfigError(f"robust.{key}: no such key in {among}; expected a key such as "
                          "com_height, battery.voltage, disturbance[0].impulse or x0[2]")
    shown = ", ".join(".".join(str(p) for p in f) for f in found[:4])
    raise ConfigError(f"robust.{key}: several keys have that name ({shown}); write it in full")


MAX_SAMPLES = 100_000_000
"""The most samples a study takes: a hundred million, about 15 days of this 2-core machine and
2.4 GB of Parquet; a study of 1e12 spent 4 GB planning before it ran one."""
MAX_WORKERS = 1024
"""The most workers a local cluster starts."""

DESIGN_TABLES = (*(kind.table for kind in CONTROLLER_KINDS.values() if kind.table),
                 "estimator", "safety", "runtime", "drive", "command", "waypoint")
"""The tables of the design (and of the runtime): every sample runs the nominal design, so a
distribution on their keys would change nothing; they are refused."""
SCENARIO_KEYS = ("x0", "duration", "substeps", "delay_ticks")
"""The [scenario] keys a sample's run takes from its own document ([robust]'s duration wins
over duration; the rate is the design's, the seed is [robust]'s, the floor is the design's)."""
UNUSED = {("motor", "rated_voltage"): "the motor's rated voltage only labels it: the "
          "simulator runs its resistance, torque constant, efficiency and friction"}


def _reaches_the_robot(key: str, path: tuple[str | int, ...]) -> None:
    """Refuse a [robust] key the sampled robot's run would not see, naming it."""
    table = path[0]
    why = None
    if table in DESIGN_TABLES:
        why = (f"[{table}] is the design's: every sample runs the nominal design on a drawn "
               "robot; vary the robot ([wheeled_robot], [motor], [battery], [sensors], "
               "[[disturbance]], [scenario] x0)")
    elif table == "scenario" and path[1] not in SCENARIO_KEYS:
        why = (f"scenario.{path[1]} is the design's or [robust]'s (the varied scenario keys: "
               f"{', '.join(SCENARIO_KEYS)})")
    elif table == "hardware" and path[1] not in ("battery_voltage",):
        why = ("[hardware] wires the robot; of it the simulated run sees only battery_voltage, "
               "the voltage a fixed monitor believes")
    elif (table, path[-1]) in UNUSED:
        why = UNUSED[(table, path[-1])]  # type: ignore[index]  # a (str, str) key
    if why is not None:
        raise ConfigError(f"robust.{key}: not varied: {why}")


@dataclass(frozen=True, eq=False)
class Study:
    """A Monte Carlo study: the nominal config's document, its ``[robust]`` settings and the
    uncertain parameters."""

    data: dict[str, Any]
    source: str
    settings: RobustTable
    parameters: tuple[Parameter, ...]

    @classmethod
    def from_file(cls, path: str | Path, **overrides: Any) -> Study:
        """The study a TOML config describes (``overrides``: settings such as samples)."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such file") from None
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
            raise ConfigError(f"{path}: cannot read: {error}") from None
        try:
            return cls.from_data(data, source=str(path), **overrides)
        except ConfigError as error:
            text = str(error)
            if text.startswith(str(path)):
                raise
            raise ConfigError(f"{path}: {text}", [f"{path}: {p}" for p in error.problems]
                              ) from None

    @classmethod
    def from_data(cls, data: dict[str, Any], *, source: str = "config",
                  **overrides: Any) -> Study:
        """The study of a parsed TOML document."""
        design = parse_config(data, source=source)
        assert design.tables is not None
        given = design.tables.robust or RobustTable()
        settings = given.model_copy(update={k: v for k, v in overrides.items()
                                            if v is not None})
        if settings.duration is None:  # the scenario's: the init configs push at 5 s of 10
            assert design.scenario is not None
            settings = settings.model_copy(update={"duration": design.scenario.duration})
        for key, least, most in (("samples", 1, MAX_SAMPLES), ("chunk", 1, MAX_SAMPLES),
                                 ("worst", 0, 1000)):
            value = getattr(settings, key)
            if not least <= value <= most:
                raise ConfigError(str(ParameterError(f"robust.{key}", value,
                                                     f"an integer from {least} to {most:,}")))
        if not 0 <= settings.seed < 2**63:
            raise ConfigError(str(ParameterError("robust.seed", settings.seed,
                                                 "an integer from 0 to 2**63 - 1")))
        if settings.duration is None or not settings.duration > 0:
            raise ConfigError(str(ParameterError("robust.duration", settings.duration,
                                                 "a duration > 0 (s)")))
        if settings.controller not in design.controllers:
            raise ConfigError(str(ParameterError("robust.controller", settings.controller,
                                                 f"one of {', '.join(design.controllers)}")))
        if design.turning:
            raise ConfigError("robust: the Monte Carlo runs the two-wheeler and the pendulum; "
                              "the robot that turns (a track_width) is not covered")
        tables = design.tables.model_dump()
        parameters = []
        for key, table in given.parameters.items():
            path = _resolve(key, data, tables)
            _reaches_the_robot(key, path)
            nominal = _get(tables, path)
            if nominal is None and design.drive is not None and path[0] == "motor":
                nominal = getattr(design.drive.motor, str(path[-1]), None)  # the preset's
            if nominal is not None and (isinstance(nominal, bool)
                                        or not isinstance(nominal, int | float)):
                raise ConfigError(f"robust.{key}: {nominal!r} is not a number")
            _check_distribution(key, table, None if nominal is None else float(nominal))
            parameters.append(Parameter(key, path, math.nan if nominal is None
                                        else float(nominal), table,
                                        integer=isinstance(nominal, int)))
        if not parameters:
            raise ConfigError("robust: no uncertain parameter, so every sample would be the "
                              "same robot: add one, such as com_height = {dist = \"normal\", "
                              "rel_sigma = 0.1} (docs/robust.md)")
        study = cls(data, source, settings, tuple(parameters))
        study.nominal()  # the nominal run with this duration is valid
        return study

    @cached_property
    def key(self) -> str:
        """A digest of everything a sample depends on (its results' provenance)."""
        settings = self.settings.model_dump(exclude={"samples", "worst"})
        text = json.dumps({"data": {k: v for k, v in self.data.items() if k != "robust"},
                           "settings": settings}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def document(self, index: int | None) -> tuple[dict[str, Any], dict[str, float], int]:
        """Sample ``index``'s config document, its drawn values and its run's seed (None: the
        nominal document, seed the config's)."""
        data = {k: v for k, v in self.data.items() if k != "robust"}  # copied on write
        _set(data, ("scenario", "duration"), self.settings.duration)
        if index is None:
            return data, {}, int(data["scenario"].get("seed", 0))
        rng = np.random.default_rng([self.settings.seed, index])
        values = {}
        defaults = self._defaults()
        for p in self.parameters:
            value = p.draw(rng)
            values[p.key] = value
            _set(data, p.path, int(value) if p.integer else value, defaults)
        return data, values, int(rng.integers(2**63 - 1))

    def with_values(self, values: dict[str, float]) -> dict[str, Any]:
        """The nominal document with these keys (as :func:`_resolve` finds them) set."""
        data, _, _ = self.document(None)
        tables = self._defaults()
        known = {p.key: p.path for p in self.parameters}
        for key, value in values.items():
            path = known.get(key) or _resolve(key, data, tables)
            current = _get(tables, path)
            _set(data, path, round(value) if isinstance(current, int)
                 and not isinstance(current, bool) else float(value), tables)
        return data

    def _defaults(self) -> dict[str, Any]:
        """The nominal config's tables, defaults included (a copy: _set copies on write)."""
        return dict(self._tables)

    @cached_property
    def _tables(self) -> dict[str, Any]:
        tables = self.nominal().design.tables
        assert tables is not None
        return tables.model_dump()

    def nominal(self) -> _Nominal:
        """The design every sample runs (built once a process)."""
        found = _NOMINALS.get(self.key)
        if found is None:
            data, _, _ = self.document(None)
            design = parse_config(data, source=f"{self.source} with [robust] duration = "
                                  f"{self.settings.duration:g}")
            found = _Nominal.of(design, self.settings)
            _NOMINALS.clear()
            _NOMINALS[self.key] = found
        return found


@dataclass(frozen=True, eq=False)
class _Nominal:
    design: DesignConfig
    controller: Any
    estimator: Any
    sensed: bool

    @classmethod
    def of(cls, design: DesignConfig, settings: RobustTable) -> _Nominal:
        assert design.scenario is not None and design.tables is not None
        estimator = None
        if settings.sensed:
            suite = design.sensors(default=True)
            assert suite is not None
            kind = settings.estimator or design.tables.estimator.kind
            estimator = design.estimator(kind, suite, design.scenario.rate)
        return cls(design, design.controller(settings.controller), estimator, settings.sensed)

    def copy(self) -> _Nominal:
        """Its own controller and estimator (a run writes their state): one per thread."""
        return replace(self, controller=copy.deepcopy(self.controller),
                       estimator=copy.deepcopy(self.estimator))


_NOMINALS: dict[str, _Nominal] = {}
T = TypeVar("T")
R = TypeVar("R")


MAX_DEFAULT_THREADS = 4
"""The threads a sweep takes by default, at most: a sample's set-up and outcome (a fifth of
it, measured on the hobby robot) hold Python's lock, so threads beyond about five add
nothing; ``--workers`` (processes) scales past that."""


def default_threads() -> int:
    """The threads a sweep takes by default: one a core this process may run on, at most
    :data:`MAX_DEFAULT_THREADS`."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_DEFAULT_THREADS))


def on_threads(study: Study, items: Sequence[T], work: Callable[[T, _Nominal], R],
               threads: int | None = None) -> list[R]:
    """``work(item, nominal)`` for each item, in the items' order, on ``threads`` threads
    (None: :func:`default_threads`): each thread runs every threads-th item with its own copy
    of the design's blocks (a run writes their state; the compiled run holds no lock, so the
    threads run on as many cores). The first item runs before the threads start (it compiles
    or loads the kernels). What a run gives depends on its item only, so the results do not
    depend on the threads."""
    nominal = study.nominal()
    threads = default_threads() if threads is None else threads
    if threads <= 1 or len(items) < 2:
        return [work(item, nominal) for item in items]
    from concurrent.futures import ThreadPoolExecutor

    first = work(items[0], nominal)
    lanes = [list(range(1 + n, len(items), threads)) for n in range(threads)]

    def lane(positions: list[int]) -> list[R]:
        own = nominal.copy()
        return [work(items[p], own) for p in positions]

    out: list[Any] = [first, *([None] * (len(items) - 1))]
    with ThreadPoolExecutor(threads, thread_name_prefix="upright-robust") as pool:
        for positions, results in zip(lanes, pool.map(lane, lanes), strict=True):
            for p, result in zip(positions, results, strict=True):
                out[p] = result
    return out


def sample_rows(study: Study, start: int, stop: int, threads: int | None = None
                ) -> list[dict[str, Any]]:
    """Samples start … stop − 1's rows (:func:`run_sample`'s), in order, on ``threads``
    threads (:func:`on_threads`: the same rows whatever the number)."""
    return on_threads(study, range(start, stop),
                      lambda i, nominal: run_sample(study, i, nominal=nominal)[0], threads)


def run_sample(study: Study, index: int, *, record: bool = False,
               nominal: _Nominal | None = None) -> tuple[dict[str, Any], SimResult | None]:
    """Sample ``index``: its row (parameters and outcome) and, with ``record``, its run
    (``nominal``: the design's blocks to run it with, the study's own by default)."""
    data, values, run_seed = study.document(index)
    row: dict[str, Any] = {"index": index, **values, "run_seed": run_seed}
    return run_document(study, data, run_seed, row, record=record, source=f"sample {index}",
                        nominal=nominal)


def run_document(study: Study, data: dict[str, Any], run_seed: int, row: dict[str, Any], *,
                 record: bool = False, source: str = "sample", catch: bool = True,
                 nominal: _Nominal | None = None) -> tuple[dict[str, Any], SimResult | None]:
    """The design driving the robot ``data`` describes: ``row`` with the run's outcome."""
    nominal = study.nominal() if nominal is None else nominal
    try:
        truth = plant_config(data, nominal.design, source=source)
        assert truth.scenario is not None
        suite = truth.sensors(default=True) if nominal.sensed else None
        # the design's controller and estimator, reset by the run (a run starts from their
        # reset state, so a sample does not depend on the samples run before it here)
        result = truth.scenario.simulate(
            truth.robot, nominal.controller, actuator=truth.actuator, sensors=suite,
            estimator=nominal.estimator, seed=run_seed,
            delay_ticks=truth.delay_ticks, tilt_limit=truth.tilt_limit, record="ticks",
            label=source)
    except UprightError as error:  # the drawn robot is not one the config could describe
        return _failed(row, f"invalid: {error}"), None
    except Exception as error:  # a bug: kept in the row, so one sample does not end a sweep
        if not catch:
            raise
        text = " ".join(str(error).split())[:200]
        return _failed(row, f"error: {type(error).__name__}: {text}"), None
    row.update(_outcome(result))
    return row, result if record else None


def _failed(row: dict[str, Any], status: str) -> dict[str, Any]:
    row.update(survived=False, status=status, peak_tilt_deg=math.nan, drift_m=math.nan,
               effort_rms=math.nan, effort_peak=math.nan, fall_time=math.nan)
    return row


def _outcome(result: SimResult) -> dict[str, Any]:
    x, u = result.x, result.u_held
    status = "up" if not result.fell and result.status == "completed" else (
        "fell" if result.fell else str(result.status))
    effort = u[:, 0] if u.size else np.zeros(1)
    return {"survived": status == "up", "status": status,
            "peak_tilt_deg": math.degrees(float(np.max(np.abs(x[:, 2])))),
            "drift_m": float(np.max(np.abs(x[:, 0] - x[0, 0]))),
            "effort_rms": float(np.sqrt(np.mean(effort**2))),
            "effort_peak": float(np.max(np.abs(effort))),
            "fall_time": math.nan if result.fell_at is None else float(result.fell_at)}
