"""The design report: everything ``upright design`` shows, as data (JSON) and as tables (rich)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from rich.console import Console, Group, RenderableType
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from upright.control.analysis import Analysis, Mode, analyze, modes
from upright.control.design import LqrDesign, PoleSensitivity, lqr, pole_sensitivity
from upright.interfaces import LinearModel
from upright.plants.diffdrive import DiffDriveRobot
from upright.plants.robot import Robot
from upright.plants.wheeled import WheeledRobot

__all__ = ["DesignReport", "design_report"]

ROBOT_UNITS = {
    "base_mass": "kg", "body_mass": "kg", "com_height": "m", "body_inertia": "kg·m²",
    "gravity": "m/s²", "base_friction": "N·s/m", "pivot_friction": "N·m·s/rad",
    "wheel_radius": "m", "wheel_mass": "kg", "wheel_inertia": "kg·m²",
    "rotor_inertia": "kg·m²", "gear_ratio": "", "motors": "", "rolling_friction": "N·s/m",
    "gear_friction": "N·m·s/rad", "track_width": "m", "body_roll_inertia": "kg·m²",
    "body_yaw_inertia": "kg·m²", "wheel_diameter_inertia": "kg·m²",
}
STATE_UNITS = ("m", "m/s", "rad", "rad/s")
GAIN_UNITS = ("N/m", "N·s/m", "N/rad", "N·s/rad")
TORQUE_GAIN_UNITS = ("N·m/m", "N·m·s/m", "N·m/rad", "N·m·s/rad", "N·m/rad", "N·m·s/rad")
DUTY_GAIN_UNITS = ("1/m", "s/m", "1/rad", "s/rad", "1/rad", "s/rad")
DEFAULT_TILT = 0.1  # rad: the initial tilt whose LQR cost the report gives


@dataclass(frozen=True, eq=False)
class DesignReport:
    """The robot, its linear model and reading, the LQR design and its cost from a tilt."""

    robot: Any
    model: LinearModel
    analysis: Analysis
    design: LqrDesign
    sensitivity: PoleSensitivity
    x0: np.ndarray
    drive: Any = None  # a MotorDrive: what the torque becomes at the wheels
    rate: float | None = None  # the loop's rate (Hz), for the sampling check
    margins: list[dict[str, Any]] | None = None  # upright.robust.loops.loop_margins's rows

    def margin_warnings(self) -> list[str]:
        """The sampled loops' delay margins below two periods, and gain margins within 10%."""
        found = []
        for row in self.margins or []:
            if row["loop"] == "lqr":
                continue
            if not row["stable"]:
                found.append(f"{row['name']}: the sampled loop is unstable as designed: it "
                             f"grows e-fold every {1 / row['growth_per_s']:.3g} s (a short run "
                             "may not show it); choose another estimator or design")
                continue
            periods = row["delay_periods"]
            if periods is not None and periods < 2.0:
                found.append(f"{row['name']}: the delay margin is {periods:.2g} loop periods "
                             f"({1e3 * row['delay_s']:.3g} ms), less than two: a late tick or "
                             "a slower sensor makes it fall; lower the delay or raise the rate")
            down, up = row["gain_down"], row["gain_up"]
            if (down is not None and down > 0.9) or (up is not None and up < 1.1):
                unit = "duty" if self.drive is not None else "command"
                found.append(f"{row['name']}: it stays up only while the {unit} reaching the "
                             f"plant is between {_ratio(down)} and {_ratio(up)} of what it "
                             "commands (a battery or motor constant that far off makes it "
                             "fall)")
        return found

    def rate_section(self) -> dict[str, Any] | None:
        """The fastest closed-loop pole the design places against the loop period: |λ|·dt
        beyond about 0.5 and the continuous design no longer describes the sampled loop."""
        if self.rate is None:
            return None
        # a closed-loop pole within 10% of a stable pole the plant has on its own (the motors'
        # damping, about −110 1/s on the hobby robot) is the plant's, which the zero-order
        # hold samples exactly: the criterion is for the poles the design places
        own = np.linalg.eigvals(np.asarray(self.model.A, dtype=np.float64))
        own = own[own.real < 0]
        placed = [p for p in self.design.poles if abs(p) <= 0.5 * self.rate
                  or not np.any(np.abs(own - p) <= 0.1 * np.abs(own))]
        fastest = float(np.max(np.abs(placed))) if placed else 0.0
        ratio = fastest / self.rate
        warning = None
        if ratio > 0.5:
            warning = (f"the fastest closed-loop pole, |λ| = {fastest:.3g} 1/s, times the loop "
                       f"period ({1e3 / self.rate:.3g} ms) is {ratio:.2f}, above 0.5: the "
                       "sampled loop will not behave as designed; raise scenario.rate, or make "
                       "the design slower ([lqr] R larger)")
        return {"rate": self.rate, "fastest_pole": fastest, "pole_times_dt": ratio,
                "warning": warning}

    @property
    def torque_input(self) -> bool:
        """True for a two-wheeled robot (input: wheel torque in N·m)."""
        return isinstance(self.robot, WheeledRobot | DiffDriveRobot)

    @property
    def turning(self) -> bool:
        """True for the robot that turns (6 states, a torque a wheel)."""
        return isinstance(self.robot, DiffDriveRobot)

    def motor_section(self) -> dict[str, Any] | None:
        """The gains in duty per state unit at the battery's voltage, the stall limit, and the
        peak command from x₀ against it; None without a motor."""
        if self.drive is None:
            return None
        m, n = self.drive.motor, self.drive.motors
        V = self.drive.battery.open_circuit
        believed = self.drive.battery_voltage()  # what the mapper believes and scales by
        if self.turning:  # one motor a wheel
            n = 1
        per_newton_metre = m.resistance / (n * m.efficiency * m.torque_constant * believed)
        # duty = u R/(nηK V) with u = −K x (no back-EMF feed-forward): duty = −D x
        D = self.design.K * per_newton_metre
        stall = n * m.stall_torque(V)
        peak = float(np.max(np.abs(self.design.K @ self.x0)))
        warning = None
        if peak > stall:
            warning = (f"the gains ask {peak:.3g} N·m for x0 = {self.x0.tolist()}, more than "
                       f"the motors' {stall:.3g} N·m at stall on {V:.3g} V: they saturate")
        return {"battery_voltage": V, "believed_voltage": believed,
                "duty_gain": (D[0] if D.shape[0] == 1 else D).tolist(),
                "stall_torque": stall,
                "peak_torque_from_x0": peak, "warning": warning}

    def reaction_section(self) -> dict[str, Any] | None:
        """How much the motors' reaction on the body changes B (two-wheeled robots)."""
        if not self.torque_input:
            return None
        p = self.robot.kernel_params
        A11, a12 = p[4], p[5] - p[0] * p[1]
        D0 = A11 * p[6] - a12 * a12
        r = self.robot.wheel_radius
        without = np.array([0.0, p[6] / (r * D0), 0.0, -a12 / (r * D0)])  # Q = (τ/r, 0)
        B = self.model.B[:, 0]
        return {"B": B.tolist(), "B_without_reaction": without.tolist(),
                "theta_ddot_ratio": float(B[3] / without[3])}

    @property
    def cost(self) -> float:
        """x₀ᵀPx₀ for the report's initial state."""
        return self.design.cost(self.x0)

    def to_json(self) -> dict[str, Any]:
        """The JSON object of ``upright design --json``."""
        reach = self.analysis.controllability
        return {
            "robot": self.robot.parameters,
            "p": self.robot.p if isinstance(self.robot, Robot) else None,
            "A": self.model.A.tolist(),
            "B": self.model.B.tolist(),
            "open_loop": {
                "eigenvalues": _pairs(self.analysis.eigenvalues),
                "stable": self.analysis.stable,
                "modes": [_mode_json(mode) for mode in self.analysis.modes],
            },
            "controllability": {
                "rank": reach.rank,
                "controllable": reach.controllable,
                "condition_number": _finite_or_none(reach.condition_number),
            },
            "lqr": {
                "Q": self.design.Q.tolist(),
                "R": self.design.R.tolist(),
                "K": self.design.K.tolist(),
                "P": self.design.P.tolist(),
                "closed_loop_eigenvalues": _pairs(self.design.poles),
                "closed_loop_modes": [_mode_json(mode) for mode in modes(self.design.poles)],
                "x0": self.x0.tolist(),
                "cost": self.cost,
            },
            "motor": self.motor_section(),
            "reaction_torque": self.reaction_section(),
            "sampling": self.rate_section(),
            "margins": None if self.margins is None else {
                "loops": self.margins, "warnings": self.margin_warnings()},
        }

    def render(self) -> RenderableType:
        """The report as rich tables, for people."""
        which = ("the robot that turns" if self.turning else
                 "the two-wheeled robot" if self.torque_input else "the seed's robot")
        unit = ("(τ_L, τ_R) in N·m" if self.turning else
                "τ in N·m" if self.torque_input else "F in N")
        names = ", ".join(("x", "ẋ", "θ", "θ̇", "ψ", "ψ̇")[:self.model.n_states])
        parts: list[RenderableType] = [Text(f"upright design — {which}, linearised about "
                                            "upright, with LQR", style="bold")]
        parts.append(_robot_table(self.robot))
        parts.append(_matrix_table(f"Linear model  x' = A x + B u  (x = ({names}), u = {unit})",
                                   self.model))
        parts.append(_modes_table("Open loop: eigenvalues of A", self.analysis.modes))
        parts.append(Text(f"  {self.analysis.why()}"))
        reach = self.analysis.controllability
        verdict = "controllable" if reach.controllable else "NOT controllable"
        powers = " ".join(("B", "AB", "A²B", "A³B", "A⁴B", "A⁵B")[:self.model.n_states])
        parts.append(Text(f"Controllability: rank [{powers}] = {reach.rank} of "
                          f"{self.model.n_states} → {verdict}; condition number "
                          f"{reach.condition_number:.3g}", style="bold"))
        parts.append(_gain_table(self.design, self.motor_section(), self.torque_input))
        parts.append(_modes_table("Closed loop: eigenvalues of A − BK", modes(self.design.poles)))
        parts.append(_sensitivity_table(self.sensitivity))
        theta = float(self.x0[2])
        parts.append(Text(f"LQR cost from θ₀ = {theta:.3g} rad ({math.degrees(theta):.3g}°): "
                          f"J = x₀ᵀPx₀ = {self.cost:.6g}", style="bold"))
        if self.turning:
            parts.append(Text(f"Both wheels stay on the floor below a lateral acceleration of "
                              f"g b / h = {self.robot.lateral_limit():.3g} m/s² (v ω); the "
                              "commands are limited to half of it"))
        reaction = self.reaction_section()
        if reaction is not None:
            parts.append(Text(f"The motors' reaction on the body: θ̈ per N·m is "
                              f"{reaction['theta_ddot_ratio']:.3g}× what the seed's model "
                              "(force on the base only) gives"))
        motor = self.motor_section()
        if motor is not None:
            parts.append(Text(f"Motors: {motor['stall_torque']:.3g} N·m at stall on "
                              f"{motor['battery_voltage']:.3g} V; the gains ask "
                              f"{motor['peak_torque_from_x0']:.3g} N·m from x₀. Designed on "
                              "the duty: the motors' back-EMF damping is in the plant, and "
                              "the mapper scales the command by the battery it believes, "
                              f"{motor['believed_voltage']:.3g} V"))
            if motor["warning"]:
                parts.append(Text(f"WARNING: {motor['warning']}", style="bold red"))
        sampling = self.rate_section()
        if sampling is not None:
            parts.append(Text(f"Sampling: |λ|max·dt = {sampling['pole_times_dt']:.3g} at "
                              f"{sampling['rate']:g} Hz (at most about 0.5)"))
            if sampling["warning"]:
                parts.append(Text(f"WARNING: {sampling['warning']}", style="bold red"))
        if self.margins:
            parts.append(_margins_table(self.margins, self.drive is not None))
            for warning in self.margin_warnings():
                parts.append(Text(f"WARNING: {warning}", style="bold red"))
        return Group(*parts)

    def print(self, console: Console | None = None) -> None:
        """Print :meth:`render` to ``console`` (default stdout)."""
        (console or Console()).print(self.render())


