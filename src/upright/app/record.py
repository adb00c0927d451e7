"""``upright record --port PORT --out log.csv``: the exported sketch's telemetry, read from the
serial port (pyserial, the ``serial`` extra) into the documented CSV that ``upright identify``
reads.

The sketch prints a header line (``t,`` and the column names) when it starts, then a row every
few ticks, each ending in NMEA's check ``*HH`` (the XOR of the bytes before the ``*``).
Whatever comes before the header (a boot message, half a line) is skipped; a row whose check
fails or that does not have one number a column is counted and left out (a byte lost on the
wire); the rows are kept as their text says, each number as printed. It stops after
``--lines`` rows or ``--duration`` seconds, or at Ctrl-C, and writes the file in one move; a
port that goes away (a cable pulled), SIGTERM and SIGHUP also end it with what was read
written, the result saying how it ended (exit 1 for the port, 128 + the signal for a signal).

With ``--experiment wheels`` it also drives the experiment: from the header on, every 20 ms it
sends the sketch a line ``duty D`` of SysId's ramps and steps
(:func:`~upright.sim.experiments.quasistatic_and_dynamic`), which opens the sketch's loop, and
it stops half a second after the script's end (the sketch's motors stop 0.5 s after the last
line). With ``--experiment balance`` it sends ``balance 0.15 0.01`` for the experiment's 15 s
(the sketch drives at 0.15 m/s and adds its ±0.01 duty excitation), then ``balance 0 0``.

The experiment's time is the robot's: the ``t`` of the rows it sends, from its first row, not
the host's clock — so a host slowed by other work (a laptop compiling, a Raspberry Pi's
SD card) sends the script as the robot lives it, and a recording is the same whatever the
host did meanwhile. Rows that stop coming for :data:`ROW_WAIT` seconds end it (exit 1).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from typing import Any

from upright._json import dumps as strict_json
from upright._outputs import acknowledge_interrupt
from upright.app.parser import EXIT_FAILED, EXIT_OK
from upright.errors import ConfigError
from upright.export.arduino import telemetry_row

__all__ = ["TelemetryStream", "record"]

HEADER_WAIT = 10.0  # s to wait for the header before saying there is none
SEND_EVERY = 0.02  # s between the experiment's duty lines (the sketch stops after 0.5 s of none)
ROW_WAIT = 2.0  # s of the host's clock without a row that end an experiment: the robot is gone


def _corners() -> Any:
    """The wheels experiment's script: (time, duty) corners."""
    from upright.sim.experiments import quasistatic_and_dynamic

    return quasistatic_and_dynamic()


class TelemetryStream:
    """What the port has sent so far: the header's names, the rows that passed their check,
    how many did not, and the robot's clock (its first row's t is the script's 0)."""

    def __init__(self) -> None:
        self.names: list[str] | None = None
        self.rows: list[list[float]] = []
        self.malformed = 0
        self.pending = b""
        self.first: float | None = None
        self.latest = 0.0  # the robot's time, from its first row (s)
        self.last_row = time.monotonic()  # the host's time a row (or the header) last came

    def feed(self, chunk: bytes) -> None:
        """The bytes read: complete lines parsed, the rest kept for the next chunk."""
        self.pending += chunk
        *lines, self.pending = self.pending.split(b"\n")
        for raw in lines:
            text = raw.decode("ascii", errors="replace").strip()
            if self.names is None:
                if text.startswith("t,"):
                    self.names = [name.strip() for name in text.split(",")]
                    self.last_row = time.monotonic()
                continue
            values = telemetry_row(text, len(self.names))
            if values is None:
                self.malformed += 1
                continue
            self.rows.append(values)
            self.last_row = time.monotonic()
            if self.first is None:
                self.first = values[0]
            self.latest = max(self.latest, values[0] - self.first)


def _script(args: argparse.Namespace) -> tuple[Any, Any] | None:
    """The experiment's script (its times and duties; the balancing one's times), or None."""
    import numpy as np

    experiment = getattr(args, "experiment", None)
    if experiment == "wheels":
        corners = np.array(_corners())
        return corners[:, 0], corners[:, 1]
    if experiment == "balance":
        from upright.identify.balance import EXPERIMENT

        return np.array([0.0, EXPERIMENT["seconds"]]), None
    return None


