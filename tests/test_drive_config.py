"""The robot that turns from a config file and the command line: ``[wheeled_robot]
track_width``, ``[drive]``, ``[[command]]``; ``simulate``, ``design``, ``compare``, and ``run``
driven by a CSV, by UDP datagrams and by keys through a pseudo-terminal."""

from __future__ import annotations

import json
import math
import os
import pty
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from upright import simulate
from upright.actuate.motors import BatteryMonitor, MotorDrive
from upright.actuate.pwm import PwmMapper, damped_model
from upright.actuate.safety import Safety
from upright.app.cli import main
from upright.config.build import parse_config
from upright.control.drive import DriveCascade, DriveController, DriveLimits
from upright.errors import ConfigError, ParameterError
from upright.interfaces import Bounds
from upright.presets import HOBBY, HOBBY_TURNING, TURNING_Q, TURNING_R
from upright.runtime.commands import ScriptCommands
from upright.runtime.telemetry import read_log
from upright.sim.metrics import metrics

TURNING: dict[str, Any] = {
    "wheeled_robot": {"track_width": 0.16, "gear_friction": 1e-3},
    "scenario": {"duration": 4.0, "substeps": 5, "x0": [0.0, 0.0, 0.0, 0.0]},
    "disturbance": [],
    "command": [{"time": 0.2, "speed": 0.3}, {"time": 1.5, "speed": 0.3, "yaw_rate": 1.0},
                {"time": 3.0}],
}
"""The hobby robot with its 16 cm track on its motors, told to go, turn and stop."""

ROWS = [[0.0, 0.0, 0.0], [0.2, 0.3, 0.0], [1.5, 0.3, 1.0], [3.0, 0.0, 0.0]]
"""TURNING's commands as ScriptCommands rows (before the first: stopped)."""


def write(tmp_path: Path, data: dict[str, Any], name: str = "turning.toml") -> Path:
    lines = [f"{table} = []" for table, body in data.items() if body == []]  # before tables

    def value(v: Any) -> str:
        return json.dumps(v) if not isinstance(v, bool) else str(v).lower()

    for table, body in data.items():
        if isinstance(body, list):
            for row in body:
                lines.append(f"[[{table}]]")
                lines += [f"{k} = {value(v)}" for k, v in row.items()]
            continue
        plain = {k: v for k, v in body.items() if not isinstance(v, dict)}
        lines.append(f"[{table}]")
        lines += [f"{k} = {value(v)}" for k, v in plain.items()]
        for sub, inner in body.items():
            if isinstance(inner, dict):
                lines.append(f"[{table}.{sub}]")
                lines += [f"{k} = {value(v)}" for k, v in inner.items()]
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_config_builds_the_library_loop_bit_for_bit() -> None:
    # a track width makes the robot that turns; [[command]] rows its reference; the motors
    # one a wheel through a PWM mapper a duty each
    config = parse_config(TURNING)
    assert config.turning and config.controllers == ("lqr", "cascade")
    assert config.robot == HOBBY_TURNING
    run = config.run("lqr", sensed=False)
    limits = DriveLimits.for_motors(HOBBY.motor, HOBBY.battery.open_circuit, 0.04)
    damped = damped_model(HOBBY_TURNING, HOBBY.motor, 2)
    mapper = PwmMapper(DriveController(HOBBY_TURNING, TURNING_Q, TURNING_R, limits=limits,
                                       model=damped), HOBBY.motor,
                       11.1, 0.04, motors=2, half_track=0.08)
    fixed = BatteryMonitor(kind="fixed", voltage=11.1)  # [hardware]'s default belief
    by_hand = simulate(HOBBY_TURNING, mapper, x0=np.zeros(6), duration=4.0, substeps=5,
                       actuator=MotorDrive(HOBBY.motor, HOBBY.battery, 0.04, motors=2,
                                           monitor=fixed),
                       reference=ScriptCommands(ROWS))
    np.testing.assert_array_equal(run.x, by_hand.x)
    np.testing.assert_array_equal(run.pose, by_hand.pose)
    assert run.x.shape[1] == 6 and run.u_cmd.shape[1] == 2
    # by 1.5 s it has gone about as far as 1.1 s at 0.3 m/s take it (1 ms physics steps;
    # measured 0.333 m: it rolls back to lean into the start)
    assert run.x[1500, 0] == pytest.approx(0.3 * 1.1, abs=0.05)
    assert run.x[-1, 4] == pytest.approx(1.5, abs=0.1)  # turned 1.5 s at 1 rad/s
    assert config.run("cascade", sensed=False).status == "completed"


