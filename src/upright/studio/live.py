"""The live view's plumbing, without a browser: a running loop followed through its telemetry
log (:class:`~upright.runtime.telemetry.LogFollower`), the last seconds of it kept in a ring of
fixed size (so a page left open for hours holds constant memory), ``upright run --sim`` started
and stopped, and the drive pad's commands sent as ``upright run --udp`` reads them."""

from __future__ import annotations

import json
import math
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from upright.errors import ConfigError
from upright.runtime.telemetry import LogFollower

__all__ = ["LiveRun", "Pad", "Ring", "SerialFollower"]

WINDOW = 10.0  # s of telemetry the plots show
SHOWN = ("t", "x_hat[0]", "x_hat[1]", "x_hat[2]", "x_hat[3]", "x_hat[4]", "u_applied[0]",
         "u_applied[1]", "u_cmd[0]", "battery", "r[speed]", "r[yaw_rate]")


class Ring:
    """The last ``size`` rows of chosen columns, in a buffer allocated once."""

    def __init__(self, columns: list[str], size: int) -> None:
        self.columns = columns
        self._data = np.full((size, len(columns)), np.nan)
        self._n = 0
        self.total = 0

    def push(self, rows: Any) -> None:
        rows = np.asarray(rows, float)
        size = self._data.shape[0]
        rows = rows[-size:]
        k = len(rows)
        if k == 0:
            return
        end = (self._n + k) % size
        if self._n + k <= size:
            self._data[self._n:self._n + k] = rows
        else:
            first = size - self._n
            self._data[self._n:] = rows[:first]
            self._data[:k - first] = rows[first:]
        self._n = end
        self.total += k

    def view(self) -> Any:
        """The rows held, oldest first."""
        if self.total < self._data.shape[0]:
            return self._data[:self.total]
        return np.roll(self._data, -self._n, axis=0)


SKETCH_NAMES = {"gyro": "x_hat[3]", "duty": "u_applied[0]", "duty_left": "u_applied[0]",
                "duty_right": "u_applied[1]", "battery": "battery"}
"""The sketch's telemetry columns as the live view's."""


class SerialFollower:
    """The exported sketch's telemetry, read from its serial port as ``upright record`` reads
    it (:class:`upright.app.record.TelemetryStream`: the header, then rows whose NMEA check
    passes), presented as a log being written: the tilt the accelerometer gives
    (atan2(a_fwd, a_up), what :class:`~upright.estimate.filters.RawTilt` reads), the gyro's
    rate, the duties and the battery. pyserial: the ``serial`` extra."""

    def __init__(self, port: str, baud: int = 115200) -> None:
        from upright.app.record import TelemetryStream
        from upright.drivers._extras import require
        from upright.export.arduino import BAUDS, TELEMETRY_RATE

        if baud not in BAUDS:
            raise ConfigError(f"baud {baud}: expected one of {', '.join(map(str, BAUDS))}")
        serial = require("serial", "serial port", extra="serial", package="pyserial")
        self._serial = serial
        try:
            self._port = serial.Serial(port, baud, timeout=0)
        except (serial.SerialException, OSError) as error:
            raise ConfigError(f"port {port}: {error}") from None
        self.path = port
        self.stream = TelemetryStream()
        self.rate = TELEMETRY_RATE  # the sketch's default; the ring holds 10 s of it
        self.meta: dict[str, Any] | None = None
        self.columns: list[str] = []
        self.ended: dict[str, Any] | None = None
        self._where: dict[str, int] = {}

    def poll(self) -> tuple[Any, list[dict[str, Any]]]:
        width = max(len(self.columns), 1)
        if self.ended is None:
            try:
                waiting = self._port.in_waiting
                if waiting:
                    self.stream.feed(self._port.read(waiting))
            except (self._serial.SerialException, OSError) as error:  # a cable pulled
                self.ended = {"kind": "end", "reason": f"the port went away ({error})"}
        names = self.stream.names
        if names is None:
            return np.zeros((0, width)), []
        if self.meta is None:
            self._where = {name: i for i, name in enumerate(names)}
            shown = ["t", *(["x_hat[2]"] if {"accel_fwd", "accel_up"} <= set(names) else []),
                     *[SKETCH_NAMES[n] for n in names if n in SKETCH_NAMES]]
            self.columns = list(dict.fromkeys(shown))
            self.meta = {"rate": self.rate, "columns": self.columns, "port": self.path}
        rows, self.stream.rows = self.stream.rows, []
        if not rows:
            return np.zeros((0, len(self.columns))), []
        raw = np.asarray(rows, float)
        out = np.full((len(raw), len(self.columns)), np.nan)
        where = self._where
        for j, column in enumerate(self.columns):
            if column == "t":
                out[:, j] = raw[:, where["t"]]
            elif column == "x_hat[2]":
                out[:, j] = np.arctan2(raw[:, where["accel_fwd"]], raw[:, where["accel_up"]])
            else:
                name = next(n for n, c in SKETCH_NAMES.items() if c == column and n in where)
                out[:, j] = raw[:, where[name]]
        return out, []

    def send(self, line: bytes) -> None:
        """A line to the sketch (its ``gains`` line)."""
        try:
            self._port.write(line)
        except (self._serial.SerialException, OSError) as error:
            raise ConfigError(f"port {self.path}: {error}") from None

    def close(self) -> None:
        self._port.close()


