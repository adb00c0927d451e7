"""The runtime's telemetry log: written as it goes, readable after a crash.

Layout: a header (``UPRIGHT-LOG 1``, then the length and the JSON of the meta: columns, rate,
channels, robot), then blocks. A block is a kind (``D`` rows of float64, ``E`` one JSON event),
its payload's length and CRC-32, then the payload. A data block is written and flushed to the
disk (``fsync``) every ``block_rows`` rows, and an event at once, so a process killed mid-write
loses at most the rows since the last block: :func:`read_log` stops at the first block that is
cut short or does not match its CRC.
"""

from __future__ import annotations

import json
import os
import queue
import struct
import threading
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from upright._checks import FloatArray
from upright._json import dumps as strict_json
from upright.errors import ConfigError, ParameterError
from upright.sim.results import SimResult

__all__ = ["END_STATUSES", "MAGIC", "LogFollower", "Telemetry", "TelemetryLog", "read_log"]

MAGIC = b"UPRIGHT-LOG 1\n"
_BLOCK = struct.Struct("<cII")  # kind, payload bytes, crc32


class TelemetryLog:
    """Append rows (one per tick) and events to ``path``; a block reaches the disk every
    ``block_rows`` rows. The writing (and its ``fsync``, which can take tens of milliseconds)
    happens on a writer thread, so the control loop never waits for the disk; a block is
    handed over whole, so a crash can lose only blocks not yet written, never half of one.

    A write that fails (a full disk, a pulled card) stops the writer: :attr:`error` says
    what failed, once, and nothing more is written (the loop decides what to do about it).
    ``backlog``: at most that many blocks wait for the writer, the caller waiting past it (for
    a loop on a virtual clock, which runs faster than any disk); None, no limit."""

    def __init__(self, path: str | Path, columns: list[str], meta: dict[str, Any], *,
                 block_rows: int = 50, backlog: int | None = None) -> None:
        if isinstance(block_rows, bool) or not isinstance(block_rows, int) or block_rows < 1:
            raise ParameterError("block_rows", block_rows, "an integer >= 1")
        self.path = Path(path)
        self.columns = list(columns)
        self.block_rows = block_rows
        self._rows = np.empty((block_rows, len(columns)))
        self._n = 0
        self.error: str | None = None
        header = strict_json({"columns": self.columns, **meta}).encode()
        try:
            self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        except OSError as error:
            raise ConfigError(f"{self.path}: cannot write: {error.strerror or error}") from None
        self._file.write(MAGIC + struct.pack("<I", len(header)) + header)
        self._sync()
        # unbounded for a real-time loop (it never waits for the disk); ``backlog`` blocks for a
        # loop faster than real time, which then waits for the writer (constant memory)
        self._queue: queue.Queue[bytes | None] = queue.Queue(maxsize=backlog or 0)
        self._writer = threading.Thread(target=self._write, daemon=True,
                                        name="upright-telemetry")
        self._writer.start()

    def row(self, values: FloatArray) -> None:
        """One tick's values, in ``columns`` order."""
        self._rows[self._n] = values
        self._n += 1
        if self._n == self.block_rows:
            self._flush_rows()

    def event(self, record: dict[str, Any]) -> None:
        """An event (a watchdog trip, a safety cut-off), written to the disk at once."""
        self._flush_rows()
        self._block(b"E", strict_json(record).encode())

    def close(self) -> None:
        """Write the rows still buffered, wait for the writer, and close (a failed write is
        left in :attr:`error`, not raised)."""
        if not self._file.closed:
            self._flush_rows()
            self._queue.put(None)
            self._writer.join()
            try:
                self._file.close()
            except OSError as error:  # the last flush failed
                self._failed(error)

    def _flush_rows(self) -> None:
        if self._n:
            self._block(b"D", self._rows[:self._n].astype("<f8").tobytes())
            self._n = 0

    def _block(self, kind: bytes, payload: bytes) -> None:
        self._queue.put(_BLOCK.pack(kind, len(payload), zlib.crc32(payload)) + payload)

    def _write(self) -> None:
        """Write what the loop handed over, each time everything waiting then synced at once:
        a loop faster than the disk's fsync (a virtual clock, a slow card) leaves a backlog of
        what one fsync takes, not one that grows with the run (measured before: 27 bytes a
        tick of a virtual-clock run, 2.5 MB for 80 s)."""
        done = False
        while not done:
            blocks = [self._queue.get()]
            while True:  # everything already waiting joins this write
                try:
                    blocks.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            done = blocks[-1] is None
            data = b"".join(b for b in blocks if b is not None)
            if self.error is not None or not data:
                continue  # a failed log takes nothing more: the queue is drained to the end
            try:
                self._file.write(data)
                self._sync()
            except OSError as error:
                self._failed(error)

    def _failed(self, error: OSError) -> None:
        if self.error is None:
            self.error = (f"telemetry log {self.path}: a write failed "
                          f"({error.strerror or error})")

    def _sync(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())

    def __enter__(self) -> TelemetryLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


