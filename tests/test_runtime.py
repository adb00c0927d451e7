"""upright.runtime: on a virtual clock the runtime is the simulator (the same objects, the same
seed, the same arrays); the watchdog and the safety layer stop the motors within a period and
log why; the telemetry log survives a crash."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from upright.app.cli import main
from upright.app.runtime_setup import simulated_runtime
from upright.config import parse_config
from upright.errors import ConfigError, ParameterError
from upright.runtime import (
    Runtime,
    SimulatedBackend,
    TelemetryLog,
    VirtualClock,
    Watchdog,
    read_log,
)
from upright.runtime.loop import _Guard

SEED = {"sensors": {"imu": {}, "encoder": {}}}
HOBBY = {"wheeled_robot": {}, "battery": {"charge": 0.8}, "safety": {},
    "lqr": {"Q": [1000.0, 1.0, 10.0, 1.0], "R": 100.0},
         "sensors": {"imu": {"height": 0.12},
                     "encoder": {"counts_per_rev": 48, "gear_ratio": 46.85,
                                 "wheel_radius": 0.04}},
         "estimator": {"force_sigma": 0.02},
         "disturbance": [{"kind": "push", "time": 2.0, "impulse": 0.3}],
         "scenario": {"duration": 4.0}}


@pytest.mark.parametrize(("setup", "controller"), [(SEED, "lqr"), (SEED, "pid"),
                                                   (HOBBY, "lqr"), ({}, "lqr"), ({}, "cascade")],
                         ids=["seed-lqr-ekf", "seed-pid-ekf", "hobby-pwm-safety-motors",
                              "seed-lqr-no-sensors", "seed-cascade-no-sensors"])
def test_on_a_virtual_clock_the_runtime_is_the_simulator(setup: dict[str, Any],
                                                         controller: str,
                                                         tmp_path: Path) -> None:
    config = parse_config(setup)
    reference = config.run(controller)
    runtime = simulated_runtime(config, controller, virtual=True, log=tmp_path / "r.uplog")
    run = runtime.run(config.scenario.duration)
    assert run.reason == f"ran the full {config.scenario.duration:g} s"
    assert run.ticks == reference.tk.size
    truth = reference.diagnostics["x_true"] if setup else reference.x_hat  # x̂ = x unsensed
    for name, ours, theirs in (("x_hat", run.x_hat, reference.x_hat),
                               ("u_cmd", run.u_cmd, reference.u_cmd),
                               ("u_applied", run.u_applied, reference.u_held),
                               ("x_true", run.x_true, truth)):
        np.testing.assert_array_equal(ours, theirs, err_msg=name)  # the same tick: the same bits
    if setup:
        np.testing.assert_array_equal(run.y, reference.y)
    logged = read_log(tmp_path / "r.uplog")
    assert logged.complete and logged.rows == run.ticks
    np.testing.assert_array_equal(logged.columns("u_cmd"), run.u_cmd)
    np.testing.assert_array_equal(logged.columns("x_hat"), run.x_hat)


class Slow:
    """A controller that, at one tick, takes ``periods`` control periods of (virtual) time."""

    def __init__(self, inner: Any, clock: VirtualClock, at: int, periods: float) -> None:
        self.inner, self.clock, self.at, self.periods, self.k = inner, clock, at, periods, 0

    def reset(self) -> None:
        self.inner.reset()
        self.k = 0

    def step(self, x_hat: Any, dt: float, bounds: Any) -> Any:
        if self.k == self.at:
            self.clock.advance(self.periods * dt)
        self.k += 1
        return self.inner.step(x_hat, dt, bounds)


def seed_backend(config: Any, **changes: Any) -> SimulatedBackend:
    sc = config.scenario
    return SimulatedBackend(config.robot, changes.pop("sensors", config.sensors(default=True)),
                            x0=sc.x0, rate=sc.rate, duration=sc.duration,
                            substeps=sc.substeps, actuator=config.actuator,
                            disturbances=sc.disturbances, seed=config.seed)


def test_a_cycle_overrun_stops_the_motors_within_a_period_and_is_logged(tmp_path: Path) -> None:
    config = parse_config(SEED)
    suite = config.sensors()
    clock = VirtualClock()
    dt = 1.0 / config.scenario.rate
    slow = Slow(config.controller("lqr"), clock, at=50, periods=3.5)
    backend = seed_backend(config, sensors=suite)
    runtime = Runtime(backend, config.estimator("ekf", suite, 200.0), slow, rate=200.0,
                      x0=config.scenario.x0, clock=clock, watchdog=Watchdog(max_late=2.0),
                      log=tmp_path / "o.uplog")
    run = runtime.run(2.0)
    assert run.stopped and run.ticks == 51  # tick 51 found it late and did nothing else
    assert run.reason.startswith("cycle overrun: tick 51 started 12.50 ms after its deadline")
    threshold = 51 * dt + 2.0 * dt  # when tick 51 became more than 2 periods late
    detected = 51 * dt + run.lateness[-1] if run.lateness.size == 52 else 50 * dt + 3.5 * dt
    assert 0.0 <= detected - threshold <= dt
    assert backend._stopped
    events = read_log(tmp_path / "o.uplog").events
    assert events == [{"kind": "stop", "tick": 51, "time": pytest.approx(51 * dt),
                       "reason": run.reason}]


def test_the_watchdog_thread_stops_a_hung_loop_within_a_period() -> None:
    class Motors:
        stops = 0

        def stop_motors(self) -> None:
            self.stops += 1

    runtime = Runtime.__new__(Runtime)
    runtime.dt, runtime.watchdog = 0.005, Watchdog(max_late=2.0)
    motors = Motors()
    guard = _Guard(runtime, motors)  # type: ignore[arg-type]
    guard.kick(10.0)
    limit = 3 * 0.005  # the period being run plus the 2 late ones allowed
    checks = np.arange(10.0, 10.1, guard.every)  # the thread looks every half period
    stopped = next(t for t in checks if guard.check(float(t)))
    assert motors.stops == 1
    assert 0.0 < stopped - (10.0 + limit) <= 0.005
    assert "the watchdog stopped the motors" in (guard.tripped or "")


def test_a_sensor_that_stops_answering_stops_the_motors_within_a_period(
        tmp_path: Path) -> None:
    config = parse_config(SEED)
    suite = config.sensors()
    for channel in ("accel_fwd", "accel_up", "gyro"):
        suite.dropouts[channel] = [(2.0, 99.0)]  # the I²C bus goes quiet at 2 s
    backend = seed_backend(config, sensors=suite)
    runtime = Runtime(backend, config.estimator("ekf", suite, 200.0), config.controller("lqr"),
                      rate=200.0, x0=config.scenario.x0, clock=VirtualClock(),
                      watchdog=Watchdog(sensor_timeout=0.02), log=tmp_path / "s.uplog")
    run = runtime.run(5.0)
    assert run.stopped and run.reason.startswith("sensor timeout: no IMU reading for 20 ms")
    last_reading = 1.995
    stopped_at = (run.ticks) * 0.005  # the tick that found the silence too long
    assert 0.0 <= stopped_at - (last_reading + 0.02) <= 0.005
    assert read_log(tmp_path / "s.uplog").events[-1]["reason"] == run.reason


def test_the_tilt_cut_off_stops_the_motors_within_a_period_and_is_logged(
        tmp_path: Path) -> None:
    # a push it cannot recover from: past the 15° cut-off for the hold time, motors off, and
    # then the body reaches the floor
    setup = {**HOBBY, "safety": {"tilt_cutoff_deg": 15.0},
             "disturbance": [{"kind": "push", "time": 1.0, "impulse": 0.9}],
             "scenario": {"duration": 3.0}}
    config = parse_config(setup)
    runtime = simulated_runtime(config, virtual=True, log=tmp_path / "t.uplog")
    run = runtime.run(3.0)
    trips = [e for e in run.events if e["kind"] == "trip"]
    assert len(trips) == 1 and trips[0]["reason"].startswith("tilt")
    assert run.reason.startswith("the simulated robot fell")
    cutoff, hold, dt = math.radians(15.0), 0.05, 0.005
    over = np.abs(run.x_hat[:, 2]) > cutoff
    first = int(np.argmax(over))
    trip_tick = trips[0]["tick"]
    assert -1e-9 <= trip_tick * dt - (first * dt + hold) <= dt  # the hold, within a period
    assert np.all(run.u_cmd[trip_tick:] == 0.0) and np.all(run.u_applied[trip_tick:] == 0.0)
    assert run.u_cmd[trip_tick - 1, 0] != 0.0
    logged = read_log(tmp_path / "t.uplog")
    assert logged.events[0]["kind"] == "trip" and logged.events[0]["tick"] == trip_tick
    assert logged.events[0]["reason"] == trips[0]["reason"]
    assert int(logged.data["flags"][trip_tick]) & 2  # the safety-off flag


def test_a_log_cut_mid_write_loads_up_to_its_last_whole_block(tmp_path: Path) -> None:
    path = tmp_path / "cut.uplog"
    with TelemetryLog(path, ["t", "u"], {"rate": 100.0}, block_rows=10) as log:
        for k in range(35):
            log.row(np.array([k * 0.01, float(k)]))
    whole = read_log(path)
    assert whole.complete is False  # no end event was written: not a runtime's log
    assert whole.rows == 35
    raw = path.read_bytes()
    for cut in range(len(raw) - 1, len(raw) - 60, -7):
        path.write_bytes(raw[:cut])
        partial = read_log(path)
        assert partial.rows == 30  # the last block (5 rows) was cut: the 3 before are whole
        np.testing.assert_array_equal(partial.data["u"], np.arange(30.0))
    damaged = bytearray(raw)
    damaged[-3] ^= 0xFF  # a flipped byte in the last block: its CRC fails
    path.write_bytes(bytes(damaged))
    assert read_log(path).rows == 30
    path.write_bytes(b"not a log")
    with pytest.raises(ConfigError, match="not an upright telemetry log"):
        read_log(path)


def test_a_killed_run_leaves_a_log_that_loads_up_to_its_last_whole_block(
        tmp_path: Path) -> None:
    config = tmp_path / "long.toml"
    # no watchdog trips from this shared machine's pauses: the test is about the log
    config.write_text("[sensors.imu]\n[sensors.encoder]\n[scenario]\nduration = 60.0\n"
                      "[runtime]\nmax_late = 10000.0\nblock_rows = 20\n")
    log = tmp_path / "killed.uplog"
    errors = tmp_path / "stderr.txt"
    with open(errors, "wb") as stderr:
        process = subprocess.Popen([sys.executable, "-m", "upright.app.cli", "run", str(config),
                                    "--sim", "--log", str(log)], stdout=subprocess.DEVNULL,
                                   stderr=stderr)
        try:
            deadline = time.monotonic() + 60
            while (time.monotonic() < deadline and process.poll() is None
                   and (not log.exists() or log.stat().st_size < 40000)):
                time.sleep(0.05)
            assert process.poll() is None, errors.read_text()  # still running: kill it
            os.kill(process.pid, signal.SIGKILL)
        finally:
            process.wait()
    assert process.returncode == -signal.SIGKILL
    telemetry = read_log(log)
    assert not telemetry.complete
    assert telemetry.rows >= 20 and telemetry.rows % 20 == 0
    np.testing.assert_allclose(np.diff(telemetry.data["t"]), 0.005)
    result = telemetry.to_result()
    assert result.status == "cut" and "cut" in result.reason


def test_run_from_the_command_line_and_its_log_through_plot_and_animate(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "seed.toml"
    config.write_text("[sensors.imu]\n[sensors.encoder]\n[scenario]\nduration = 2.0\n"
                      "[[disturbance]]\nkind = \"push\"\ntime = 1.0\nimpulse = 0.3\n")
    log = tmp_path / "run.uplog"
    code = main(["run", str(config), "--sim", "--virtual", "--log", str(log), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and report["reason"] == "ran the full 2 s"
    assert report["timing"]["ticks"] == 400 and report["timing"]["lateness_max"] == 0.0
    assert set(report["timing"]["stages"]) == {"sense", "estimate", "control", "actuate", "log"}
    assert main(["simulate", str(config), "--out", str(tmp_path / "sim")]) == 0
    capsys.readouterr()
    from upright.sim.results import SimResult

    simulated = SimResult.load(tmp_path / "sim" / "run.npz")
    np.testing.assert_allclose(read_log(log).columns("u_cmd"), simulated.u_cmd, atol=1e-9,
                               rtol=0)
    assert main(["plot", str(log), "--out", str(tmp_path / "p.png")]) == 0
    assert main(["animate", str(log), "--fps", "5", "--out", str(tmp_path / "a.gif"),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["frames"] == 10
    before = log.read_bytes()
    code = main(["run", str(config), "--sim", "--virtual", "--log", str(log)])
    assert code == 2 and "exists already (it may be the only record of a crash)" in \
        capsys.readouterr().err
    assert log.read_bytes() == before  # refused: the old log untouched
    code = main(["run", str(config), "--sim", "--virtual", "--log", str(log), "--force"])
    out = capsys.readouterr().out
    assert code == 0 and "lateness p99" in out and "sense: mean / p99 / max" in out


def test_runtime_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "fast.toml"
    config.write_text("[runtime]\nrate = 100.0\n")
    code = main(["run", str(config), "--sim"])
    err = capsys.readouterr().err
    assert code == 2 and "runtime.rate = 100.0: expected the rate the design and the filters " \
                          "were made for (scenario.rate = 200 Hz)" in err
    assert main(["run", "--virtual"]) == 2
    assert "add --sim" in capsys.readouterr().err
    assert main(["run", "--sim", "--duration", "-1"]) == 2
    assert "--duration -1.0: expected" in capsys.readouterr().err
    code = main(["run"])  # on hardware, without a [hardware] table
    assert code == 2 and "a [hardware] table" in capsys.readouterr().err
    base = parse_config(SEED)
    with pytest.raises(ParameterError, match="rate = 100.0: expected the simulated robot's"):
        Runtime(seed_backend(base), None, None, rate=100.0)
    from upright import StateFeedback, dlqr
    from upright.actuate.pwm import PwmMapper
    from upright.actuate.safety import Safety
    from upright.presets import HOBBY

    h = HOBBY
    at_100_hz = StateFeedback.from_design(dlqr(h.robot.linearize(), [1, 1, 10, 1], 100.0,
                                               dt=0.01))
    guarded = Safety(PwmMapper(at_100_hz, h.motor, 12.0, h.robot.wheel_radius))
    with pytest.raises(ParameterError, match="the rate the controller was designed for, 100 Hz"):
        Runtime(seed_backend(base), None, guarded, rate=200.0)  # found under both wrappers


def test_deadlines_are_absolute_so_slow_ticks_do_not_drift() -> None:
    config = parse_config(SEED)
    suite = config.sensors()
    dt = 0.005

    def runtime_with(periods: float) -> Any:
        clock = VirtualClock()

        class Busy(Slow):
            def step(self, x_hat: Any, dt: float, bounds: Any) -> Any:
                self.clock.advance(self.periods * dt)  # every tick takes this long
                return self.inner.step(x_hat, dt, bounds)

        law = Busy(config.controller("lqr"), clock, at=0, periods=periods)
        return Runtime(seed_backend(config, sensors=suite), config.estimator("ekf", suite, 200.0),
                       law, rate=200.0, x0=config.scenario.x0, clock=clock).run(1.0)

    steady = runtime_with(0.8)  # 80% of the period busy: every tick on its deadline
    assert steady.ticks == 200 and np.all(steady.lateness == 0.0)
    np.testing.assert_allclose(steady.period[1:], dt, rtol=0, atol=1e-12)
    late = runtime_with(1.25)  # 125%: each tick later than the last, until the watchdog
    assert np.all(np.diff(late.lateness[1:]) > 0)
    assert late.reason.startswith("cycle overrun") and late.ticks == 9


def test_the_hardware_packages_are_imported_only_when_a_driver_is_used() -> None:
    code = ("import sys, upright, upright.runtime, upright.drivers, upright.drivers.mpu6050, "
            "upright.drivers.gpio, upright.drivers.battery, upright.app.cli; "
            "print(sorted(m for m in ('smbus2', 'gpiozero', 'lgpio', 'pigpio') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("robot", ["seed", "hobby", "turning"])
def test_the_first_tick_costs_what_the_others_do(robot: str) -> None:
    """Regression: the turning robot's first real-time tick spent 250 ms compiling its sensing
    kernels, so the watchdog stopped `upright run turning.toml --sim` at t = 0.005 s. Every
    kernel a run calls is warmed before the first deadline: tick 0 is no outlier among the
    run's ticks (measured 1.2-3× the later ticks' median, against 900× before)."""
    import tomllib

    from upright.app.runtime_setup import simulated_runtime
    from upright.app.template import config_template
    from upright.config import parse_config

    config = parse_config(tomllib.loads(config_template(robot)))  # type: ignore[arg-type]
    result = simulated_runtime(config, virtual=True).run(1.0)
    assert result.status == "completed"
    total = sum(np.asarray(v, dtype=float) for v in result.stage_times.values())
    # no outlier among the run's own ticks: within ten medians, or no slower than the slowest
    # later tick (a loaded machine's preemption costs any tick a millisecond now and then —
    # one did, 1.05 ms against a 0.09 ms median, under the full suite — a compile 13-250 ms)
    later = total[1:]
    bound = max(10.0 * float(np.median(later)), float(np.max(later)))
    assert total[0] <= bound, (total[0], np.median(later), np.max(later))


def _block(kind: bytes, payload: bytes) -> bytes:
    import struct
    import zlib
    return struct.pack("<cII", kind, len(payload), zlib.crc32(payload)) + payload


@pytest.mark.parametrize(("block", "says"), [
    (_block(b"D", b"\x00" * 12), "not whole rows of 2 numbers"),
    (_block(b"E", b"[1, 2]"), "not a JSON object"),
    (_block(b"E", b"{not json"), "not JSON"),
    (_block(b"E", b"[" * 5000), "not JSON"),
    (_block(b"Z", b"x"), "unknown kind"),
], ids=["short-rows", "event-list", "event-garbage", "event-deep", "kind"])
def test_a_block_whose_crc_matches_but_is_malformed_ends_the_read_not_the_command(
        tmp_path: Path, block: bytes, says: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 24: a CRC-valid block that is not whole rows or a JSON object was an exit 3
    (numpy's reshape, json's error, dict's .get on a list); the rows before it are read and
    the log says where it is damaged."""
    path = tmp_path / "odd.uplog"
    with TelemetryLog(path, ["t", "u"], {"rate": 100.0}, block_rows=10) as log:
        for k in range(20):
            log.row(np.array([k * 0.01, float(k)]))
    path.write_bytes(path.read_bytes() + block + _block(b"D", np.ones(2).tobytes()))
    read = read_log(path)
    assert read.rows == 20 and says in read.meta["damaged"]
    np.testing.assert_array_equal(read.data["u"], np.arange(20.0))
    # the CLI reading it: one line, exit 2 (not a runtime's log: no x_hat), never exit 3
    assert main(["plot", str(path), "--out", str(tmp_path / "p.png")]) == 2
    err = capsys.readouterr().err
    assert "internal error" not in err and err.count("\n") == 1


