"""upright studio without a browser: the workspace (the user's document, check's messages),
what a change re-computes (against the command line's own numbers), the live view's log
follower, ring and pad. The page itself: tests/test_studio_browser.py."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from upright.app.template import config_template
from upright.config.parse import parse_config
from upright.errors import ConfigError
from upright.runtime.commands import parse_command
from upright.runtime.telemetry import LogFollower, TelemetryLog, read_log
from upright.studio.live import Pad, Ring
from upright.studio.workspace import Workspace, controls_of, evaluate


def _check_line(tmp_path: Path, name: str, text: str) -> str:
    """What ``upright check`` prints for ``text`` saved as ``name``, its prefix off."""
    (tmp_path / name).write_text(text, encoding="utf-8")
    done = subprocess.run([sys.executable, "-m", "upright_cli", "check", name],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    return done.stderr.strip().removeprefix("upright: error: ")


def test_a_change_keeps_the_files_comments_and_is_what_check_reads() -> None:
    space = Workspace(config_template("seed"), source="seed.toml")
    space.set("lqr.R", 2.5)
    space.set("lqr.Q[2]", 40.0)
    text = space.text()
    assert "R = 2.5   # input weight" in text  # the comment and its spacing kept
    assert "Q = [1.0, 1.0, 40.0, 1.0]" in text
    # every other line as it was
    before = config_template("seed").splitlines()
    after = text.splitlines()
    assert len(before) == len(after)
    assert sum(a != b for a, b in zip(before, after, strict=True)) == 2
    config = parse_config(tomllib.loads(text))
    assert float(config.R[0, 0]) == 2.5 and float(config.Q[2, 2]) == 40.0


@pytest.mark.parametrize(("key", "value"), [("lqr.R", -1.0), ("robot.com_height", 0.0),
                                            ("scenario.rate", -5.0)])
def test_an_invalid_value_gives_checks_own_message_and_leaves_the_document(
        tmp_path: Path, key: str, value: float) -> None:
    space = Workspace(config_template("seed"), source="seed.toml")
    good = space.text()
    with pytest.raises(ConfigError) as error:
        space.set(key, value)
    assert space.text() == good  # the document is as it was
    bad = Workspace(good, source="seed.toml")
    node, name, _ = bad._node(key)  # the same edit, written to a file for check
    node[name] = value
    assert str(error.value) == _check_line(tmp_path, "seed.toml", bad.text())


def test_the_controls_are_the_documents_numbers_with_their_units() -> None:
    import tomlkit

    document = tomlkit.parse(config_template("hobby"))
    controls = {c.key: c for c in controls_of(document)}
    for key in ("wheeled_robot.com_height", "lqr.Q[0]", "lqr.R", "scenario.rate",
                "estimator.kind", "sensors.imu.height", "motor.preset", "battery.voltage"):
        assert key in controls, key
    assert controls["lqr.R"].log and controls["lqr.R"].value == 100.0
    assert controls["wheeled_robot.com_height"].unit == "m"
    assert controls["estimator.kind"].choices is not None
    assert "ekf" in controls["estimator.kind"].choices
    assert controls["motor.preset"].choices is not None


@pytest.mark.parametrize("robot", ["seed", "hobby"])
def test_the_view_is_the_command_lines_numbers(robot: str) -> None:
    """The margins are design's rows for the estimator's loop, the run is simulate's, the
    gains are the LQR's and the closed-loop poles are the loop's eigenvalues."""
    from upright.robust.loops import loop_margins

    space = Workspace(config_template(robot), source=f"{robot}.toml")  # type: ignore[arg-type]
    config = space.config
    view = evaluate(config)
    row = next(r for r in loop_margins(config) if r["loop"] == "ekf")
    assert view.loop_name == row["name"]
    for key in ("gain_down", "gain_up", "phase_deg", "delay_s", "disk_alpha"):
        assert view.margins[key] == pytest.approx(row[key], rel=1e-5), key
    run = config.run("lqr")
    assert view.run["reason"] == run.reason
    peak = float(np.degrees(np.max(np.abs(run.x[:, 2]))))
    assert view.run["peak_tilt_deg"] == pytest.approx(peak, rel=1e-12)
    assert view.gains == pytest.approx(np.asarray(config.lqr().K).ravel(), rel=1e-5)
    # the largest closed-loop pole below 1: the stable loop the margins call stable
    assert max(math.hypot(*p) for p in view.closed_poles) < 1.0
    # the Nyquist curve is L on the Bode's frequencies: |L| in dB matches
    re, im = np.array(view.nyquist["re"]), np.array(view.nyquist["im"])
    assert 20 * np.log10(np.hypot(re, im)) == pytest.approx(view.bode["mag_db"], abs=1e-3)
    json.dumps(view.as_dict(), allow_nan=False)  # plain, finite JSON for the page


def test_a_heavier_weight_on_the_input_slows_the_closed_loop() -> None:
    """What the R slider shows: a larger R, a gentler design (its fastest pole slower)."""
    space = Workspace(config_template("seed"), source="seed.toml")
    fast = evaluate(space.config)
    slow = evaluate(space.set("lqr.R", 100.0))
    assert max(abs(k) for k in slow.gains) < max(abs(k) for k in fast.gains)
    assert slow.margins != fast.margins


def test_the_follower_reads_a_log_being_written_as_read_log_reads_it(tmp_path: Path) -> None:
    path = tmp_path / "run.uplog"
    follower = LogFollower(path)
    rows, _ = follower.poll()
    assert rows.shape[0] == 0  # not there yet
    got = []
    with TelemetryLog(path, ["t", "a"], {"rate": 100.0}, block_rows=7) as log:
        for k in range(100):
            log.row(np.array([k / 100.0, math.sin(k)]))
            if k % 13 == 0:
                log.event({"kind": "note", "k": k})
            if k % 10 == 0:
                got.append(follower.poll()[0])
    log.close()
    got.append(follower.poll()[0])
    table = np.vstack(got)
    whole = read_log(path)
    assert table[:, 0] == pytest.approx(whole.data["t"], abs=0)
    assert table.shape[0] == 100


def test_the_follower_refuses_a_damaged_block(tmp_path: Path) -> None:
    path = tmp_path / "run.uplog"
    with TelemetryLog(path, ["t"], {"rate": 100.0}, block_rows=5) as log:
        for k in range(20):
            log.row(np.array([float(k)]))
    raw = bytearray(path.read_bytes())
    raw[-3] ^= 0xFF  # a bit flipped in the last block's payload
    path.write_bytes(bytes(raw))
    with pytest.raises(ConfigError, match="does not match its CRC"):
        LogFollower(path).poll()


def test_the_ring_keeps_the_last_rows_in_order() -> None:
    ring = Ring(["t"], 50)
    for start in range(0, 1000, 37):
        ring.push(np.arange(start, start + 37, dtype=float)[:, None])
    held = ring.view()[:, 0]
    assert held.tolist() == list(range(1036 - 50, 1036))
    ring.push(np.arange(2000, 2200, dtype=float)[:, None])  # more than it holds at once
    assert ring.view()[:, 0].tolist() == list(range(2150, 2200))


def test_the_pads_datagrams_are_what_run_udp_reads() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.bind(("127.0.0.1", 0))
        listener.settimeout(5)
        pad = Pad(listener.getsockname()[1])
        pad.send(0.25, -1.5)
        assert parse_command(listener.recv(4096)) == (0.25, -1.5)
        pad.close()


def test_studio_refuses_a_port_in_use_and_a_bad_config_in_one_line(tmp_path: Path) -> None:
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        done = subprocess.run([sys.executable, "-m", "upright_cli", "studio", "--port",
                               str(port)], capture_output=True, text=True, timeout=120,
                              cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"upright: error: --port {port}: cannot listen on 127.0.0.1:{port} (Address already "
        "in use); choose another --port"]
    (tmp_path / "bad.toml").write_text("[lqr]\nR = -1.0\n")
    done = subprocess.run([sys.executable, "-m", "upright_cli", "studio", "bad.toml"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.strip() == ("upright: error: bad.toml: lqr.R = -1.0: expected a "
                                   "positive definite matrix (R > 0)")


def _nmea(values: list[float]) -> bytes:
    body = ",".join(f"{v:.6g}" for v in values)
    check = 0
    for byte in body.encode():
        check ^= byte
    return f"{body}*{check:02X}\r\n".encode()


def test_the_sketchs_serial_telemetry_streams_into_the_live_view() -> None:
    """A pseudo-terminal as the Arduino: its boot line, the header, rows with their NMEA
    check (one corrupted); the live view gets each good row once, the accelerometer's tilt,
    the gyro, the duty and the battery, and the port going away ends it."""
    import os
    import tty

    from upright.studio.live import LiveRun

    master, slave = os.openpty()
    tty.setraw(slave)
    live = LiveRun.serial(os.ttyname(slave), 115200)
    names = ["t", "accel_fwd", "accel_up", "gyro", "encoder", "duty", "battery"]
    os.write(master, b"upright sketch booting\r\n" + ",".join(names).encode() + b"\r\n")
    sent = []
    for k in range(120):
        theta = 0.05 * math.sin(k / 10)
        row = [k / 50, 9.81 * math.sin(theta), 9.81 * math.cos(theta), 0.1 * k, float(k),
               0.01 * k, 11.5]
        line = _nmea(row)
        if k == 60:
            line = line.replace(b",", b";", 1)  # a byte lost on the wire: its check fails
        else:
            sent.append((row, theta))
        os.write(master, line)
    deadline = time.monotonic() + 10
    while live.rows < len(sent) and time.monotonic() < deadline:
        live.poll()
        time.sleep(0.01)
    assert live.rows == len(sent) == 119
    data = live.series(points=1000)
    assert data["t"] == pytest.approx([r[0] for r, _ in sent])
    assert data["x_hat[2]"] == pytest.approx([th for _, th in sent], abs=1e-5)
    assert data["x_hat[3]"] == pytest.approx([r[3] for r, _ in sent])
    assert data["u_applied[0]"] == pytest.approx([r[5] for r, _ in sent])
    assert live.follower.stream.malformed == 1
    os.close(master)  # the cable pulled
    live.poll()
    assert "the port went away" in live.follower.ended["reason"]
    live.stop()
    os.close(slave)


def test_the_runtimes_log_keeps_the_estimators_innovations_as_the_simulator_does(
        tmp_path: Path) -> None:
    """What the live view plots: the EKF's innovation a channel, logged each tick by the
    runtime, bit for bit the simulator's diagnostics of the same run (nan where it skipped)."""
    from upright.app.runtime_setup import simulated_runtime
    from upright.studio.live import LiveRun

    config = parse_config(tomllib.loads(config_template("hobby")))
    simulated_runtime(config, virtual=True, log=tmp_path / "run.uplog").run(3.0)
    log = read_log(tmp_path / "run.uplog")
    run = config.run("lqr", engine="python")
    channels = run.meta["channels"]
    logged = np.column_stack([log.data[f"innovation[{c}]"] for c in channels])
    expected = run.diagnostics["innovation"][:len(logged)]
    assert np.array_equal(logged, expected, equal_nan=True)
    assert np.isfinite(logged).mean() > 0.9  # not a column of nan
    live = LiveRun(tmp_path / "run.uplog")
    live.poll()
    shown = live.series(points=10_000)
    assert np.array_equal(np.array(shown["innovation[gyro]"], float),
                          logged[-len(shown["innovation[gyro]"]):, channels.index("gyro")],
                          equal_nan=True)
