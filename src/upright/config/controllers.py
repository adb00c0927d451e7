"""The controllers a config can name: one registry, :data:`KINDS`, that
:meth:`DesignConfig.controller <upright.config.setup.DesignConfig.controller>`, the CLI's
``--controller`` choices, ``upright export``, the demo, the Monte Carlo's design tables and
the tests all read. A new control law is one row here (and its own module):
``docs/adding-a-block.md`` walks through it.

Each row says how to build the law from the validated config (the balancing robot's, and the
robot that turns' if it has one), which table holds its gains, and what the export writes."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from upright.config.estimators import section
from upright.control.controllers import PID, CascadePID, StateFeedback
from upright.control.design import place
from upright.errors import ConfigError, DesignError, ParameterError
from upright.interfaces import Controller

if TYPE_CHECKING:
    from upright.config.tables import CascadeTable, PidTable

__all__ = ["KINDS", "ControllerKind", "build_law", "names"]


@dataclass(frozen=True)
class ControllerKind:
    """One control law upright can build from a config, and what it does with it."""

    build: Callable[[Any], Controller] | None
    """The validated config (:class:`~upright.config.setup.DesignConfig`) → the balancing
    robot's law (before the PWM mapper and the safety layer wrap it), its errors naming the
    config's keys; None: the law is the turning robot's only."""
    summary: str
    """One line for the docs."""
    turning: Callable[[Any], Controller] | None = None
    """The robot that turns' law of this kind (None: it has none)."""
    table: str | None = None
    """The config table of its gains (a design table: the Monte Carlo keeps it nominal)."""
    exported: bool = False
    """``upright export`` writes the balancing robot's law as C."""
    exported_turning: bool = False
    """``upright export`` writes the turning robot's law as C."""


def _lqr(config: Any) -> Controller:
    return StateFeedback.from_design(config.lqr())


def _place(config: Any) -> Controller:
    poles_table = config.tables.place.poles if config.tables is not None else []
    poles = [complex(p[0], p[1]) if isinstance(p, list) else complex(p) for p in poles_table]
    unstable = [p for p in poles if not p.real < 0.0]
    if unstable:
        shown = unstable[0].real if unstable[0].imag == 0 else unstable[0]
        raise ConfigError(str(ParameterError(
            "place.poles", poles_table, f"poles in the left half-plane (real part < 0): a "
            f"pole at {shown:g} makes the loop unstable")))
    try:
        return StateFeedback.from_design(place(config.model, poles))
    except ParameterError as error:
        raise ConfigError(str(ParameterError("place.poles", poles_table,
                                             error.expected))) from None
    except DesignError as error:
        raise ConfigError(f"place: {error}") from None


def pid_law(t: PidTable) -> PID:
    """The ``[pid]`` table's PID, its errors named as the table has them."""
    limit = math.inf if t.output_limit is None else t.output_limit
    return section("pid", lambda: PID(
        t.kp, t.ki, t.kd, derivative=t.derivative, derivative_filter=t.derivative_filter,
        anti_windup=t.anti_windup, output_limits=(-limit, limit)),
        {"output_limits": ("output_limit", t.output_limit, "a number > 0 (N; the command "
                                                           "is limited to ± it)")})


def cascade_law(c: CascadeTable) -> CascadePID:
    """The ``[cascade]`` table's two loops, its errors named as the table has them."""
    return section("cascade", lambda: CascadePID(
        PID(c.inner_kp, c.inner_ki, c.inner_kd, derivative="measured"),
        PID(c.outer_kp, c.outer_ki, c.outer_kd, state_index=0, rate_index=1,
            derivative="measured"),
        max_tilt=math.radians(c.max_tilt_deg), outer_every=c.outer_every),
        {"max_tilt": ("max_tilt_deg", c.max_tilt_deg, "a finite number of degrees > 0")})


def _tables(config: Any) -> Any:
    from upright.config.tables import ConfigFile

    return config.tables or ConfigFile()


def _drive_lqr(config: Any) -> Controller:
    from upright.config.real import DriveTable
    from upright.control.drive import DriveController

    table = _tables(config).drive or DriveTable()
    return section("drive", lambda: DriveController(
        config.robot, config.Q, config.R, limits=config.drive_limits(), leash=table.leash,
        model=config.model))


def _drive_cascade(config: Any) -> Controller:
    from upright.control.drive import DriveCascade

    return DriveCascade.from_lqr(_drive_lqr(config))  # type: ignore[arg-type]  # a DriveController


KINDS: dict[str, ControllerKind] = {
    "lqr": ControllerKind(_lqr, "the LQR on the config's Q and R: u = −K x̂", turning=_drive_lqr,
                          table="lqr", exported=True, exported_turning=True),
    "pid": ControllerKind(lambda config: pid_law(_tables(config).pid),
                          "a PID on the tilt, with anti-windup and a filtered derivative",
                          table="pid", exported=True),
    "cascade": ControllerKind(lambda config: cascade_law(_tables(config).cascade),
                              "a PID on the tilt inside a PID on the position (the hobby "
                              "firmware's loops)", turning=_drive_cascade, table="cascade"),
    "place": ControllerKind(_place, "state feedback placing the closed loop's poles",
                            table="place", exported=True),
}
"""Every controller a config can name, in the order the CLI and the docs list them."""


def names(*, turning: bool = False, exported: bool = False) -> tuple[str, ...]:
    """The controllers' names, in :data:`KINDS`'s order: the balancing robot's (``turning``:
    the robot that turns'), only those ``upright export`` writes with ``exported``."""
    return tuple(name for name, kind in KINDS.items()
                 if (kind.turning is not None if turning else kind.build is not None)
                 and (not exported or (kind.exported_turning if turning else kind.exported)))


def build_law(name: str, config: Any) -> Controller:
    """The law ``name`` of the validated ``config`` (the turning robot's when it turns)."""
    turning = bool(config.turning)
    kind = KINDS.get(name)
    build = None if kind is None else (kind.turning if turning else kind.build)
    if build is not None:
        return build(config)
    if turning:
        raise ConfigError(f"controller = {name!r}: the robot that turns (a track_width) "
                          f"has {' and '.join(names(turning=True))}; {name} is the "
                          "two-wheeler's (no track_width)")
    raise ConfigError(f"controller = {name!r}: expected one of "
                      f"{', '.join(names(turning=turning))}")