def test_a_run_logs_the_command_it_ran_on_each_tick_and_where_it_came_from(
        tmp_path: Path) -> None:
    """Issue 24: the commands a UDP or teleop run received were not in its log; now each
    tick's r[speed], r[yaw_rate], the source in the header and a flag when it timed out."""
    import socket

    from upright import Saturation
    from upright.control.drive import DriveController
    from upright.runtime.commands import UdpCommands
    from upright.runtime.loop import FLAG_COMMAND_TIMEOUT

    from .conftest import TURNING

    udp = UdpCommands(0, timeout=0.2)
    rate = 200.0
    sent = {0: b'{"speed": 0.2, "yaw_rate": 0.5}', 40: b'{"speed": -0.1, "yaw_rate": 0}'}

    class Phone:  # sends at the run's own (virtual) time, through a real socket
        @property
        def timed_out(self) -> bool:
            return udp.timed_out

        def __call__(self, t: float) -> Any:
            k = round(t * rate)
            if k in sent:
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
                    out.sendto(sent[k], ("127.0.0.1", udp.port))
                time.sleep(0.01)  # the datagram reaches the socket before it is read
            return udp(t)

    backend = SimulatedBackend(TURNING, None, x0=np.zeros(6), rate=rate, duration=1.0,
                               substeps=5, actuator=Saturation(0.5))
    try:
        Runtime(backend, None, DriveController(TURNING), rate=rate, clock=VirtualClock(),
                reference=udp, watchdog=Watchdog(max_late=1e4), log=tmp_path / "u.uplog").run(
                    0.0)  # an empty run: the header alone
        read_empty = read_log(tmp_path / "u.uplog")
        assert read_empty.meta["command_source"] == "udp"
        backend = SimulatedBackend(TURNING, None, x0=np.zeros(6), rate=rate, duration=1.0,
                                   substeps=5, actuator=Saturation(0.5))
        run = Runtime(backend, None, DriveController(TURNING), rate=rate, clock=VirtualClock(),
                      reference=Phone(), watchdog=Watchdog(max_late=1e4),
                      log=tmp_path / "p.uplog").run(1.0)
    finally:
        udp.close()
    assert run.status == "completed"
    log = read_log(tmp_path / "p.uplog")
    assert log.meta["command_source"] == "function"
    r = log.columns("r")
    assert [c for c in log.meta["columns"] if c.startswith("r[")] == ["r[speed]",
                                                                      "r[yaw_rate]"]
    np.testing.assert_array_equal(r[:40], np.tile([0.2, 0.5], (40, 1)))
    np.testing.assert_array_equal(r[40:81], np.tile([-0.1, 0.0], (41, 1)))  # 0.2 s held
    np.testing.assert_array_equal(r[81:], 0.0)  # timed out: stopped, balancing
    timed_out = (log.data["flags"].astype(int) & FLAG_COMMAND_TIMEOUT) != 0
    assert not timed_out[:81].any() and timed_out[81:].all()
    assert udp.timed_out and udp.received == 2


