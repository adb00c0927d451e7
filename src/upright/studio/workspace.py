"""The studio's model, without a browser: a config as the user's TOML document (tomlkit: its
comments and layout kept), its controls, and what every change re-computes.

Every number here comes from the library calls the command line makes: the config is
validated by :func:`upright.config.parse.parse_config` (``upright check``'s messages, word for
word), the response is :meth:`DesignConfig.run` (``upright simulate``), the margins are
:func:`upright.robust.margins.margins` of :func:`upright.robust.loops.sampled_loop`, the loop the
robot runs (``upright design``'s rows), and the requirement lines are ``design --require``'s
defaults (:class:`upright.robust.require.Requirement`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from upright.errors import ConfigError, UprightError

__all__ = ["Control", "View", "Workspace", "controls_of", "evaluate", "loop_part",
           "response_part", "the_loop"]

# The tables whose numbers the design view shows, in the order a user thinks of them.
TABLES = ("robot", "wheeled_robot", "motor", "battery", "actuator", "lqr", "scenario",
          "estimator", "sensors.imu", "pid", "cascade")
SKIPPED = {"scenario": {"seed", "x0", "duration"}, "wheeled_robot": {"motors"},
           "sensors.imu": {"part", "gyro_range", "accel_range"},
           "pid": {"derivative", "anti_windup"}, "cascade": {"derivative", "anti_windup"}}


def _choices() -> dict[str, tuple[str, ...]]:
    """The keys that take one of a list, from the library's own lists."""
    from upright.config.estimators import names
    from upright.config.real import PRESETS
    from upright.sense.sensors import DLPF_HZ

    return {"estimator.kind": tuple(names()), "motor.preset": tuple(PRESETS),
            "sensors.imu.bandwidth": tuple(str(hz) for hz in DLPF_HZ)}


WEIGHTS = ("lqr.Q", "lqr.R")
FREQUENCIES = 120  # points of the Bode and Nyquist curves
RESPONSE_POINTS = 150  # the response is thinned to this many points for the page
SCAN = 0.25
"""The margins' scan density while tuning, relative to ``upright design``'s: a quarter, as
``design --require``'s search scans (the same bisection to the same tolerance from a coarser
scan; a band of instability narrower than a step, 15% of gain or 2° of phase, is missed)."""


@dataclass(frozen=True)
class Control:
    """One number (or choice) of the config: its key as the file writes it (``lqr.Q[2]``),
    its unit, its value, and the slider's span (log-scaled for the weights). Any value may be
    typed; what ``upright check`` refuses is shown with check's own message."""

    key: str
    table: str
    name: str
    unit: str
    value: Any
    low: float = 0.0
    high: float = 1.0
    log: bool = False
    integer: bool = False
    choices: tuple[str, ...] | None = None


def _unit(name: str) -> str:
    from upright.app.template import UNITS

    return str(UNITS.get(name, "")).split(",")[0].split(" (")[0]


def _span(value: float, log: bool, integer: bool) -> tuple[float, float]:
    if log:
        centre = math.log10(value) if value > 0 else 0.0
        return centre - 3.0, centre + 3.0
    if integer:
        return 0.0, max(10.0, 4.0 * value)
    if value == 0:
        return -1.0, 1.0
    low, high = sorted((value / 4.0, value * 4.0))
    return low, high


def controls_of(document: Any) -> list[Control]:
    """The design view's controls: every number (and the estimator's kind) of the tables in
    :data:`TABLES` that the document writes."""
    found: list[Control] = []
    choices = _choices()
    for table in TABLES:
        node: Any = document
        for part in table.split("."):
            node = node.get(part) if hasattr(node, "get") else None
            if node is None:
                break
        if node is None or not hasattr(node, "items"):
            continue
        for name, item in node.items():
            key = f"{table}.{name}"
            if name in SKIPPED.get(table, set()) and key not in choices:
                continue
            value = item.unwrap() if hasattr(item, "unwrap") else item
            unit = _unit(name)
            if key in choices:
                shown = str(int(value)) if isinstance(value, float) and value.is_integer() else (
                    str(value))
                found.append(Control(key, table, name, unit, shown, choices=choices[key]))
            elif key in WEIGHTS and isinstance(value, list):
                flat = value if all(isinstance(v, int | float) for v in value) else None
                if flat is None:
                    continue
                for i, v in enumerate(flat):
                    low, high = _span(float(v), True, False)
                    found.append(Control(f"{key}[{i}]", table, f"{name}[{i}]", "weight",
                                         float(v), low, high, log=True))
            elif key in WEIGHTS and isinstance(value, int | float):
                low, high = _span(float(value), True, False)
                found.append(Control(key, table, name, "weight", float(value), low, high,
                                     log=True))
            elif isinstance(value, bool) or not isinstance(value, int | float):
                continue
            else:
                integer = isinstance(value, int)
                low, high = _span(float(value), False, integer)
                found.append(Control(key, table, name, unit, value, low, high,
                                     integer=integer))
    return found