def test_the_default_weights_and_limits_are_the_drive_controllers() -> None:
    config = parse_config(TURNING)
    controller = DriveController(HOBBY_TURNING, TURNING_Q, TURNING_R,
                                 model=damped_model(HOBBY_TURNING, HOBBY.motor, 2))
    np.testing.assert_array_equal(config.Q, np.diag(TURNING_Q))
    np.testing.assert_array_equal(config.R, np.diag(TURNING_R))
    law = config.controller("lqr").inner  # under the PWM mapper
    np.testing.assert_allclose(law.K, controller.K, rtol=1e-12)
    # 35% of the torque kept for balance caps the speed (at the full battery's 12.6 V)
    assert config.drive_limits().max_speed == pytest.approx(0.631, abs=1e-3)
    given = parse_config({**TURNING, "drive": {"max_speed": 0.4, "max_yaw_rate": 2.0,
                                               "leash": 0.1},
                          "lqr": {"Q": [1, 1, 20, 1, 2, 1], "R": 50.0}})
    assert given.drive_limits().max_speed == 0.4 and given.drive_limits().max_yaw_rate == 2.0
    assert given.controller("lqr").inner.leash == 0.1
    assert given.R.tolist() == [[50.0, 0.0], [0.0, 50.0]] and given.Q[2, 2] == 20.0
    cascade = given.controller("cascade").inner
    assert isinstance(cascade, DriveCascade) and cascade.shaper.limits.max_speed == 0.4


def test_every_estimator_carries_the_heading() -> None:
    # sensors with the turning robot: a gyro z and an encoder a wheel; each of the
    # two-wheeler's estimators on the pitch, the heading from the wheels and the gyro
    data = {**TURNING, "sensors": {"imu": {"height": 0.12},
                                   "encoder": {"counts_per_rev": 48, "gear_ratio": 46.85,
                                               "wheel_radius": 0.04}},
            "scenario": {**TURNING["scenario"], "seed": 4}}
    config = parse_config(data)
    for kind in ("ekf", "kalman", "steady_kalman"):
        run = config.run("lqr", estimator=kind)
        truth = run.diagnostics["x_true"]
        assert run.status == "completed", kind
        assert np.abs(run.x_hat[:, 4] - truth[:, 4]).max() < math.radians(1.0), kind
        assert np.abs(run.x_hat[:, 5] - truth[:, 5]).max() < 0.1, kind
        pose_hat = run.diagnostics["pose_hat"]
        assert np.hypot(*(pose_hat[-1] - run.pose[-1])).max() < 0.02, kind