def design_report(robot: Any, Q: ArrayLike, R: ArrayLike,
                  x0: ArrayLike | None = None, *,
                  drive: Any = None, rate: float | None = None,
                  margins: list[dict[str, Any]] | None = None) -> DesignReport:
    """Linearise ``robot``, analyse it, design the LQR and measure its cost from ``x0``
    (default a tilt of 0.1 rad, at rest); with a MotorDrive, also the gains in duty and the
    peak command against the stall limit, the design made on the plant with the motors'
    back-EMF damping (:func:`~upright.actuate.pwm.damped_model`)."""
    from upright.actuate.pwm import design_model

    model = design_model(robot, drive)
    design = lqr(model, Q, R)
    if x0 is None:
        x0 = np.zeros(model.n_states)
        x0[2] = DEFAULT_TILT
    return DesignReport(robot=robot, model=model, analysis=analyze(model), design=design,
                        sensitivity=pole_sensitivity(model, design.K),
                        x0=np.asarray(x0, dtype=np.float64), drive=drive, rate=rate,
                        margins=margins)


# -- helpers ----------------------------------------------------------------------------------
def _ratio(value: float | None) -> str:
    return "∞" if value is None else f"{value:.3g}"


def _margins_table(rows: list[dict[str, Any]], duty: bool) -> Table:
    where = "the duty" if duty else "the plant's input"
    table = Table(title=f"Margins, the loop broken at {where} (eigenvalue crossings)",
                  title_justify="left")
    for column in ("loop", "gain down", "gain up", "phase", "delay", "disk α (gain, phase)"):
        table.add_column(column, justify="left" if column == "loop" else "right")
    for row in rows:
        if not row["stable"]:
            table.add_row(row["name"], "unstable", "", "", "", "")
            continue
        delay = f"{1e3 * row['delay_s']:.3g} ms" if row["delay_s"] is not None else "—"
        if row["delay_periods"] is not None:
            delay += f" ({row['delay_periods']:.3g} periods)"
        lo, hi = row["disk_gain"] or (None, None)
        disk = (f"{row['disk_alpha']:.3g} ({_ratio(lo)}–{_ratio(hi)}, "
                f"±{row['disk_phase_deg']:.3g}°)" if row["disk_alpha"] is not None else "—")
        table.add_row(row["name"], _ratio(row["gain_down"]), _ratio(row["gain_up"]),
                      f"{row['phase_deg']:.3g}°" if row["phase_deg"] is not None else "—",
                      delay, disk)
    return table