@dataclass
class View:
    """What one design shows: its gains, poles, response, margins and frequency curves, as
    plain numbers (JSON for the page); ``seconds``: what computing it took."""

    label: str
    gains: list[float]
    open_poles: list[list[float]]  # s-plane [re, im] of the design model (1/s)
    closed_poles: list[list[float]]  # z-plane [re, im] of the loop the robot runs
    dt: float
    response: dict[str, list[float]]
    run: dict[str, Any]
    margins: dict[str, Any]
    loop_name: str
    bode: dict[str, list[float]]
    nyquist: dict[str, list[float]]
    requirement: dict[str, float]
    robot: dict[str, float]
    seconds: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _finite(values: Any) -> list[float | None]:
    """Numbers for JSON, to 6 significant digits (what a plot or a table can show; half the
    page's traffic of 17): non-finite as None (a gap in a plotted line)."""
    return [float(f"{v:.6g}") if math.isfinite(v) else None
            for v in np.asarray(values, float).ravel()]


def _thin(t: Any, n: int) -> Any:
    step = max(1, len(t) // n)
    return slice(0, None, step)


def the_loop(config: Any) -> tuple[Any, Any]:
    """The loop the robot runs, broken at its plant input: through the config's estimator
    where its loop can be built (with the IMU's DLPF), else the sampled state feedback, as
    ``upright design``'s rows build it; and the single-input loop its curves are drawn of
    (the turning robot: the margins of both wheels' duties at once, the curves the left's)."""
    from upright.config.estimators import names
    from upright.robust.loops import sampled_loop
    from upright.robust.turning import turning_loop

    kind = config.tables.estimator.kind if config.tables is not None else None
    sensed = config.tables is not None and config.tables.sensors is not None
    estimator = kind if sensed and kind in names(linearised=True) else None
    if config.turning:
        return turning_loop(config, estimator, "both"), turning_loop(config, estimator, "left")
    loop = sampled_loop(config, estimator)
    return loop, loop


def response_part(config: Any) -> dict[str, Any]:
    """The first stage of a change: the scenario's run, the gains and the plant's poles
    (what a user watches while dragging; the margins follow in :func:`loop_part`)."""
    t0 = time.perf_counter()
    assert config.scenario is not None
    run = config.run("lqr")
    sl = _thin(run.t, RESPONSE_POINTS)
    limit = run.meta.get("force_limit")
    held = np.asarray(run.u[..., 0], float)
    saturated = (np.abs(held) >= 0.999 * limit) if limit and math.isfinite(limit) else (
        np.zeros_like(held, bool))
    response = {"t": _finite(run.t[sl]), "tilt_deg": _finite(np.degrees(run.x[sl, 2])),
                "x": _finite(run.x[sl, 0]), "u": _finite(held[sl]),
                "saturated": [bool(s) for s in saturated[sl]]}
    if run.pose.size:
        response["X"] = _finite(run.pose[sl, 0])
        response["Y"] = _finite(run.pose[sl, 1])
    robot = config.robot
    open_poles = np.linalg.eigvals(np.asarray(config.model.A, float))
    return {
        "gains": _finite(np.asarray(config.lqr().K, float)), "dt": 1.0 / config.scenario.rate,
        "open_poles": [[float(p.real), float(p.imag)] for p in open_poles],
        "response": response,
        "run": {"status": run.status, "reason": run.reason, "fell": bool(run.fell),
                "peak_tilt_deg": float(np.degrees(np.nanmax(np.abs(run.x[:, 2])))),
                "input": run.meta.get("input", "force"), "limit": limit,
                "saturated_s": float(np.sum(saturated) * (run.t[1] - run.t[0]))
                if len(run.t) > 1 else 0.0},
        "robot": {"height": float(getattr(robot, "com_height", 0.15)),
                  "wheel_radius": float(getattr(robot, "wheel_radius", 0.0) or 0.0)},
        "timings": {"run": time.perf_counter() - t0}}


def loop_part(config: Any) -> dict[str, Any]:
    """The second stage: the loop's closed-loop poles, margins and curves."""
    from upright.robust.margins import margins
    from upright.robust.require import Requirement

    t0 = time.perf_counter()
    loop, curve = the_loop(config)
    found = margins(loop, scan=SCAN)
    omega = np.geomspace(curve.nyquist() * 1e-4, curve.nyquist(), FREQUENCIES)
    L = curve.L(omega)
    closed = np.linalg.eigvals(loop.closed())
    return {
        "closed_poles": [[float(p.real), float(p.imag)] for p in closed],
        "margins": found.as_dict(), "loop_name": loop.name,
        "bode": {"w": _finite(omega), "mag_db": _finite(20 * np.log10(np.abs(L))),
                 "phase_deg": _finite(np.degrees(np.unwrap(np.angle(L))))},
        "nyquist": {"re": _finite(L.real), "im": _finite(L.imag)},
        "requirement": dict(Requirement().__dict__),
        "timings": {"loop": time.perf_counter() - t0}}


def evaluate(config: Any, label: str = "design") -> View:
    """Everything the design view shows for a validated config (a
    :class:`~upright.config.setup.DesignConfig`): :func:`response_part` and
    :func:`loop_part` together."""
    started = time.perf_counter()
    first, second = response_part(config), loop_part(config)
    timings = {**first.pop("timings"), **second.pop("timings")}
    view = View(label=label, **first, **second, timings=timings)
    view.seconds = time.perf_counter() - started
    return view


class Workspace:
    """A config as the user's document: edited key by key, validated as ``check`` would, and
    written back with its comments. ``source`` names it in messages (the file's name, as
    ``upright check FILE`` names it)."""

    def __init__(self, text: str, source: str = "config") -> None:
        import tomlkit

        self.source = source
        try:
            self.document = tomlkit.parse(text)
        except Exception as error:  # tomlkit's parse errors share no base but Exception
            raise ConfigError(f"{source}: not valid TOML: {error}") from None
        self.config = self.validate()

    @classmethod
    def open(cls, path: str | Path | None, robot: str = "seed") -> Workspace:
        """The file at ``path``, or (None) ``upright init``'s config of ``robot``."""
        if path is None:
            from upright.app.template import config_template

            return cls(config_template(robot), source=f"{robot}.toml")  # type: ignore[arg-type]
        from upright.config.parse import read_config_text

        return cls(read_config_text(path), source=str(path))

    def text(self) -> str:
        import tomlkit

        return tomlkit.dumps(self.document)

    def validate(self) -> Any:
        """The document as ``upright check`` reads it; its ConfigError else."""
        from upright.config.parse import config_from_text

        return config_from_text(self.text(), self.source)

    def controls(self) -> list[Control]:
        return controls_of(self.document)

    def value(self, key: str) -> Any:
        node, name, index = self._node(key)
        value = node[name].unwrap() if hasattr(node[name], "unwrap") else node[name]
        return value if index is None else value[index]

    def _node(self, key: str) -> tuple[Any, str, int | None]:
        path, _, rest = key.partition("[")
        index = int(rest.rstrip("]")) if rest else None
        *tables, name = path.split(".")
        node: Any = self.document
        for part in tables:
            node = node[part]
        if name not in node:
            raise ConfigError(f"{self.source}: {key}: no such key in the document")
        return node, name, index

    def set(self, key: str, value: Any) -> Any:
        """Write ``value`` at ``key`` (its comment kept) and validate the whole document:
        the new config; on a ConfigError the document is left as it was and the error raised,
        its message the one ``upright check`` prints for the same file."""
        import tomlkit

        node, name, index = self._node(key)
        before = self.text()
        old = node[name]
        if index is None:
            new = tomlkit.item(value)
            if hasattr(old, "trivia"):  # its comment, and the spaces before it, kept
                for part in ("indent", "comment_ws", "comment", "trail"):
                    setattr(new.trivia, part, getattr(old.trivia, part))
            node[name] = new
        else:
            old[index] = value
        return self._commit(before)

    def _commit(self, before: str) -> Any:
        """The edited document validated: its config; else the document back to ``before``
        and check's error raised."""
        import tomlkit

        try:
            config = self.validate()
        except UprightError:
            self.document = tomlkit.parse(before)
            raise
        self.config = config
        return config

    def identified(self, updates: dict[str, dict[str, Any]], result: Any, source: str
                   ) -> Any:
        """Take an identification's values ({table: {key: value}}, as ``identify --out``
        writes them, each commented with ``source`` and its interval): the new config; the
        document unchanged if check refuses it."""
        from upright.app.identify import identified_into

        before = self.text()
        identified_into(self.document, updates, result, source)
        return self._commit(before)

    def copy(self) -> Workspace:
        twin = Workspace.__new__(Workspace)
        import tomlkit

        twin.source = self.source
        twin.document = tomlkit.parse(self.text())
        twin.config = self.config
        return twin