def test_design_json_of_the_turning_robot(capsys: pytest.CaptureFixture[str],
                                          tmp_path: Path) -> None:
    path = write(tmp_path, TURNING)
    assert main(["design", str(path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    K = np.array(report["lqr"]["K"])
    designed = DriveController(HOBBY_TURNING, TURNING_Q, TURNING_R,
                               model=damped_model(HOBBY_TURNING, HOBBY.motor, 2))
    np.testing.assert_allclose(K, designed.K, rtol=1e-12)
    assert np.array(report["B"]).shape == (6, 2)
    assert report["controllability"]["rank"] == 6
    duty = np.array(report["motor"]["duty_gain"])
    assert duty.shape == (2, 6)
    # the turn's gains are opposite on the two wheels, the balance's the same
    np.testing.assert_allclose(duty[0, :4], duty[1, :4], rtol=1e-12)
    assert duty[0, 5] == pytest.approx(-duty[1, 5]) and duty[0, 5] != 0.0


def test_simulate_and_compare_the_turning_robot(capsys: pytest.CaptureFixture[str],
                                                tmp_path: Path) -> None:
    path = write(tmp_path, TURNING)
    out = tmp_path / "sim"
    assert main(["simulate", str(path), "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["status"] == "completed" and result["metrics"]["cost"] is None
    run = parse_config(TURNING).run("lqr")
    values = metrics(run)
    # the effort is both wheels' duties squared, held over each physics step
    u = run.u
    by_hand = float(np.sum((u[:-1, 0] ** 2 + u[:-1, 1] ** 2) * np.diff(run.t)))
    assert values.effort == pytest.approx(by_hand, rel=1e-12)
    assert result["metrics"]["effort"] == pytest.approx(by_hand, rel=1e-12)
    png = (out / "plot.png").read_bytes()
    assert png.startswith(b"\x89PNG")
    assert main(["compare", str(path), "--out", str(tmp_path / "cmp"), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["metrics"]
    assert set(rows) == {"lqr", "cascade"}
    code = main(["simulate", str(path), "--controller", "pid", "--out", str(tmp_path / "p")])
    err = capsys.readouterr().err
    assert code == 2 and "has lqr and cascade" in err and len(err.strip().splitlines()) == 1


def test_safety_cuts_both_motors() -> None:
    guard = Safety(DriveController(HOBBY_TURNING), tilt_cutoff=math.radians(30),
                   hold_time=0.0)
    bounds = Bounds(lower=np.full(2, -1.0), upper=np.full(2, 1.0))
    x = np.array([0.0, 0.0, math.radians(40), 0.0, 0.0, 0.0])
    u = guard.step(x, 0.005, bounds, (0.3, 0.0))
    assert u.shape == (2,) and not u.any() and guard.tripped
    assert guard.expected_input(np.array([0.4, -0.2])).tolist() == [0.0, 0.0]


def test_run_from_a_csv_is_simulate_with_those_commands(tmp_path: Path) -> None:
    path = write(tmp_path, {**TURNING, "command": []})
    csv = tmp_path / "drive.csv"
    csv.write_text("time,speed,yaw_rate\n" + "".join(f"{t},{v},{w}\n" for t, v, w in ROWS))
    log = tmp_path / "run.uplog"
    assert main(["run", str(path), "--sim", "--virtual", "--log", str(log),
                 "--commands", str(csv)]) == 0
    logged = read_log(log).to_result()
    sim = parse_config(TURNING).run("lqr", sensed=False, reference=ScriptCommands(ROWS))
    assert logged.x.shape[1] == 6
    np.testing.assert_array_equal(logged.x_hat[-1], sim.x_hat[-1])
    # the log keeps the state, not the pose: dead-reckoned from it, within a millimetre
    assert np.hypot(*(logged.pose[-1] - sim.pose[-1])) < 1e-3


@pytest.mark.parametrize(("text", "message"), [
    ("time,speed,yaw_rate\n0,0.3\n", "line 2"),
    ("0,0.3,0\nx,1,2\n", "line 2"),
    ("0,0.3,nan\n", "finite"),
    ("1,0.3,0\n0,0,0\n", "increasing"),
    ("# nothing\n", "at least one row"),
])
def test_a_bad_command_file_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     text: str, message: str) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text(text)
    with pytest.raises(ParameterError, match=message):
        ScriptCommands.from_csv(csv)
    path = write(tmp_path, TURNING)
    code = main(["run", str(path), "--sim", "--virtual", "--log", str(tmp_path / "l"),
                 "--commands", str(csv)])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(("argv", "message"), [
    (["--udp", "5005", "--command-timeout", "1"], "takes gains only"),  # the seed's robot
    (["--teleop"], "stdin"),  # no terminal under pytest
    (["--command-timeout", "1"], "--teleop or --udp"),
    (["--udp", "70000"], "--udp 70000: expected a UDP port"),
])
def test_bad_command_flags_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        argv: list[str], message: str) -> None:
    config = [] if argv[0] == "--udp" and argv[1] == "5005" else [str(write(tmp_path, TURNING))]
    code = main(["run", *config, "--sim", "--log", str(tmp_path / "l"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


LATE_OK = {"max_late": 1e5}
"""Real-time runs on a shared test machine: ticks may start late without the watchdog stopping
the motors (what these tests check is the commands, not the timing)."""


def _command(argv: list[str], **kwargs: Any) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "upright", *argv], env=env, **kwargs)


def test_upright_run_udp_drives_it_and_silence_stops_it(tmp_path: Path) -> None:
    path = write(tmp_path, {**TURNING, "command": [], "runtime": LATE_OK, "scenario": {
        **TURNING["scenario"], "duration": 10.0}})
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    log = tmp_path / "udp.uplog"
    process = _command(["run", str(path), "--sim", "--udp", str(port), "--duration", "5",
                        "--command-timeout", "0.5", "--log", str(log)],
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert process.stderr is not None
    banner = process.stderr.readline().decode()  # printed once it listens
    assert f"udp://127.0.0.1:{port}" in banner
    start = time.monotonic()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
        while time.monotonic() - start < 1.5:  # a phone app at 20 Hz for 1.5 s, then silence
            out.sendto(b'{"speed": 0.3, "yaw_rate": 0.5}', ("127.0.0.1", port))
            time.sleep(0.05)
    out, err = (text.decode() for text in process.communicate(timeout=30))
    assert process.returncode == 0, out + err
    run = read_log(log).to_result()
    v, psi = run.x_hat[:, 1], run.x_hat[:, 4]
    assert v.max() > 0.2 and psi.max() > 0.3  # it drove and turned
    # then the silence stopped it, upright all along: no turn, and over the last 2 s it
    # moved less than a third of what 0.3 m/s would take it (the motors' Coulomb friction
    # holds it, then lets it slip back towards where the reference stopped)
    assert abs(run.x_hat[-1, 5]) < 0.05 and abs(run.x_hat[-1, 0] - run.x_hat[-400, 0]) < 0.2
    assert np.abs(run.x_hat[:, 2]).max() < 0.25


def test_upright_run_teleop_through_a_pseudo_terminal(tmp_path: Path) -> None:
    path = write(tmp_path, {**TURNING, "command": [], "runtime": LATE_OK})
    log = tmp_path / "keys.uplog"
    leader, follower = pty.openpty()
    process = _command(["run", str(path), "--sim", "--teleop", "--duration", "5",
                        "--command-timeout", "1.0", "--log", str(log)],
                       stdin=follower, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    os.close(follower)
    assert process.stderr is not None
    assert "arrow keys" in process.stderr.readline().decode()
    for _ in range(3):  # ↑ three times (0.3 m/s), then ← (0.5 rad/s)
        os.write(leader, b"\x1b[A")
        time.sleep(0.05)
    os.write(leader, b"\x1b[D")
    threading.Event().wait(0.5)
    os.write(leader, b"\x1b[D")  # one more key, then the dead man's second runs out
    out, err = (text.decode() for text in process.communicate(timeout=30))
    os.close(leader)
    assert process.returncode == 0, out + err
    # the live status line (a line a second on a pipe): the command as the keys set it, the
    # dead man's handle counting down, then saying it stopped the robot
    status = [line for line in err.splitlines() if line.startswith("t ")]
    assert len(status) >= 3, err
    assert any("command +0.30 m/s +1.00 rad/s" in line and "stops in" in line
               for line in status), err
    assert "no key for 1 s: stopped" in status[-1] and "command 0 (stopped)" in status[-1]
    assert all("tilt " in line and "speed " in line and "battery " in line for line in status)
    run = read_log(log).to_result()
    v = run.x_hat[:, 1]
    assert v.max() > 0.2 and run.x_hat[:, 5].max() > 0.5  # drove and turned
    # the dead man's handle stopped it, balancing (as the UDP test's silence does)
    assert abs(run.x_hat[-1, 5]) < 0.05 and abs(run.x_hat[-1, 0] - run.x_hat[-400, 0]) < 0.2
    assert np.abs(run.x_hat[:, 2]).max() < 0.25


def test_init_turning_is_a_square_the_config_drives(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "turning.toml"
    assert main(["init", "--robot", "turning", str(path)]) == 0
    assert main(["check", str(path)]) == 0
    capsys.readouterr()
    from upright.config.build import load_config

    config = load_config(path)
    square = ScriptCommands.square(side=1.0, speed=0.3)
    assert config.turning and config.scenario is not None and not config.scenario.disturbances
    np.testing.assert_allclose(config.commands.table, square.table[1:], atol=1e-6)  # (0, 0) first
    assert config.scenario.duration > square.duration + 2.0  # time to come to rest


def test_demo_of_a_turning_config_drives_its_course(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    # a small square (30 cm at 0.3 m/s, turns at 90°/s) through the hobby demo's full stack:
    # MPU-6050, 48-count encoders, EKF + odometry, PWM, two motors on the battery
    from PIL import Image

    from upright.app.demo import _course_config

    square = ScriptCommands.square(side=0.3, speed=0.3, yaw_rate=math.pi / 2)
    data = _course_config()
    data["command"] = [{"time": float(t), "speed": float(v), "yaw_rate": float(w)}
                       for t, v, w in square.table[1:]]
    data["scenario"] = {**data["scenario"], "duration": math.ceil(square.duration) + 3.0}
    path = write(tmp_path, data)
    out = tmp_path / "demo"
    assert main(["demo", str(path), "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    names = {Path(f).name for f in result["files"]}
    assert names >= {"course.png", "course.gif", "report.md", "report.html", "run.npz"}
    row = result["metrics"]["course (LQR + EKF)"]
    assert row["fell"] is False
    from upright.sim.results import SimResult

    run = SimResult.load(out / "run.npz")
    miss = math.hypot(*run.pose[-1])
    turned = abs(math.remainder(run.x[-1, 4], 2 * math.pi))
    # it came round (the done-when numbers of the 1 m square are test_commands.py's; this one
    # turns at 90°/s and has 3 s to settle its last turn against the motors' friction)
    assert miss < 0.1 and turned < math.radians(5)
    assert run.pose[:, 0].max() > 0.25 and run.pose[:, 1].max() > 0.25  # it went round
    report = (out / "report.md").read_text()
    assert f"within {100 * miss:.1f} cm and {math.degrees(turned):.2f}°" in report
    with Image.open(out / "course.gif") as gif:  # a side view and a top view, 5 frames a second
        assert gif.size == (640, 272) and gif.n_frames == math.floor(run.t[-1] * 5 + 1e-9)


def test_waypoints_are_driven_to_in_turn() -> None:
    # a plan of turns on the spot and straights (the commands alone), which the robot's
    # position and heading loops hold it to: it passes within 2 cm of every point
    points = [(1.0, 0.0), (1.0, 0.6), (0.2, 0.2)]
    plan = ScriptCommands.waypoints(points, speed=[0.3, 0.4, 0.3])
    legs = [1.0, 0.6, math.hypot(0.8, 0.4)]
    turns = [math.pi / 2, math.pi / 2 + math.atan2(0.4, 0.8)]  # left 90°, left 116.6°
    straights = plan.table[plan.table[:, 1] > 0]
    ends = plan.table[np.flatnonzero(plan.table[:, 1] > 0) + 1, 0]
    np.testing.assert_allclose((ends - straights[:, 0]) * straights[:, 1], legs, rtol=1e-12)
    spins = np.flatnonzero(plan.table[:, 2] != 0)
    np.testing.assert_allclose((plan.table[spins + 1, 0] - plan.table[spins, 0])
                               * plan.table[spins, 2], turns, rtol=1e-12)
    data = {**TURNING, "command": [], "waypoint": [
        {"x": 1.0, "y": 0.0}, {"x": 1.0, "y": 0.6, "speed": 0.4}, {"x": 0.2, "y": 0.2}],
        "scenario": {**TURNING["scenario"], "duration": math.ceil(plan.duration) + 3.0}}
    config = parse_config(data)
    np.testing.assert_array_equal(config.commands.table, plan.table)
    run = config.run("lqr")
    assert run.status == "completed"
    for point in points:
        assert np.hypot(*(run.pose - np.array(point)).T).min() < 0.02, point
    final_heading = math.pi / 2 + turns[1]
    assert abs(math.remainder(run.x[-1, 4] - final_heading, 2 * math.pi)) < math.radians(3)
    with pytest.raises(ParameterError, match="one or more"):
        ScriptCommands.waypoints([])
    with pytest.raises(ParameterError, match=r"speed\[1\]"):
        ScriptCommands.waypoints(points, speed=[0.3, 0.0, 0.3])


def test_waypoints_beyond_the_drive_limits_are_planned_within_them(
        capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 24: the plan was timed at the waypoint's yaw rate (5 rad/s) while the drive held
    the robot to its max_yaw_rate (3): a 90° turn came out 54° and the later legs went the
    wrong way (it missed (1, 1) by 0.47 m and (0, 1) by 1.0 m). Each leg's own yaw_rate is
    used (only the first one was) and check says which are beyond the limits."""
    points = [(1.0, 0.0, 0.3, 5.0), (1.0, 1.0, 0.3, 5.0), (0.0, 1.0, 0.3, 1.0)]
    rows = [{"x": x, "y": y, "speed": v, "yaw_rate": w} for x, y, v, w in points]
    config = parse_config({**TURNING, "command": [], "waypoint": rows,
                           "drive": {**TURNING.get("drive", {}), "max_yaw_rate": 3.0},
                           "scenario": {**TURNING["scenario"], "duration": 20.0}})
    plan = config.commands
    spins = np.flatnonzero(plan.table[:, 2] != 0)
    np.testing.assert_allclose(plan.table[spins, 2], [3.0, 1.0])  # capped, then its own
    np.testing.assert_allclose((plan.table[spins + 1, 0] - plan.table[spins, 0])
                               * plan.table[spins, 2], [math.pi / 2, math.pi / 2], rtol=1e-12)
    run = config.run("lqr", sensed=False)
    for x, y, _, _ in points:
        assert np.hypot(*(run.pose - np.array([x, y])).T).min() < 0.05, (x, y)
    warned = config.warnings()
    assert [w.split(":")[0] for w in warned] == ["waypoint[0].yaw_rate = 5",
                                                 "waypoint[1].yaw_rate = 5"]
    assert "beyond what the drive lets the robot reach (3)" in warned[0]


def test_a_command_that_would_tip_it_over_is_said_and_limited(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # 0.6 m/s at 12 rad/s asks 7.2 m/s² sideways: beyond g b / h = 5.95 m/s², the inner wheel
    # would lift; 2 m/s is beyond what the motors give while balancing
    data = {**TURNING, "command": [{"time": 0.2, "speed": 0.6, "yaw_rate": 12.0},
                                   {"time": 1.5, "speed": 2.0}, {"time": 3.0}]}
    config = parse_config(data)
    tip = HOBBY_TURNING.lateral_limit()
    assert tip == pytest.approx(9.81 * 0.08 / ((0.9 * 0.14 + 0.08 * 0.04) / 0.98))
    warnings = config.warnings()
    assert len(warnings) == 3 and "would tip the robot over sideways" in warnings[0]
    assert "max_speed (0.631)" in warnings[2]
    path = write(tmp_path, data)
    assert main(["check", str(path)]) == 0
    err = capsys.readouterr().err
    assert err.count("upright: warning: ") == 3 and f"{tip:.3g} m/s²" in err
    run = config.run("lqr", sensed=False)  # obeyed as far as the limits allow, and it stays up
    assert run.status == "completed"
    lateral = np.abs(run.x[:, 1] * run.x[:, 5])
    assert lateral.max() < 0.6 * tip and run.x[:, 1].max() < 0.9


def test_check_warns_of_a_turn_whose_outer_wheel_exceeds_the_top_speed() -> None:
    """Regression: 0.55 m/s at 2.5 rad/s was scaled down without a word (its outer wheel at
    0.55 + 0.08 × 2.5 = 0.75 m/s against a 0.631 m/s top speed)."""
    data = {**TURNING, "command": [{"time": 0.0, "speed": 0.55, "yaw_rate": 2.5}]}
    config = parse_config(data)
    (warning,) = [w for w in config.warnings() if "outer wheel" in w]
    assert warning.startswith("command[0]: its outer wheel would run at 0.75 m/s")
    assert "scaled down by 0.84" in warning
    calm = parse_config({**TURNING, "command": [{"time": 0.0, "speed": 0.3, "yaw_rate": 1.0}]})
    assert not [w for w in calm.warnings() if "outer wheel" in w]


@pytest.mark.parametrize("key", ["command", "waypoint"])
def test_a_config_of_more_rows_than_a_config_holds_is_refused_before_they_are_checked(
        key: str) -> None:
    """Issue 24: 1e6 [[command]] rows took 202 s and 1.1 GB to check; the count is refused
    before any row is validated (a longer script goes in a --commands CSV)."""
    from upright.config.build import MAX_ROWS

    row = {"time": 1.0} if key == "command" else {"x": 1.0, "y": 0.0}
    with pytest.raises(ConfigError, match=rf"{key}: 10,001 rows: expected at most 10,000"):
        parse_config({**TURNING, "command": [], key: [row] * (MAX_ROWS + 1)})


def test_a_teleop_terminal_that_goes_away_ends_the_run_as_its_hang_up(tmp_path: Path) -> None:
    """Issue 24: the terminal of a --teleop run closing (an SSH session dropped, the window
    closed) sends SIGHUP; the run stopped the motors, then restoring the terminal's settings
    (termios.error EIO) and printing the timing table to it (OSError EIO) were an internal
    error, exit 3. Now: exit 128 + 1, the log whole and ending with the hang-up."""
    path = write(tmp_path, {**TURNING, "command": [], "runtime": LATE_OK})
    log = tmp_path / "keys.uplog"
    err = tmp_path / "err.txt"
    leader, follower = pty.openpty()
    name = os.ttyname(follower)

    def controlling_terminal() -> None:  # the pseudo-terminal is the run's own, as a shell's
        os.setsid()
        fd = os.open(name, os.O_RDWR)
        os.dup2(fd, 0)
        os.dup2(fd, 1)
        os.dup2(os.open(err, os.O_WRONLY | os.O_CREAT), 2)

    process = subprocess.Popen(
        [sys.executable, "-m", "upright", "run", str(path), "--sim", "--teleop", "--duration",
         "60", "--log", str(log)], preexec_fn=controlling_terminal,
        env={**os.environ, "PYTHONUNBUFFERED": "1"})
    os.close(follower)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (log.exists() and read_log(log).rows > 50):
        time.sleep(0.05)  # it runs: more than 50 ticks logged
    os.write(leader, b"\x1b[A")
    os.close(leader)  # the terminal goes away: the kernel hangs its session up
    assert process.wait(timeout=60) == 128 + 1, err.read_text()
    assert "internal error" not in err.read_text()
    assert "stopped by SIGHUP" in err.read_text()
    ended = read_log(log)
    assert ended.status == "signal" and ended.end["signal"] == 1


def test_a_two_wheeler_given_its_track_keeps_its_tuning_and_check_says_so(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 25: a hobbyist who adds track_width to the hobby config (to drive it with
    --teleop) met "lqr.Q ... expected 6 numbers", then a refusal from [robust]. Its 4 weights
    now get the turning robot's yaw weights, R one per wheel, and check says both."""
    from upright.config import parse_config
    from upright.presets import TURNING_Q

    path = tmp_path / "hobby.toml"
    assert main(["init", "--robot", "hobby", str(path)]) == 0
    text = path.read_text().replace("wheel_radius = 0.04   # m\n",
                                    "wheel_radius = 0.04   # m\ntrack_width = 0.16   # m\n", 1)
    path.write_text(text)
    capsys.readouterr()
    assert main(["check", str(path)]) == 0
    err = capsys.readouterr().err
    assert "its yaw weights [10.0, 1.0] were added" in err
    assert "`upright robust` refuses this config" in err
    import tomllib

    config = parse_config(tomllib.loads(text))
    assert config.turning
    written = tomllib.loads(text)["lqr"]
    np.testing.assert_array_equal(np.diag(config.Q), [*written["Q"], *TURNING_Q[4:]])
    np.testing.assert_array_equal(np.diag(config.R), [written["R"]] * 2)
    assert main(["robust", str(path), "--out", str(tmp_path / "robust")]) == 2  # robust's own
