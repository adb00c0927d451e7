"""Every way a runtime run ends says so truly — in the result, in the log's end, in the exit
code: it ran its duration; the watchdog or the robot stopped it; the safety layer held the
motors off; a signal (a real one, to a real process); an exception in a block; a log that could
not be written. And a run of any length holds constant memory."""

from __future__ import annotations

import json
import math
import os
import resource
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from upright.app.cli import main
from upright.app.runtime_setup import simulated_runtime
from upright.config import parse_config
from upright.runtime import Runtime, SimulatedBackend, VirtualClock, read_log

SEED = {"sensors": {"imu": {}, "encoder": {}}}
LONG = ("[sensors.imu]\n[sensors.encoder]\n[scenario]\nduration = 60.0\n"
        "[runtime]\nmax_late = 10000.0\nblock_rows = 20\n")  # no watchdog trips from pauses


class Raising:
    """A controller whose step raises at tick ``at``, or sends this process a signal."""

    def __init__(self, inner: Any, at: int, *, send: int | None = None) -> None:
        self.inner, self.at, self.send, self.k = inner, at, send, 0

    def reset(self) -> None:
        self.inner.reset()
        self.k = 0

    def step(self, x_hat: Any, dt: float, bounds: Any) -> Any:
        if self.k == self.at:
            if self.send is None:
                raise RuntimeError("the block broke")
            os.kill(os.getpid(), self.send)
        self.k += 1
        return self.inner.step(x_hat, dt, bounds)


def seed_runtime(controller: Any, log: Path, **backend: Any) -> Runtime:
    config = parse_config(SEED)
    sc = config.scenario
    suite = config.sensors()
    plant = SimulatedBackend(config.robot, suite, x0=sc.x0, rate=sc.rate, duration=sc.duration,
                             substeps=sc.substeps, actuator=config.actuator,
                             disturbances=sc.disturbances, seed=config.seed, **backend)
    return Runtime(plant, config.estimator("ekf", suite, sc.rate), controller, rate=sc.rate,
                   x0=sc.x0, clock=VirtualClock(), log=log)


def test_a_completed_run_is_complete_and_says_so(tmp_path: Path) -> None:
    run = simulated_runtime(parse_config(SEED), virtual=True, log=tmp_path / "c.uplog").run(2.0)
    assert run.status == "completed" and not run.stopped and run.ticks == 400
    logged = read_log(tmp_path / "c.uplog")
    assert logged.complete and logged.status == "completed"
    assert logged.reason == run.reason == "ran the full 2 s"


