"""The logs the identifier reads: the runtime's telemetry (``upright run --log``) or a CSV that
anything can write.

The CSV: a header line naming the columns, then one row a sample, comma-separated:

- ``t`` — time (s), increasing, evenly spaced (the loop's period; a gap or a jitter beyond 10%
  of the period is refused: an Allan deviation needs a uniform rate);
- ``accel_fwd``, ``accel_up`` — specific force along the body's forward and up axes (m/s²;
  at rest upright: 0 and +g);
- ``gyro`` — the pitch rate (rad/s, positive as θ grows: the body leaning towards −x);
- optionally ``gyro_z`` (rad/s, counter-clockwise seen from above), ``encoder`` or
  ``encoder_left``/``encoder_right`` (rad: the wheel's rotation relative to the body, positive
  as the robot drives towards +x), ``duty`` or ``duty_left``/``duty_right`` (the PWM duty
  commanded, in [−1, 1], positive driving towards +x) and ``battery`` (V, at its terminals) —
  columns the experiment does not use are ignored.

The runtime's telemetry names its channels ``y[gyro]`` and so on and its duties
``u_applied[j]``: they are read as the CSV's names (one duty: ``duty``; two: ``duty_left``,
``duty_right``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from upright._checks import FloatArray
from upright._lines import numbered_lines
from upright.errors import ConfigError

__all__ = ["IMU_CHANNELS", "read_samples", "write_samples"]

IMU_CHANNELS = ("accel_fwd", "accel_up", "gyro", "gyro_z")


def read_samples(path: str | Path) -> tuple[dict[str, FloatArray], float]:
    """The columns of a log by name, and its sample rate (Hz). Errors name the file."""
    from upright.runtime.telemetry import MAGIC, read_log

    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as error:
        raise ConfigError(f"{path}: cannot read: {error.strerror or error}") from None
    csv = head != MAGIC
    if not csv:
        log = read_log(path)
        columns = {name[2:-1] if name.startswith("y[") else name: values
                   for name, values in log.data.items()}
        duties = sorted(name for name in columns if name.startswith("u_applied["))
        names = ["duty"] if len(duties) == 1 else ["duty_left", "duty_right"]
        columns.update(zip(names, (columns[d] for d in duties), strict=False))
    else:
        columns = _csv(path)
    if "t" not in columns:
        raise ConfigError(f"{path}: no 't' column (s): expected a header naming t and the "
                          "channels (accel_fwd, accel_up, gyro, ...)")
    _physical(path, columns)
    _finite(path, columns, csv=csv)
    t = columns["t"]
    if t.size < 2:
        raise ConfigError(f"{path}: the t column needs two or more finite times")
    steps = np.diff(t)
    if not np.all(steps > 0):
        k = int(np.argmax(~(steps > 0)))
        where = _where(path, k + 1, csv)
        raise ConfigError(f"{path}: t goes from {t[k]:.6g} s to {t[k + 1]:.6g} s at {where}: "
                          "expected increasing times (one row a loop period, oldest first)")
    period = float(np.median(steps))
    if not period > 0 or np.max(np.abs(steps - period)) > 0.1 * period:
        worst = float(steps[np.argmax(np.abs(steps - period))])
        raise ConfigError(f"{path}: t is not evenly spaced (a step of {worst:.6g} s against "
                          f"the median {period:.6g} s): expected one row a loop period, no "
                          "gaps")
    return columns, 1.0 / period


MAX_ROWS = 20_000_000
"""Rows a log may hold (28 hours at 200 Hz; 800 MB of numbers at five channels)."""

CHUNK = 65_536


LARGEST = {"accel_fwd": (2000.0, "m/s²", "200 g, beyond any MEMS accelerometer's range"),
           "accel_up": (2000.0, "m/s²", "200 g, beyond any MEMS accelerometer's range"),
           "gyro": (100.0, "rad/s", "5,700 °/s, beyond any MEMS gyro's range: °/s?"),
           "gyro_z": (100.0, "rad/s", "5,700 °/s, beyond any MEMS gyro's range: °/s?"),
           "battery": (1000.0, "V", "no battery a robot carries")}
"""The largest magnitude a reading can have, by channel, and why: a log beyond it is in other
units or damaged (a reading of 1e300 overflowed the fits into an internal error)."""
ANY_LARGEST = 1e9


def _physical(path: Path, columns: dict[str, FloatArray]) -> None:
    """Refuse a reading no real sensor gives, naming the column, the row and the value."""
    for name, values in columns.items():
        largest, unit, why = LARGEST.get(name, (ANY_LARGEST, "", "a number too large to be "
                                                "a measurement"))
        finite = np.where(np.isfinite(values), np.abs(values), 0.0)
        if finite.size and float(finite.max()) > largest:
            row = int(np.argmax(finite))
            raise ConfigError(f"{path}: {name} = {values[row]:.6g} at sample {row + 1}: "
                              f"expected at most {largest:g} {unit} in magnitude "
                              f"({why})".replace("  ", " "))


SAMPLE_COLUMNS = ("t", *IMU_CHANNELS, "encoder", "encoder_left", "encoder_right", "duty",
                  "duty_left", "duty_right", "battery")
"""The columns an experiment reads: each must hold a number in every row."""


def _finite(path: Path, columns: dict[str, FloatArray], *, csv: bool) -> None:
    """Refuse a missing or non-finite reading in a column the fits read, naming the column
    and where it is (the CSV's line, the log's sample); a column with no reading at all is
    dropped, as if the log did not have it."""
    for name in SAMPLE_COLUMNS:
        values = columns.get(name)
        if values is None or np.all(np.isfinite(values)):
            continue
        if name != "t" and not np.any(np.isfinite(values)):  # never read (the runtime's log
            del columns[name]  # of a robot without a battery monitor): as if absent
            continue
        k = int(np.argmax(~np.isfinite(values)))
        count = int(np.count_nonzero(~np.isfinite(values)))
        raise ConfigError(f"{path}: {name} = {float(values[k])!r} at {_where(path, k, csv)} "
                          f"({count:,} such in all): expected a finite reading in every row "
                          "(drop the rows with missing ones, or take another log)")


def _where(path: Path, row: int, csv: bool) -> str:
    """``line N`` of the CSV for data row ``row`` (from 0), or ``sample N`` of a log."""
    if not csv:
        return f"sample {row + 1}"
    seen = -1  # the header is not a row
    for number, line in numbered_lines(path, max_lines=MAX_ROWS + 1000):
        if not line.strip() or line.startswith("#"):
            continue
        if seen == row:
            return f"line {number}"
        seen += 1
    return f"row {row + 1}"


def _csv(path: Path) -> dict[str, FloatArray]:
    """The CSV's columns, read as it streams (memory: the numbers, 8 bytes each, and one chunk
    of Python floats; it held every line as text and every row as a list, 11x the file)."""
    names: list[str] | None = None
    chunks: list[FloatArray] = []
    chunk: FloatArray | None = None
    filled = 0
    for number, line in numbered_lines(path, max_lines=MAX_ROWS + 1000):
        if not line.strip() or line.startswith("#"):
            continue
        if names is None:
            names = [name.strip() for name in line.split(",")]
            chunk = np.empty((CHUNK, len(names)))
            continue
        assert chunk is not None
        cells = line.split(",")
        if len(cells) != len(names):
            raise ConfigError(f"{path}: line {number} has {len(cells)} values: expected "
                              f"{len(names)}, one for each of {', '.join(names)}")
        try:
            chunk[filled] = [float(cell) for cell in cells]
        except ValueError:
            raise ConfigError(f"{path}: line {number} = {line!r}: expected numbers") from None
        filled += 1
        if filled == CHUNK:
            chunks.append(chunk)
            if len(chunks) * CHUNK > MAX_ROWS:
                raise ConfigError(f"{path}: more than {MAX_ROWS:,} rows: expected at most "
                                  "that many (split the log)")
            chunk, filled = np.empty((CHUNK, len(names))), 0
    if names is None or (not chunks and filled == 0):
        raise ConfigError(f"{path}: expected a header line and rows of samples")
    assert chunk is not None
    chunks.append(chunk[:filled])
    table = np.concatenate(chunks)
    del chunks, chunk
    by_column = np.ascontiguousarray(table.T)  # each column contiguous, one copy in all
    del table
    return {name: by_column[i] for i, name in enumerate(names)}


def write_samples(path: str | Path, columns: dict[str, FloatArray], *, comment: str = ""
                  ) -> None:
    """Write ``columns`` as the documented CSV (a header, then one row a sample, each number
    as Python's repr: it reads back bit for bit), in one move."""
    from upright._outputs import staged_file

    names = list(columns)
    table = np.column_stack([np.asarray(columns[n], dtype=np.float64) for n in names])
    lines = [f"# {line}" for line in comment.splitlines()] + [",".join(names)]
    lines += [",".join(repr(float(v)) for v in row) for row in table]
    with staged_file(Path(path), "--log") as temporary:
        temporary.write_text("\n".join(lines) + "\n", encoding="utf-8")
