"""``upright export``: the designed loop as C99 (and an Arduino sketch around it) or as the
JSON design record it is generated from. Same input, same bytes."""

from __future__ import annotations

import json
from pathlib import Path

from upright._json import dumps as strict_json
from upright._outputs import staged
from upright.config.boards import BOARDS, Board, Wiring, arduino_wiring
from upright.config.build import DesignConfig
from upright.config.tables import wheel_counts
from upright.errors import ConfigError, ParameterError
from upright.export.arduino import (
    BAUD,
    COMMAND_C,
    COMMAND_H,
    EXPERIMENT_C,
    EXPERIMENT_H,
    TELEMETRY_C,
    TELEMETRY_H,
    TELEMETRY_RATE,
    arduino_sketch,
)
from upright.export.c import c_sources
from upright.export.c_drive import drive_sources
from upright.export.record import ESTIMATORS, design_record

__all__ = ["ESTIMATORS", "TARGETS", "design_record", "export"]

TARGETS = ("c", "arduino", "json")


def export(config: DesignConfig, target: str, out: str | Path, *, controller: str = "lqr",
           estimator: str | None = None, precision: str | None = None,
           telemetry_rate: float = TELEMETRY_RATE, baud: int = BAUD,
           board: str | None = None, retune: bool = False) -> list[Path]:
    """Write the export for ``target`` into folder ``out``; the files written. ``board``
    (the Arduino's, default ``[arduino] board``, else the Uno) sets the sketch's pins.
    ``retune``: the two-wheeler's loop takes new state-feedback gains while it runs
    (``up_retune``; the sketch reads them from a ``gains K1 K2 K3 K4`` line)."""
    if target not in TARGETS:
        raise ConfigError(f"--target {target!r}: expected one of {', '.join(TARGETS)}")
    if precision not in (None, "float", "double"):
        raise ConfigError(f"--precision {precision!r}: expected 'float' or 'double'")
    estimator = exported_estimator(config, target, estimator)
    record = design_record(config, controller, estimator)
    if retune and (target == "json" or record["robot"] == "DiffDriveRobot"):
        raise ConfigError("--retune: the two-wheeler's C and sketch take new gains; "
                          + ("the JSON record is no loop" if target == "json" else
                             "the robot that turns has twelve, more than a serial line's "
                             "buffer holds"))
    if target == "json":
        files = {"design.json": strict_json(record, indent=2, sort_keys=True) + "\n"}
    elif target == "c":
        if record["robot"] == "DiffDriveRobot":
            files = drive_sources(record, precision or "double")
        else:
            files = c_sources(record, precision or "double", retune=retune)
    else:
        assert config.tables is not None
        turning = record["robot"] == "DiffDriveRobot"
        sources = (drive_sources(record, precision or "float") if turning  # AVR's double
                   else c_sources(record, precision or "float", retune=retune))  # is a float
        if turning:  # its serial commands' parser, host-testable C
            sources = {**sources, "upright_command.h": COMMAND_H,
                       "upright_command.c": COMMAND_C}
        sources = {**sources, "upright_telemetry.h": TELEMETRY_H,  # its telemetry's format
                   "upright_telemetry.c": TELEMETRY_C,  # and the experiments' duty lines
                   "upright_experiment.h": EXPERIMENT_H, "upright_experiment.c": EXPERIMENT_C}
        sensors = config.tables.sensors
        sources = {**sources, **arduino_sketch(
            record, config.tables.hardware, telemetry_rate=telemetry_rate, baud=baud,
            imu=None if sensors is None else sensors.imu, wiring=sketch_wiring(config, board),
            counts=wheel_counts(config.tables),
            sensor_timeout=config.tables.runtime.sensor_timeout)}
        files = {f"upright_robot/{name}": text for name, text in sources.items()}
    folder = Path(out)
    manifest = folder / MANIFEST
    earlier = _manifest(manifest)
    with staged(out) as stage:
        for name, text in files.items():
            path = stage.path / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
        (stage.path / MANIFEST).write_text(strict_json(sorted(files), indent=1) + "\n")
    for name in sorted(set(earlier) - set(files)):  # another export's files, not these
        old = _inside(folder, name)
        if old is not None:
            old.unlink(missing_ok=True)
            _prune(folder, old.parent)
    return [folder / name for name in files]


def _inside(folder: Path, name: str) -> Path | None:
    """``folder/name`` if it is a regular file inside ``folder`` reached through no link (a
    manifest entry ``sub/x.c`` with ``sub -> ../elsewhere`` would otherwise delete a file
    outside it): None for anything else, which is left where it is."""
    path = folder / name
    here = folder
    try:
        for part in Path(name).parts:
            here = here / part
            if here.is_symlink():
                return None
        inside = path.resolve(strict=True).is_relative_to(folder.resolve(strict=True))
    except (OSError, ValueError):  # a name too long for the system, a NUL in it: not ours
        return None
    return path if inside and path.is_file() else None


