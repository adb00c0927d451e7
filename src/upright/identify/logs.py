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
    if head == MAGIC:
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
    t = columns["t"]
    if t.size < 2 or not np.all(np.isfinite(t)):
        raise ConfigError(f"{path}: the t column needs two or more finite times")
    steps = np.diff(t)
    period = float(np.median(steps))
    if not period > 0 or np.max(np.abs(steps - period)) > 0.1 * period:
        worst = float(steps[np.argmax(np.abs(steps - period))])
        raise ConfigError(f"{path}: t is not evenly spaced (a step of {worst:.6g} s against "
                          f"the median {period:.6g} s): expected one row a loop period, no "
                          "gaps")
    return columns, 1.0 / period


def _csv(path: Path) -> dict[str, FloatArray]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"{path}: cannot read: {error}") from None
    lines = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    if len(lines) < 2:
        raise ConfigError(f"{path}: expected a header line and rows of samples")
    names = [name.strip() for name in lines[0].split(",")]
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != len(names):
            raise ConfigError(f"{path}: line {number} has {len(cells)} values: expected "
                              f"{len(names)}, one for each of {', '.join(names)}")
        try:
            rows.append([float(cell) for cell in cells])
        except ValueError:
            raise ConfigError(f"{path}: line {number} = {line!r}: expected numbers") from None
    table = np.array(rows, dtype=np.float64)
    return {name: table[:, i].copy() for i, name in enumerate(names)}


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
