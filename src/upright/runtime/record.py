"""What a runtime run leaves: :class:`RuntimeRun` (its records, timing, log and why it
ended), the ring buffers and histogram it is kept in while the loop runs, and the name of
the source its commands came from."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from upright._checks import FloatArray
from upright.runtime.commands import KeyboardCommands, ScriptCommands, UdpCommands
from upright.sim.tick import STAGES as TICK_STAGES
from upright.sim.tick import (
    Reference,
)

STAGES = (*TICK_STAGES, "log")


@dataclass
class RuntimeRun:
    """What a run of the loop did: per tick over the last ``window`` seconds (arrays; the
    whole run when it is shorter), in summary over the whole run (:meth:`timing`), and how it
    ended: ``status`` (one of :data:`~upright.runtime.telemetry.END_STATUSES`), ``reason``,
    the ``signal`` that stopped it, if one did, and the telemetry log's ``log_error``."""

    rate: float
    t: FloatArray
    y: FloatArray
    x_hat: FloatArray
    u_cmd: FloatArray
    u_applied: FloatArray
    lateness: FloatArray
    period: FloatArray
    stage_times: dict[str, FloatArray]
    flags: FloatArray
    x_true: FloatArray | None
    events: list[dict[str, Any]] = field(default_factory=list)
    reason: str = ""
    status: str = "completed"
    ticks: int = 0
    signal: int | None = None
    log_error: str | None = None
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def stopped(self) -> bool:
        """The run did not run its whole duration under control."""
        return self.status != "completed"

    def timing(self) -> dict[str, Any]:
        """Period, lateness percentiles, overruns and each stage's compute time (s), over the
        whole run (exact while the run fits in the window, else from a histogram whose
        percentiles are within 1.2% of the value)."""
        return self.summary


class _Series:
    """Count, mean, max and percentiles of one timing series in constant memory: exact from
    the window while the run fits in it, else from a log-spaced histogram (1 ns … 100 s, 200
    bins a decade), filled a chunk at a time."""

    EDGES = np.logspace(-9.0, 2.0, 11 * 200 + 1)

    def __init__(self) -> None:
        self.n, self.total, self.sq, self.max = 0, 0.0, 0.0, -math.inf
        self.counts = np.zeros(self.EDGES.size + 1, dtype=np.int64)

    def add(self, values: FloatArray) -> None:
        if values.size:
            self.n += values.size
            self.total += float(values.sum())
            self.sq += float(np.dot(values, values))
            self.max = max(self.max, float(values.max()))
            np.add.at(self.counts, np.searchsorted(self.EDGES, values), 1)

    def std(self, window: FloatArray | None) -> float:
        """The standard deviation: of ``window`` (the whole series) when it fits, else from
        the running sums."""
        if window is not None:
            return float(window.std()) if window.size else math.nan
        if not self.n:
            return math.nan
        mean = self.total / self.n
        return math.sqrt(max(0.0, self.sq / self.n - mean * mean))

    def summary(self, window: FloatArray | None, above: float | None = None) -> dict[str, Any]:
        """mean, p50, p90, p99, max (and how many exceed ``above``); ``window`` the whole
        series when it fits, for exact percentiles."""
        if self.n == 0:
            nan = math.nan
            return {"mean": nan, "p50": nan, "p90": nan, "p99": nan, "max": nan, "over": 0}
        if window is not None:
            p = {q: float(np.percentile(window, q)) for q in (50, 90, 99)}
        else:
            cumulative = np.cumsum(self.counts)
            p = {}
            for q in (50, 90, 99):
                b = int(np.searchsorted(cumulative, q / 100.0 * self.n))
                p[q] = 0.0 if b == 0 else float(self.EDGES[min(b, self.EDGES.size - 1)])
        over = 0
        if above is not None:
            over = (int(np.sum(window > above)) if window is not None
                    else int(self.counts[np.searchsorted(self.EDGES, above) + 1:].sum()))
        return {"mean": self.total / self.n, "p50": p[50], "p90": p[90], "p99": p[99],
                "max": self.max, "over": over}


def command_source(reference: Reference) -> str | None:
    """What a run's commands came from, for its log: ``"udp"``, ``"keyboard"``, ``"script"``,
    ``"function"`` or ``"array"`` (a reference given otherwise); None without one."""
    if reference is None:
        return None
    for kind, name in ((UdpCommands, "udp"), (KeyboardCommands, "keyboard"),
                       (ScriptCommands, "script")):
        if isinstance(reference, kind):
            return name
    return "function" if callable(reference) else "array"