def test_a_real_time_run_runs_under_sched_fifo_where_allowed_and_gives_it_back(
        tmp_path: Path) -> None:
    """Issue 24: under the ordinary scheduler, with both cores busy, the turning robot's
    `run --sim` tripped its watchdog 3 times in 10 (a tick 11-17 ms late: the scheduler's
    slices, or its log's writer preempted while holding the GIL). Now the loop, its watchdog
    and its log's writer run under SCHED_FIFO where the system allows it (measured 10 of 10,
    lateness max 0.56 ms, with the same load), the timing table says which, and the
    process's scheduling is given back after. The loop's own thread is asked, each tick."""
    import os

    from upright.runtime import RealClock
    from upright.runtime.loop import REALTIME_PRIORITY

    seen: list[int] = []

    class Asking:  # the LQR, asking the scheduler each tick what it runs under
        def __init__(self, inner: Any) -> None:
            self.inner = inner
            self.K, self.dt = inner.K, getattr(inner, "dt", None)

        def reset(self) -> None:
            self.inner.reset()

        def step(self, *args: Any) -> Any:
            seen.append(os.sched_getscheduler(0))
            return self.inner.step(*args)

    config = parse_config({})
    runtime = simulated_runtime(config, "lqr", virtual=False, log=tmp_path / "rt.uplog")
    runtime.controller = Asking(runtime.controller)
    runtime.watchdog = Watchdog(max_late=1e5)
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    assert isinstance(runtime.clock, RealClock)
    run = runtime.run(0.2)
    scheduling = run.timing()["scheduling"]
    after = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    assert after == before  # given back
    if scheduling == f"SCHED_FIFO {REALTIME_PRIORITY}":
        assert set(seen[1:]) == {os.SCHED_FIFO}  # every tick (the warm-up is before)
    else:  # a container without CAP_SYS_NICE: said, and the loop runs anyway
        assert scheduling.startswith("ordinary (real-time not permitted") and set(seen) == {
            before[0]}
    assert run.status == "completed" and len(seen) > 30


def test_where_real_time_is_not_permitted_the_run_says_so_and_runs(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    from upright.runtime.loop import _realtime

    def refuse(*args: Any) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with _realtime(50) as scheduling:
        assert os.sched_getscheduler(0) != os.SCHED_FIFO
    assert scheduling == ("ordinary (real-time not permitted: Operation not permitted; run as "
                          "root, or give the user CAP_SYS_NICE or an rtprio limit)")