@pytest.mark.parametrize("number", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_in_process_stops_the_motors_and_ends_the_run_with_its_name(
        number: int, tmp_path: Path) -> None:
    config = parse_config(SEED)
    before = signal.getsignal(number)
    runtime = seed_runtime(Raising(config.controller("lqr"), 50, send=number),
                           tmp_path / "s.uplog")
    run = runtime.run(2.0)
    name = signal.Signals(number).name
    assert run.status == "signal" and run.signal == number and run.stopped
    assert run.reason.startswith(f"stopped by {name} (signal {number}) at t = 0.2")
    assert run.ticks in (50, 51) and runtime.backend._stopped  # type: ignore[attr-defined]
    assert signal.getsignal(number) is before  # the handler was put back
    logged = read_log(tmp_path / "s.uplog")
    assert not logged.complete and logged.status == "signal" and logged.reason == run.reason
    assert logged.rows == run.ticks


def test_an_exception_in_a_block_is_logged_as_what_it_was_and_raised(tmp_path: Path) -> None:
    config = parse_config(SEED)
    runtime = seed_runtime(Raising(config.controller("lqr"), 30), tmp_path / "e.uplog")
    with pytest.raises(RuntimeError, match="the block broke"):
        runtime.run(2.0)
    assert runtime.backend._stopped  # type: ignore[attr-defined]
    logged = read_log(tmp_path / "e.uplog")
    assert logged.status == "error" and not logged.complete
    assert logged.reason == ("RuntimeError at tick 30 (t = 0.150 s): the block broke; motors "
                             "stopped")
    assert logged.to_result().status == "error"


def test_the_safety_layer_holding_the_motors_off_at_the_end_is_a_cut_off(
        tmp_path: Path) -> None:
    """No floor (the body swings down and hangs): the run lasts its duration, but with the
    motors cut since the trip, which is what its end must say."""
    hobby = {"wheeled_robot": {}, "battery": {"charge": 0.8},
        "lqr": {"Q": [1000.0, 1.0, 10.0, 1.0], "R": 100.0},
             "safety": {"tilt_cutoff_deg": 15.0},
             "disturbance": [{"kind": "push", "time": 0.5, "impulse": 1.5}],
             "scenario": {"duration": 3.0}}
    config = parse_config(hobby)
    sc = config.scenario
    backend = SimulatedBackend(config.robot, None, x0=sc.x0, rate=sc.rate, duration=sc.duration,
                               substeps=sc.substeps, actuator=config.actuator,
                               disturbances=sc.disturbances, seed=1, tilt_limit=None)
    runtime = Runtime(backend, None, config.controller("lqr"), rate=sc.rate, x0=sc.x0,
                      clock=VirtualClock(), log=tmp_path / "k.uplog")
    run = runtime.run(3.0)
    assert run.ticks == 600 and run.status == "cut-off" and run.stopped
    assert run.reason.startswith("the safety layer held the motors off at the end (tilt")
    assert read_log(tmp_path / "k.uplog").status == "cut-off"
    assert main(["plot", str(tmp_path / "k.uplog"), "--out", str(tmp_path / "k.png")]) == 0


def _start(tmp_path: Path, *extra: str, limit: int | None = None) -> subprocess.Popen[bytes]:
    config = tmp_path / "long.toml"
    config.write_text(LONG + "".join(f"{line}\n" for line in extra if "=" in line))
    flags = [line for line in extra if "=" not in line]

    def limited() -> None:  # a disk that fills: writes past `limit` bytes fail (EFBIG)
        if limit is not None:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.Popen([sys.executable, "-m", "upright", "run", str(config), "--sim",
                             "--log", str(tmp_path / "run.uplog"), *flags],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=limited, cwd=tmp_path)


@pytest.mark.parametrize("number", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_real_signal_to_a_real_run_stops_its_motors_within_a_period(
        number: int, tmp_path: Path) -> None:
    log = tmp_path / "run.uplog"
    process = _start(tmp_path)
    try:
        deadline = time.monotonic() + 60
        while (time.monotonic() < deadline and process.poll() is None
               and (not log.exists() or log.stat().st_size < 20000)):
            time.sleep(0.02)
        assert process.poll() is None
        sent = time.time()
        process.send_signal(number)
        out, err = process.communicate(timeout=30)
    finally:
        process.kill()
    name = signal.Signals(number).name
    assert process.returncode == 128 + number, err.decode()
    lines = err.decode().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"upright: stopped by {name} (signal "
                                                   f"{number}) at t = ")
    assert "Traceback" not in err.decode() and "ran the full" not in out.decode()
    logged = read_log(log)
    assert logged.status == "signal" and not logged.complete
    assert logged.reason == lines[0].removeprefix("upright: ")
    end = logged.end
    assert end["signal"] == number and end["status"] == "signal"
    assert 0.0 <= end["motors_off_at"] - end["signal_at"] < 0.005  # within a period
    assert end["signal_at"] - sent < 1.0  # delivered (the machine is shared: generous)


@pytest.mark.parametrize("policy", ["stop", "continue"])
def test_a_full_disk_is_loud_and_stops_the_motors_unless_told_otherwise(
        policy: str, tmp_path: Path) -> None:
    """A real write failure (the file-size limit, EFBIG) in a real process: one line on
    stderr, exit 1, and the run's result says what happened; with ``continue`` the robot
    balances to the end without its log."""
    process = _start(tmp_path, f'on_log_failure = "{policy}"', "--virtual", "--json",
                     "--duration", "20", limit=60_000)
    out, err = process.communicate(timeout=120)
    lines = err.decode().strip().splitlines()
    assert process.returncode == 1, err.decode()
    assert len(lines) == 1 and "Traceback" not in err.decode()
    assert lines[0].startswith("upright: error: telemetry log ") and \
        lines[0].endswith("a write failed (File too large)")
    report = json.loads(out)
    assert report["status"] == "telemetry" and report["log_error"] in lines[0]
    if policy == "stop":
        assert report["timing"]["ticks"] < 4000
        assert report["reason"].endswith("motors stopped")
    else:
        assert report["timing"]["ticks"] == 4000
        assert report["reason"].startswith("ran the full 20 s, but the log is incomplete")
    logged = read_log(tmp_path / "run.uplog")  # what reached the disk is readable
    assert logged.status == "cut" and 0 < logged.rows < 4000
    assert math.isclose(logged.data["t"][1], 0.005)


def test_a_long_run_holds_constant_memory_and_its_timing_covers_every_tick(
        tmp_path: Path) -> None:
    config = parse_config({})  # the true state: the fastest loop, so many ticks are cheap

    def run(duration: float, window: float) -> tuple[Any, int]:
        runtime = simulated_runtime(config, virtual=True, log=tmp_path / f"{duration}.uplog")
        runtime.window = window
        tracemalloc.start()
        result = runtime.run(duration)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return result, peak

    _, short_peak = run(4.0, 1.0)
    long, long_peak = run(40.0, 1.0)
    assert long.ticks == 8000 and long.t.size == 200 and long.t[0] == pytest.approx(39.0)
    # ten times the ticks (40 windows), the same memory: within what two log blocks waiting
    # for the disk take (a virtual-clock run outpaces fsync; before the writer's backlog was
    # bounded it grew 27 bytes a tick here, 194 kB over the extra 7,200 ticks)
    assert long_peak - short_peak < 100_000, (short_peak, long_peak)
    logged = read_log(tmp_path / "40.0.uplog")
    assert logged.rows == 8000 and logged.complete
    for stage in ("sense", "estimate", "control", "actuate"):  # the log's own: after its row
        exact = np.percentile(logged.data[f"stage_{stage}"], [50, 99])
        summary = long.timing()["stages"][stage]
        assert summary["p99"] == pytest.approx(exact[1], rel=0.015)
        assert summary["max"] == logged.data[f"stage_{stage}"].max()
        assert summary["mean"] == pytest.approx(logged.data[f"stage_{stage}"].mean(), rel=1e-9)
    whole = simulated_runtime(config, virtual=True).run(10.0)  # fits: exact percentiles
    assert whole.t.size == 2000 and whole.timing()["ticks"] == 2000


@pytest.mark.parametrize(("raised", "code", "line"), [
    (ZeroDivisionError("float division by zero"), 3,
     "upright: internal error: ZeroDivisionError: float division by zero (this is a bug in "
     "upright; please report it, with -v for the traceback)"),
    (KeyboardInterrupt(), 130, "upright: interrupted"),
])
def test_a_crash_is_not_a_fall_one_line_and_its_own_exit_code(
        raised: BaseException, code: int, line: str, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """Exit 1 means the run failed (``--require-balance``); a bug exits 3, Ctrl-C 130."""
    import upright.app.commands.simulate as simulate_command

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise raised

    monkeypatch.setattr(simulate_command, "metrics", broken)
    argv = ["simulate", "--out", str(tmp_path / "out"), "--require-balance"]
    assert main(argv) == code
    err = capsys.readouterr().err
    assert err == line + "\n"
    if code == 3:
        assert main([*argv, "-v"]) == 3
        err = capsys.readouterr().err
        assert "Traceback (most recent call last):" in err and err.endswith(line + "\n")


def test_a_run_the_watchdog_stops_for_a_late_tick_says_what_to_try(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 25: stopped at tick 0 on a busy machine, `run` printed a timing table of nan and
    the reason alone. Here the clock is made late (a sleep that oversleeps 30 ms, as a loaded
    machine's does) and the run stops at its first tick: no table, the reason, and what to
    try."""
    import time as _time

    from upright.app.cli import main
    from upright.runtime.clock import RealClock

    def late(self: RealClock, deadline: float) -> None:
        while _time.perf_counter() < deadline + 0.03:
            pass

    monkeypatch.setattr(RealClock, "sleep_until", late)
    code = main(["run", "--sim", "--duration", "1", "--log", str(tmp_path / "late.uplog")])
    out = capsys.readouterr().out
    assert code == 1
    assert "cycle overrun" in out and "nan" not in out  # the tick's check or the guard's
    assert "[runtime] max_late" in out and "--virtual" in out


def test_runs_without_log_get_a_log_each_not_a_refusal(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 25: a second `run` tripped over the first's default log (upright-run.uplog: exit 2
    until --force). Each run now writes CONFIG-YYYYMMDD-HHMMSS.uplog, numbered within a
    second; nothing is overwritten."""
    import time as _time

    from upright.app.cli import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(_time, "strftime", lambda fmt, *a: "20261221-061500")
    config = tmp_path / "robot.toml"
    assert main(["init", str(config)]) == 0
    for _ in range(3):
        assert main(["run", str(config), "--sim", "--virtual", "--duration", "0.2"]) == 0
    logs = sorted(p.name for p in tmp_path.glob("*.uplog"))
    assert logs == ["robot-20261221-061500-2.uplog", "robot-20261221-061500-3.uplog",
                    "robot-20261221-061500.uplog"]
    assert "wrote robot-20261221-061500-3.uplog" in capsys.readouterr().out