class _Record:
    """The arrays of a run, over its last W ticks (a ring, index k mod W), the whole run's
    timing statistics, and the telemetry row of a tick: a run of any length holds constant
    memory, and the log holds every tick."""

    FOLD = 64  # ticks folded into the timing statistics at a time (a few µs, never a pause)

    def __init__(self, N: int, window: int, channels: tuple[str, ...], *, truth: bool,
                 n: int = 4, m: int = 1, reference: tuple[str, ...] = (),
                 innovations: bool = False) -> None:
        self.W = max(1, min(N, max(window, self.FOLD)))
        W = self.W
        self.channels = channels
        self.imu = [i for i, c in enumerate(channels)
                    if c in ("accel_fwd", "accel_up", "gyro", "gyro_z")]
        self.y = np.full((W, len(channels)), np.nan)
        self.x_hat = np.full((W, n), np.nan)
        self.u_cmd = np.full((W, m), np.nan)
        self.u_applied = np.full((W, m), np.nan)
        self.late, self.period, self.flags = np.zeros(W), np.zeros(W), np.zeros(W)
        self.stages = {name: np.zeros(W) for name in STAGES}
        self.x_true = np.full((W, n), np.nan) if truth else None
        self.r = np.full((W, len(reference)), np.nan) if reference else None
        # the estimator's innovation a channel (nan where it skipped one), where it gives one
        self.innovation = np.full((W, len(channels)), np.nan) if innovations else None
        self.series = {name: _Series() for name in ("lateness", "period", *STAGES)}
        self.folded = 0
        self.columns = (["t", "lateness", "period", *[f"stage_{s}" for s in STAGES], "flags"]
                        + [f"y[{c}]" for c in channels] + [f"x_hat[{i}]" for i in range(n)]
                        + [f"u_cmd[{j}]" for j in range(m)]
                        + [f"u_applied[{j}]" for j in range(m)] + ["battery"]
                        + ([f"x_true[{i}]" for i in range(n)] if truth else [])
                        + [f"r[{name}]" for name in reference]
                        + ([f"innovation[{c}]" for c in channels] if innovations else []))

    def start(self, k: int) -> int:
        """Tick k's slot: its values cleared; the statistics brought up to date every FOLD."""
        if k - self.folded >= self.FOLD:
            self.fold(k)
        i = k % self.W
        self.y[i] = np.nan
        self.x_hat[i] = np.nan
        self.u_cmd[i] = np.nan
        self.u_applied[i] = np.nan
        if self.r is not None:
            self.r[i] = np.nan
        if self.innovation is not None:
            self.innovation[i] = np.nan
        self.late[i] = self.period[i] = self.flags[i] = 0.0
        for values in self.stages.values():
            values[i] = 0.0
        return i

    def fold(self, done: int) -> None:
        """Ticks folded … done − 1 into the timing statistics (the lateness and periods of
        every tick, the stage times of ticks that ran them)."""
        slots = np.arange(self.folded, done) % self.W
        self.series["lateness"].add(self.late[slots])
        self.series["period"].add(self.period[slots[1:] if self.folded == 0 else slots])
        for name, values in self.stages.items():
            self.series[name].add(values[slots])
        self.folded = done

    def row(self, k: int, dt: float, voltage: float | None) -> FloatArray:
        i = k % self.W
        return np.concatenate([
            [k * dt, self.late[i], self.period[i]], [self.stages[n][i] for n in STAGES],
            [self.flags[i]], self.y[i], self.x_hat[i], self.u_cmd[i], self.u_applied[i],
            [math.nan if voltage is None else voltage],
            self.x_true[i] if self.x_true is not None else [],
            self.r[i] if self.r is not None else [],
            self.innovation[i] if self.innovation is not None else []])

    def result(self, rate: float, n: int, events: list[dict[str, Any]], reason: str,
               status: str, signal_number: int | None, log_error: str | None) -> RuntimeRun:
        self.fold(n)
        first = max(0, n - self.W)
        order = np.arange(first, n) % self.W
        whole = n <= self.W  # the window holds every tick: exact percentiles

        def window(values: FloatArray) -> FloatArray:
            return values[order]

        dt = 1.0 / rate
        late = self.series["lateness"].summary(window(self.late) if whole else None, dt)
        period = self.series["period"]
        periods = window(self.period)[1:] if whole else None
        summary = {
            "rate": rate, "ticks": n,
            "period_mean": period.total / period.n if period.n else math.nan,
            "lateness_p50": late["p50"], "lateness_p90": late["p90"],
            "lateness_p99": late["p99"], "lateness_max": late["max"], "overruns": late["over"],
            "stages": {name: {key: value for key, value in self.series[name].summary(
                window(self.stages[name]) if whole else None).items()
                if key in ("mean", "p99", "max")} for name in STAGES},
        }
        summary["period_std"] = period.std(periods)
        return RuntimeRun(rate=rate, t=np.arange(first, n, dtype=np.float64) / rate,
                          y=window(self.y), x_hat=window(self.x_hat),
                          u_cmd=window(self.u_cmd), u_applied=window(self.u_applied),
                          lateness=window(self.late), period=window(self.period),
                          stage_times={name: window(v) for name, v in self.stages.items()},
                          flags=window(self.flags),
                          x_true=None if self.x_true is None else window(self.x_true),
                          events=events, reason=reason, status=status, ticks=n,
                          signal=signal_number, log_error=log_error, summary=summary)