def _pairs(values: np.ndarray) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in values]


def _finite_or_none(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def _mode_json(mode: Mode) -> dict[str, Any]:
    return {
        "eigenvalue": [mode.eigenvalue.real, mode.eigenvalue.imag],
        "kind": mode.kind,
        "time_constant": _finite_or_none(mode.time_constant),
        "frequency": mode.frequency,
        "damping": _finite_or_none(mode.damping),
    }


def _complex(value: complex, digits: int = 4) -> str:
    if value.imag == 0.0:
        return f"{value.real:.{digits}g}"
    sign = "+" if value.imag > 0 else "−"
    return f"{value.real:.{digits}g} {sign} {abs(value.imag):.{digits}g}i"


def _robot_table(robot: Any) -> Table:
    table = Table(title="Robot", title_justify="left")
    table.add_column("parameter")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for name, value in robot.parameters.items():
        table.add_row(name, f"{value:.6g}", ROBOT_UNITS.get(name, ""))
    if isinstance(robot, Robot):
        table.add_row("p = I(M+m) + M m l²", f"{robot.p:.6g}", "kg²·m²")
    return table


def _matrix_table(title: str, model: LinearModel) -> Table:
    table = Table(title=escape(title), title_justify="left")
    table.add_column("row")
    for name in model.state_names:
        table.add_column(f"A[:, {name}]", justify="right")
    m = model.B.shape[1]
    for j in range(m):
        table.add_column("B" if m == 1 else f"B[:, {j}]", justify="right")
    for i, name in enumerate(model.state_names):
        table.add_row(f"d{name}/dt", *(f"{a:.4g}" for a in model.A[i]),
                      *(f"{b:.4g}" for b in model.B[i]))
    return table


def _modes_table(title: str, found: tuple[Mode, ...]) -> Table:
    table = Table(title=title, title_justify="left")
    for column in ("λ (1/s)", "τ=1/|Re λ| (s)", "|Im λ| (rad/s)", "ζ", "reading"):
        table.add_column(column, justify="left" if column == "reading" else "right")
    for mode in found:
        tau = "∞" if math.isinf(mode.time_constant) else f"{mode.time_constant:.3g}"
        zeta = "—" if mode.damping is None else f"{mode.damping:.3f}"
        table.add_row(_complex(mode.eigenvalue), tau, f"{mode.frequency:.3g}", zeta,
                      mode.describe())
    return table


def _gain_table(design: LqrDesign, motor: dict[str, Any] | None, torque: bool) -> Table:
    table = Table(title="LQR gain  u = −K x  (K = R⁻¹BᵀP, P from the CARE)", title_justify="left")
    for column in ("gain", "state", "value", "unit"):
        table.add_column(column, justify="right" if column == "value" else "left")
    if motor is not None:
        table.add_column("duty gain", justify="right")
        table.add_column("unit")
    names = design.model.state_names
    units = TORQUE_GAIN_UNITS if torque else GAIN_UNITS
    m = design.K.shape[0]
    duty = None if motor is None else np.reshape(motor["duty_gain"], (m, -1))
    for j in range(m):
        for i, k in enumerate(design.K[j]):
            label = f"k{i + 1}" if m == 1 else f"k{j + 1}{i + 1}"
            row = [label, names[i], f"{k:.4g}", units[i] if i < len(units) else ""]
            if duty is not None:
                row += [f"{duty[j, i]:.4g}", DUTY_GAIN_UNITS[i]]
            table.add_row(*row)
    return table


def _sensitivity_table(sensitivity: PoleSensitivity) -> Table:
    table = Table(title="Pole sensitivity ∂λ/∂kᵢ: one gain moves every pole (why pole placement "
                        "is trial and error)", title_justify="left")
    table.add_column("pole λ")
    n = sensitivity.dpoles.shape[2]
    for i in range(n):
        table.add_column(f"∂λ/∂k{i + 1}", justify="right")
    for j, pole in enumerate(sensitivity.poles):
        table.add_row(_complex(complex(pole)),
                      *(_complex(complex(d), 3) for d in sensitivity.dpoles[j, 0]))
    return table


# -- runs -------------------------------------------------------------------------------------
METRIC_ROWS = (
    ("verdict", "verdict", ""), ("fell", "fell", ""), ("fell_at", "fell at", "s"),
    ("settling_time", "tilt settles in", "s"),
    ("position_settling_time", "base settles in", "s"), ("peak_tilt", "peak |θ|", "deg"),
    ("overshoot", "overshoot", "deg"), ("rms_tilt", "RMS θ", "deg"),
    ("peak_position", "peak |x|", "m"), ("final_position", "final x", "m"),
    ("peak_force", "peak |F|", "N"), ("rms_force", "RMS F", "N"), ("effort", "∫F² dt", "N²·s"),
    ("saturated_fraction", "time saturated", "%"), ("cost", "cost ∫xᵀQx+uᵀRu dt", ""),
    ("estimation_rms", "RMS θ̂ − θ", "deg"), ("estimation_peak", "peak |θ̂ − θ|", "deg"),
)
DEGREES = {"peak_tilt", "overshoot", "rms_tilt"}
PER_STATE = {"estimation_rms", "estimation_peak"}  # lists over the state: show θ's entry

DUTY_ROWS = {"peak_force": ("peak |duty|", "1"), "rms_force": ("RMS duty", "1"),
             "effort": ("∫duty² dt", "s")}


def metrics_table(rows: dict[str, dict[str, Any]], title: str = "Metrics", *,
                  command: str = "force") -> Table:
    """One column per run: the metrics with their units, angles shown in degrees.
    ``command = "duty"`` labels the command rows as PWM duty (a motor-driven robot)."""
    table = Table(title=title, title_justify="left")
    table.add_column("metric")
    table.add_column("unit")
    for name in rows:
        table.add_column(name, justify="right")
    for key, label, unit in METRIC_ROWS:
        cells = []
        for values in rows.values():
            value = values.get(key)
            if key in PER_STATE and value is not None:
                value = math.degrees(value[2])
            if value is None:
                cells.append("—")
            elif isinstance(value, str):
                cells.append(value)
            elif isinstance(value, bool):
                cells.append("yes" if value else "no")
            elif key in DEGREES:
                cells.append(f"{math.degrees(value):.3g}")
            elif key == "saturated_fraction":
                cells.append(f"{100 * value:.3g}")
            else:
                cells.append(f"{value:.4g}")
        if command == "duty":
            label, unit = DUTY_ROWS.get(key, (label, unit))
        table.add_row(label, unit, *cells)
    return table


def timing_table(timing: dict[str, Any], *, virtual: bool = False) -> Table:
    """The runtime's timing: period, lateness percentiles, overruns, each stage's time."""
    ms, us = 1e3, 1e6
    title = (f"upright run — {timing['ticks']} ticks at {timing['rate']:g} Hz"
             + (" (virtual clock: lateness is 0 by construction)" if virtual else ""))
    table = Table(title=title, title_justify="left")
    for column in ("what", "unit", "value"):
        table.add_column(column, justify="right" if column == "value" else "left")
    rows = [("period, mean", "ms", timing["period_mean"] * ms),
            ("period, std", "ms", timing["period_std"] * ms),
            ("lateness p50", "ms", timing["lateness_p50"] * ms),
            ("lateness p90", "ms", timing["lateness_p90"] * ms),
            ("lateness p99", "ms", timing["lateness_p99"] * ms),
            ("lateness max", "ms", timing["lateness_max"] * ms),
            ("overruns (late > 1 period)", "", timing["overruns"])]
    for name, stage in timing["stages"].items():
        rows.append((f"{name}: mean / p99 / max", "µs",
                     f"{stage['mean'] * us:.0f} / {stage['p99'] * us:.0f} / "
                     f"{stage['max'] * us:.0f}"))
    if "scheduling" in timing:
        rows.append(("scheduling", "", str(timing["scheduling"])))
    for what, unit, value in rows:
        table.add_row(what, unit, value if isinstance(value, str) else f"{value:.4g}")
    return table
