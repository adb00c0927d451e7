"""``upright export``: the designed loop as C99 (and an Arduino sketch around it) or as the
JSON design record it is generated from. Same input, same bytes."""

from __future__ import annotations

from pathlib import Path

from upright._json import dumps as strict_json
from upright.config.build import DesignConfig
from upright.errors import ConfigError
from upright.export.arduino import arduino_sketch
from upright.export.c import c_sources
from upright.export.record import ESTIMATORS, design_record

__all__ = ["ESTIMATORS", "TARGETS", "design_record", "export"]

TARGETS = ("c", "arduino", "json")


def export(config: DesignConfig, target: str, out: str | Path, *, controller: str = "lqr",
           estimator: str | None = None, precision: str | None = None) -> list[Path]:
    """Write the export for ``target`` into folder ``out``; the files written."""
    if target not in TARGETS:
        raise ConfigError(f"--target {target!r}: expected one of {', '.join(TARGETS)}")
    if precision not in (None, "float", "double"):
        raise ConfigError(f"--precision {precision!r}: expected 'float' or 'double'")
    record = design_record(config, controller, estimator)
    if target == "json":
        files = {"design.json": strict_json(record, indent=2, sort_keys=True) + "\n"}
    elif target == "c":
        files = c_sources(record, precision or "double")
    else:
        assert config.tables is not None
        sources = c_sources(record, precision or "float")  # AVR's double is a float anyway
        files = {f"upright_robot/{name}": text for name, text in sources.items()}
        files["upright_robot/upright_robot.ino"] = arduino_sketch(record,
                                                                  config.tables.hardware)
    folder = Path(out)
    written = []
    try:
        for name, text in files.items():
            path = folder / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            written.append(path)
    except OSError as error:
        raise ConfigError(f"{folder}: cannot write: {error.strerror or error}") from None
    return written