END_STATUSES = ("completed", "stopped", "cut-off", "signal", "error", "telemetry")
"""How a runtime's run ended (its log's end event): it ran its whole duration; the watchdog
or the robot stopped it (overrun, sensor timeout, a fall, a non-finite value); the safety layer
held the motors off at the end; a signal; an exception in a driver or a block; the telemetry
log could not be written."""


@dataclass
class Telemetry:
    """A log read back: its meta, one array per column, the events, and how the run ended:
    ``status`` (one of :data:`END_STATUSES`, or ``"cut"`` when the log has no end: the process
    was killed, and the rows are those up to the last whole block), the end's ``reason``, and
    ``complete``, true only for a run that ran its whole duration under control; ``end`` is
    the end event whole (ticks, a signal's number and when it came, …)."""

    meta: dict[str, Any]
    data: dict[str, FloatArray]
    events: list[dict[str, Any]] = field(default_factory=list)
    status: str = "cut"
    reason: str = ""
    end: dict[str, Any] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """The run ran its whole duration (status ``"completed"``)."""
        return self.status == "completed"

    @property
    def rows(self) -> int:
        """How many ticks the log holds."""
        return int(next(iter(self.data.values())).size) if self.data else 0

    def columns(self, prefix: str) -> FloatArray:
        """The columns named ``prefix[i]`` side by side, shape (rows, n)."""
        names = [c for c in self.meta["columns"] if c.startswith(prefix + "[")]
        return np.column_stack([self.data[c] for c in names]) if names else np.zeros(
            (self.rows, 0))

    def to_result(self) -> SimResult:
        """The log as a run, for ``plot`` and ``animate``: the true state where the log has
        it (a simulated robot), else the estimate (a real one)."""
        where = self.meta.get("path", "the log")
        if self.rows == 0:
            raise ConfigError(f"{where}: holds no ticks (the run stopped before its first was "
                              "logged)")
        tk = self.data["t"]
        x_hat = self.columns("x_hat")
        x_true = self.columns("x_true")
        x = x_true if x_true.shape[1] in (4, 6) else x_hat
        if x.shape[1] not in (4, 6):
            raise ConfigError(f"{where}: not a runtime's log (it has no x_hat columns)")
        u = self.columns("u_applied")
        t = np.append(tk, tk[-1] + 1.0 / float(self.meta["rate"]))
        if self.status == "cut":
            status, reason = "cut", (f"the log was cut (the process stopped) after "
                                     f"{self.rows} ticks")
        else:
            status, reason = self.status, self.reason
        meta = {key: value for key, value in self.meta.items() if key != "columns"}
        meta.setdefault("label", "runtime")
        meta["safety_events"] = [e for e in self.events if e.get("kind") in ("trip", "rearm")]
        x = np.vstack([x, x[-1:]])
        return SimResult(t=t, x=x, u=np.vstack([u, u[-1:]]),
                         tk=tk, x_hat=x_hat, u_cmd=self.columns("u_cmd"), u_held=u,
                         fell=False, fell_at=None, status=status, reason=reason, meta=meta,
                         y=self.columns("y"), pose=_dead_reckoned(x, t) if x.shape[1] == 6
                         else np.zeros((0, 2)))


def _dead_reckoned(x: FloatArray, t: FloatArray) -> FloatArray:
    """The turning robot's (X, Y) from its logged ticks: each period's distance along the
    period's mean heading, from the origin (the log keeps the state, not the pose)."""
    step = np.diff(x[:, 0])
    mid = 0.5 * (x[1:, 4] + x[:-1, 4])
    pose = np.zeros((len(t), 2))
    pose[1:, 0] = np.cumsum(step * np.cos(mid))
    pose[1:, 1] = np.cumsum(step * np.sin(mid))
    return pose


def _block_content(kind: bytes, payload: bytes, columns: int) -> tuple[Any, str | None]:
    """A block whose CRC matches, read: its rows (a data block: whole rows of ``columns``
    float64) or its event (one JSON object), and None; or None and what is wrong with it."""
    if kind == b"D":
        if len(payload) % (8 * columns):
            return None, f"holds {len(payload)} bytes, not whole rows of {columns} numbers"
        return np.frombuffer(payload, "<f8").reshape(-1, columns), None
    if kind != b"E":
        return None, f"is of an unknown kind {kind!r}"
    try:
        event = json.loads(payload.decode())
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None, "is an event that is not JSON"
    if not isinstance(event, dict):
        return None, "is an event that is not a JSON object"
    return event, None


NOT_SIGNED = "does not match its CRC"
"""What a block cut mid-write (or changed since) is: :func:`read_log` stops before it."""