class LiveRun:
    """Follow ``log`` (a run writing it), or start ``upright run CONFIG --sim --udp 0`` writing
    one: :meth:`poll` takes what arrived, :meth:`series` gives the plots' columns."""

    def __init__(self, log: str | Path, process: subprocess.Popen[str] | None = None,
                 udp_port: int | None = None, follower: Any = None) -> None:
        self.follower = LogFollower(log) if follower is None else follower
        self.process = process
        self.udp_port = udp_port
        self.ring: Ring | None = None
        self.pose = np.zeros(3)  # X, Y (m), heading (rad): dead-reckoned from the estimate
        self._last_t: float | None = None
        self.rows = 0
        self.events: list[dict[str, Any]] = []  # the run's events (the last 50)
        self.config_text: str | None = None  # the config a started run runs

    @classmethod
    def start(cls, config_text: str, *, virtual: bool = False, duration: float | None = None,
              folder: str | Path | None = None) -> LiveRun:
        """Write the config to a folder of its own and start ``upright run --sim`` on it,
        its commands from UDP (a port the system picks: read from the run's first line)."""
        where = Path(tempfile.mkdtemp(prefix="upright-studio-", dir=folder))
        config = where / "studio.toml"
        config.write_text(config_text, encoding="utf-8")
        log = where / "studio.uplog"
        command = [sys.executable, "-m", "upright_cli", "run", str(config), "--sim",
                   "--udp", "0", "--log", str(log)]
        if virtual:
            command.append("--virtual")
        if duration is not None:
            command += ["--duration", f"{duration:g}"]
        # its output to files (a pipe nobody drains stops a long run when it fills)
        out = open(where / "run.out", "w")  # noqa: SIM115 - the child holds them
        err = open(where / "run.err", "w")  # noqa: SIM115
        process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                   text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        out.close()
        err.close()
        port = None
        deadline = time.monotonic() + 180.0  # a first run may compile its kernels
        while port is None and time.monotonic() < deadline:
            text = (where / "run.err").read_text(encoding="utf-8", errors="replace")
            found = re.search(r"udp://127\.0\.0\.1:(\d+)", text)
            if found:
                port = int(found.group(1))
            elif process.poll() is not None:
                line = text.strip().splitlines()[-1] if text.strip() else "no output"
                raise ConfigError("upright run --sim stopped: "
                                  + line.removeprefix("upright: error: "))
            else:
                time.sleep(0.05)
        if port is None:
            process.kill()
            raise ConfigError("upright run --sim did not start (no UDP port announced)")
        started = cls(log, process, port)
        started.config_text = config_text
        return started

    def poll(self) -> int:
        """Read what the log gained; the number of rows."""
        rows, events = self.follower.poll()
        self.events = [*self.events, *events][-50:]
        if self.ring is None and self.follower.meta is not None:
            rate = float(self.follower.meta.get("rate", 100.0))
            shown = [c for c in SHOWN if c in self.follower.columns]
            shown += [c for c in self.follower.columns if c.startswith("innovation[")]
            self.ring = Ring(shown, int(WINDOW * rate))
        if self.ring is None or not len(rows):
            return 0
        index = [self.follower.columns.index(c) for c in self.ring.columns]
        self.ring.push(rows[:, index])
        self._dead_reckon(rows)
        self.rows += len(rows)
        return len(rows)

    def _dead_reckon(self, rows: Any) -> None:
        cols = self.follower.columns
        if "x_hat[4]" not in cols:
            return
        t, v, psi = (rows[:, cols.index(c)] for c in ("t", "x_hat[1]", "x_hat[4]"))
        last = t[0] if self._last_t is None else self._last_t
        dt = np.diff(np.concatenate([[last], t]))
        self.pose[0] += float(np.sum(v * np.cos(psi) * dt))
        self.pose[1] += float(np.sum(v * np.sin(psi) * dt))
        self.pose[2] = float(psi[-1])
        self._last_t = float(t[-1])

    def series(self, points: int = 400) -> dict[str, list[float | None]]:
        """The window's columns, thinned to about ``points`` rows."""
        if self.ring is None:
            return {}
        data = self.ring.view()
        step = max(1, len(data) // points)
        data = data[::step]
        return {c: [float(v) if math.isfinite(v) else None for v in data[:, i]]
                for i, c in enumerate(self.ring.columns)}

    @classmethod
    def serial(cls, port: str, baud: int = 115200) -> LiveRun:
        """Follow the exported sketch's serial telemetry (:class:`SerialFollower`)."""
        return cls(port, follower=SerialFollower(port, baud))

    @property
    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def stop(self) -> None:
        close = getattr(self.follower, "close", None)
        if close is not None:
            close()
        if self.running:
            assert self.process is not None
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()


class Pad:
    """The drive pad: ``{"speed": v, "yaw_rate": w}`` datagrams to ``upright run --udp``."""

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.address = (host, port)
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sent = 0

    def send(self, speed: float, yaw_rate: float) -> None:
        message = json.dumps({"speed": float(speed), "yaw_rate": float(yaw_rate)})
        self._socket.sendto(message.encode(), self.address)
        self.sent += 1

    def send_gains(self, K: Any, ramp: float = 0.5) -> None:
        """New gains for the running loop, reached over ``ramp`` s
        (:func:`upright.runtime.commands.parse_gains`)."""
        message = json.dumps({"gains": np.asarray(K, float).tolist(), "ramp": float(ramp)})
        self._socket.sendto(message.encode(), self.address)

    def close(self) -> None:
        self._socket.close()