def exported_estimator(config: DesignConfig, target: str, estimator: str | None) -> str | None:
    """The estimator an export writes: ``estimator``, else the config's; for the EKF the
    Kalman filter on its linearisation, and on an Arduino its steady-state form (the full
    filter's covariance takes 3.7 periods at 100 Hz on an Uno and fills its SRAM:
    ``upright pil``'s table in docs/robot.md)."""
    if estimator is not None or config.tables is None:
        return estimator
    if config.tables.estimator.kind == "ekf" and target == "arduino":
        return "steady_kalman"
    return None


def sketch_wiring(config: DesignConfig, board: str | None = None) -> Wiring:
    """The sketch's wiring: ``[arduino]``'s, on ``board`` if given (``--board``)."""
    tables = config.tables
    table = tables.arduino if tables is not None else None
    full = tables.battery.voltage if tables is not None and tables.battery is not None else None
    try:
        return arduino_wiring(table, full, board_name=board)
    except ParameterError as error:
        if board is not None and "arduino.board" in str(error):
            raise ConfigError(f"--board {board!r}: expected one of {', '.join(BOARDS)}"
                              ) from None
        raise ConfigError(str(error)) from None


def sketch_notes(config: DesignConfig, board: str | None = None,
                 estimator_kind: str | None = None) -> list[str]:
    """What the exported sketch does other than the design assumed, one line each: an
    encoder decoded on fewer edges than ``[sensors.encoder] decoding`` (the simulator's
    resolution), a loop that ``upright pil`` measured too slow for the rate on this board
    (``estimator_kind``: the exported estimator), a battery not measured."""
    pins = sketch_wiring(config, board)
    tables = config.tables
    notes = []
    encoder = tables.sensors.encoder if tables is not None and tables.sensors else None
    if encoder is not None and encoder.decoding > pins.decoding:
        notes.append(f"the {pins.board.title}'s sketch counts {pins.decoding} edges a quadrature "
                     f"cycle (channel A on an interrupt pin, B not), the design simulated "
                     f"{encoder.decoding} ([sensors.encoder] decoding): set decoding = "
                     f"{pins.decoding} to check the design at the coarser step")
    if tables is not None and config.scenario is not None and estimator_kind is not None:
        estimator = estimator_kind
        fit = measured_fit(pins.board, config.scenario.rate,
                           "steady_kalman" if estimator in ("ekf", "complementary", "raw")
                           else estimator)
        if fit is not None:
            notes.append(fit)
    if pins.battery_divider == 0:
        volts = tables.battery.voltage if tables is not None and tables.battery else None
        notes.append("the battery is not measured ([arduino] battery_divider = 0): the loop "
                     + (f"believes {volts:g} V throughout; as the battery drains the duty "
                        "gives less torque than designed" if volts is not None else
                        "assumes the design's supply throughout"))
    return notes


def measured_fit(board: Board, rate: float, estimator: str) -> str | None:
    """What ``upright pil`` measured for ``estimator`` on an AVR at 16 MHz (the package's
    copy of benchmarks/results/pil_costs.json): a note when the measured loop at the nearest
    rate would not fit this rate's period (None when it fits with a fifth to spare, or
    nothing was measured)."""
    path = Path(__file__).resolve().parents[1] / "pil" / "costs.json"
    try:
        rows = [r for r in json.loads(path.read_text())["rows"] if r["estimator"] == estimator]
    except (OSError, ValueError, KeyError):
        return None
    if not rows or board.f_cpu != 16_000_000:
        return None
    nearest = min(rows, key=lambda r: abs(r["rate_hz"] - rate))
    period = board.f_cpu / rate
    worst = max(nearest["loop_max"], nearest["step_max"])
    if worst <= 0.8 * period and nearest["fits"]:
        return None
    share = 100 * worst / period
    return (f"the {estimator} loop measured {worst:,.0f} cycles at worst on a simulated "
            f"ATmega at {nearest['rate_hz']:g} Hz (docs/robot.md): {share:.0f}% of this "
            f"rate's {rate:g} Hz period" + (" — it will not keep time; a lighter estimator or "
                                            "a lower rate" if share > 100 else
                                            ", little to spare") +
            "; `upright pil` measures yours")


MANIFEST = ".upright-export.json"
"""The files an export wrote, so that the next export into the folder replaces it whole."""


def _manifest(path: Path) -> list[str]:
    try:
        names = json.loads(path.read_text())
    except (OSError, ValueError):
        return []
    safe = [n for n in names if isinstance(n, str) and not Path(n).is_absolute()
            and ".." not in Path(n).parts] if isinstance(names, list) else []
    return safe


def _prune(folder: Path, directory: Path) -> None:
    """Remove folders the old export left empty (up to ``folder``)."""
    while directory != folder and directory.is_dir() and not any(directory.iterdir()):
        directory.rmdir()
        directory = directory.parent