def _header(raw: bytes, path: Path) -> tuple[dict[str, Any], int] | None:
    """The header's meta (its columns, with t, and its rate checked) and where the blocks
    start; None while ``raw`` is shorter than the header (a log being written)."""
    if not raw.startswith(MAGIC[:len(raw)]):  # a log's first bytes are its magic's
        raise ConfigError(f"{path}: not an upright telemetry log")
    if len(raw) < len(MAGIC) + 4:
        return None
    (size,) = struct.unpack_from("<I", raw, len(MAGIC))
    at = len(MAGIC) + 4
    if len(raw) < at + size:
        return None
    try:
        meta = json.loads(raw[at:at + size].decode())
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        raise ConfigError(f"{path}: the log's header is damaged") from None
    columns = meta.get("columns") if isinstance(meta, dict) else None
    rate = meta.get("rate") if isinstance(meta, dict) else None
    if (not isinstance(columns, list) or not columns
            or not all(isinstance(c, str) for c in columns) or "t" not in columns
            or not isinstance(rate, int | float) or not rate > 0):
        raise ConfigError(f"{path}: the log's header is damaged (no columns or rate)")
    return meta, at + size


def _blocks(raw: bytes, at: int, columns: int
            ) -> Iterator[tuple[int, int, bytes, Any, str | None]]:
    """The blocks from byte ``at``, each as (its first byte, the byte after it, its kind,
    its content, and None or what is wrong with it: :data:`NOT_SIGNED`, or
    :func:`_block_content`'s); none past one that is wrong, nor one not all written yet."""
    while at + _BLOCK.size <= len(raw):
        kind, length, crc = _BLOCK.unpack_from(raw, at)
        end = at + _BLOCK.size + length
        payload = raw[at + _BLOCK.size:end]
        if len(payload) < length:
            return
        if zlib.crc32(payload) != crc:
            yield at, end, kind, None, NOT_SIGNED
            return
        content, damage = _block_content(kind, payload, columns)
        yield at, end, kind, content, damage
        if damage is not None:
            return
        at = end


def read_log(path: str | Path) -> Telemetry:
    """Read a telemetry log up to its last whole block (a block cut short, not matching its
    CRC, or matching it but malformed: ``meta["damaged"]`` then says which and where)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except OSError as error:
        raise ConfigError(f"{path}: cannot read: {error.strerror or error}") from None
    found = _header(raw, path)
    if found is None:  # shorter than its header says: cut in its first write
        raise ConfigError(f"{path}: not an upright telemetry log"
                          if len(raw) < len(MAGIC) + 4 else f"{path}: the log's header is damaged")
    meta, at = found
    columns = meta["columns"]
    chunks: list[FloatArray] = []
    events: list[dict[str, Any]] = []
    for start, _, kind, content, damage in _blocks(raw, at, len(columns)):
        if damage == NOT_SIGNED:
            break  # cut mid-write: everything before it is whole
        if damage is not None:  # whole and signed, but not what a writer writes: stop there
            meta["damaged"] = f"the block at byte {start} {damage}; the rows before it were read"
            break
        (chunks if kind == b"D" else events).append(content)
    table = np.vstack(chunks) if chunks else np.zeros((0, len(columns)))
    data = {name: table[:, i].copy() for i, name in enumerate(columns)}
    meta["path"] = str(path)
    ends = [e for e in events if e.get("kind") == "end"]
    status, reason = "cut", ""
    if ends:
        reason = str(ends[-1].get("reason", ""))
        status = str(ends[-1].get("status", "completed" if reason.startswith("ran the full")
                                  else "stopped"))  # a log of 0.1 had no status
        meta["reason"] = reason
    return Telemetry(meta=meta, data=data, events=[e for e in events if e.get("kind") != "end"],
                     status=status, reason=reason, end=ends[-1] if ends else {})


class LogFollower:
    """Follow a telemetry log while its run writes it: :meth:`poll` reads the whole blocks
    written since the last call (the header first, once it is there), the same way
    :func:`read_log` reads the file, and keeps only its place in the file, so following a long
    run costs constant memory (the studio's live view)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.meta: dict[str, Any] | None = None
        self.columns: list[str] = []
        self.ended: dict[str, Any] | None = None
        self._at = 0
        self._pending = b""

    def poll(self) -> tuple[FloatArray, list[dict[str, Any]]]:
        """The rows (``len(columns)`` float64 each) and events of the blocks completed since
        the last poll; empty arrays while the file or its header is not there yet."""
        width = max(len(self.columns), 1)
        try:
            with open(self.path, "rb") as file:
                file.seek(self._at)
                fresh = file.read()
        except FileNotFoundError:
            return np.zeros((0, width)), []
        except OSError as error:
            raise ConfigError(f"{self.path}: cannot read: {error.strerror or error}") from None
        self._at += len(fresh)
        raw = self._pending + fresh
        at = 0
        if self.meta is None:
            found = _header(raw, self.path)
            if found is None:
                self._pending = raw
                return np.zeros((0, width)), []
            self.meta, at = found
            self.columns = self.meta["columns"]
        rows: list[FloatArray] = []
        events: list[dict[str, Any]] = []
        for start, end, kind, content, damage in _blocks(raw, at, len(self.columns)):
            if damage is not None:  # a log being written is cut only at its end
                raise ConfigError(f"{self.path}: the block at byte "
                                  f"{self._at - len(raw) + start} {damage}")
            at = end
            if kind == b"D":
                rows.append(content)
            elif content.get("kind") == "end":
                self.ended = content
            else:
                events.append(content)
        self._pending = raw[at:]
        table = np.vstack(rows) if rows else np.zeros((0, len(self.columns)))
        return table, events