def _read(args: argparse.Namespace, port: Any, serial: Any, stream: TelemetryStream,
          script: tuple[Any, Any] | None) -> tuple[str, int]:
    """Read the port into ``stream`` (sending the script's lines on the robot's clock) until
    it ends; how it ended and the exit code that makes."""
    start = time.monotonic()
    sent = -math.inf  # the robot's time the last line was sent at
    while True:
        now = time.monotonic() - start
        if args.duration is not None and now >= args.duration:
            return f"--duration {args.duration:g} s", EXIT_OK
        if script is not None and stream.names is not None:
            if stream.latest > script[0][-1] + 0.5:  # the script is done, and its rest
                return "the experiment's script ended", EXIT_OK
            if time.monotonic() - stream.last_row > ROW_WAIT:
                return (f"no row from the robot for {ROW_WAIT:g} s during the experiment",
                        EXIT_FAILED)
            if stream.latest - sent >= SEND_EVERY:  # on the robot's clock
                port.write(_line(script, stream.latest).encode())
                sent = stream.latest
        if stream.names is None and now >= HEADER_WAIT:
            raise ConfigError(f"--port {args.port}: no telemetry header in {HEADER_WAIT:g} s: "
                              "expected a line 't,...' (is the sketch exported with "
                              "--telemetry-rate > 0, and the baud rate its?)")
        try:
            # what has come, at once (or one byte, waiting up to the timeout): pyserial's
            # read(n) would wait for n, holding rows back a tenth of a second
            chunk = port.read(max(1, min(port.in_waiting, 65536)))
        except (serial.SerialException, OSError) as error:  # a cable pulled
            if stream.names is None or not stream.rows:
                raise ConfigError(f"--port {args.port}: {error}") from None
            return f"the port went away ({error})", EXIT_FAILED
        stream.feed(chunk)
        if args.lines is not None and len(stream.rows) >= args.lines:
            del stream.rows[args.lines:]
            return f"--lines {args.lines}", EXIT_OK


def record(args: argparse.Namespace, detail: Any) -> int:
    """Read the port into ``args.out``; the exit code."""
    import numpy as np

    from upright.drivers._extras import require
    from upright.identify.logs import write_samples

    if args.lines is not None and args.lines < 1:
        raise ConfigError(f"--lines {args.lines}: expected a number of rows >= 1")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration {args.duration}: expected a number of seconds > 0")
    serial = require("serial", "serial link", extra="serial", package="pyserial")
    script = _script(args)
    try:
        port = serial.Serial(args.port, args.baud, timeout=0.01 if script else 0.1)
    except (serial.SerialException, OSError, ValueError) as error:
        raise ConfigError(f"--port {args.port}: cannot open it: {error}") from None
    stream = TelemetryStream()
    try:
        with port:
            ended, code = _read(args, port, serial, stream, script)
    except KeyboardInterrupt:  # Ctrl-C (the documented stop), SIGTERM or SIGHUP
        number = acknowledge_interrupt()  # handled here: what was read is written
        if number == signal.SIGINT:  # the documented stop
            ended, code = "interrupted (Ctrl-C)", EXIT_OK
        else:
            ended, code = f"stopped by {signal.Signals(number).name}", 128 + number
        detail(f"{ended}: writing what was read")
    names, rows, malformed = stream.names, stream.rows, stream.malformed
    if names is None or not rows:
        raise ConfigError(f"--port {args.port}: " + ("no telemetry header" if names is None
                                                     else "a header but no rows") +
                          " before it ended")
    table = np.array(rows)
    columns = {name: table[:, i] for i, name in enumerate(names)}
    write_samples(args.out, columns, comment=f"upright record --port {args.port}: "
                                             f"{len(rows)} rows, {malformed} malformed left out")
    result = {"port": args.port, "out": args.out, "rows": len(rows), "malformed": malformed,
              "columns": names, "ended": ended}
    if args.json:
        print(strict_json(result))
    else:
        print(f"  wrote {args.out}: {len(rows)} rows of {', '.join(names)}"
              + (f" ({malformed} malformed lines left out)" if malformed else "")
              + f"; {ended}")
    if code == EXIT_FAILED:
        print(f"upright: the recording ended early: {ended}", file=sys.stderr)
    return code


def _line(script: tuple[Any, Any], t: float) -> str:
    """The experiment's line at t: the wheels' duty, or the balancing experiment's speed and
    excitation (0 0 after its end: it stops where it is)."""
    import numpy as np

    times, duties = script
    if duties is not None:
        return f"duty {float(np.interp(t, times, duties)):.4f}\n"
    from upright.identify.balance import EXPERIMENT

    if t > times[-1]:
        return "balance 0 0\n"
    return f"balance {EXPERIMENT['speed']:g} {EXPERIMENT['amplitude']:g}\n"
