"""New gains while the loop runs (the studio's live view sends them): a datagram
``{"gains": K, "ramp": s}`` to ``upright run --udp``, taken at the next tick, reached over the
ramp without a jump in the command (a bumpless transfer), recorded as an event."""

from __future__ import annotations

import json
import socket
import tomllib

import numpy as np
import pytest

from upright.app.runtime_setup import simulated_runtime
from upright.app.template import config_template
from upright.config.parse import parse_config
from upright.control.drive import DriveController
from upright.errors import ParameterError
from upright.runtime.commands import UdpCommands, parse_gains


def _drive(controller: object) -> DriveController:
    block = controller
    while not isinstance(block, DriveController):
        block = block.inner  # type: ignore[attr-defined]
    return block


def _turning(R: float) -> object:
    data = tomllib.loads(config_template("turning"))
    data.setdefault("lqr", {})["R"] = [R, R]
    return parse_config(data)


def test_a_gains_datagram_is_parsed_and_anything_else_refused() -> None:
    K, ramp = parse_gains(json.dumps({"gains": [[1, 2], [3, 4]], "ramp": 0.25}).encode())
    assert K.tolist() == [[1.0, 2.0], [3.0, 4.0]] and ramp == 0.25
    assert parse_gains(b'{"gains": [[1, 2]]}')[1] == 0.5  # the default ramp
    for bad in (b'{"gains": [[1, 2], [3]]}', b'{"gains": [[1, "2"]]}', b'{"gains": []}',
                b'{"gains": [[1e999]]}', b'{"gains": [[1]], "ramp": 0}',
                b'{"gains": [[1]], "ramp": 11}', b'{"gains": [[true]]}', b"[1]", b"\xff",
                b'{"speed": 1, "yaw_rate": 0}'):
        assert parse_gains(bad) is None, bad


def test_the_transfer_moves_the_command_a_step_a_tick_to_the_new_gains() -> None:
    """With the error held, the feedback goes from K_old·e to K_new·e in `ticks` equal
    steps: never a jump of ΔK·e at once."""
    old, new = _drive(_turning(100.0).controller("lqr")), _drive(_turning(400.0).controller(
        "lqr"))
    K_old, K_new = old.K.copy(), new.K.copy()
    e = np.array([0.01, 0.02, 0.03, -0.1, 0.02, 0.05])
    old._rows = [[float(k) for k in row] for row in K_old]
    old.retune(K_new, 10)
    steps = []
    for _ in range(12):
        if old._ramp is not None:
            old._retuned()
        steps.append(np.array(old._rows) @ e)
    expected = [K_old @ e + min(1.0, (i + 1) / 10) * (K_new - K_old) @ e for i in range(12)]
    assert np.allclose(steps, expected, rtol=0, atol=1e-12)
    assert np.array_equal(old.K, K_new)
    jumps = np.abs(np.diff(np.vstack([K_old @ e, *steps]), axis=0))
    assert np.max(jumps) <= np.max(np.abs((K_new - K_old) @ e)) / 10 + 1e-12
    with pytest.raises(ParameterError):
        old.retune(np.zeros((2, 5)), 10)  # not this controller's shape


def test_the_running_loop_takes_the_gains_from_udp_and_logs_them(tmp_path) -> None:
    config = _turning(100.0)
    new = _drive(_turning(400.0).controller("lqr")).K
    source = UdpCommands(0, timeout=100.0)
    runtime = simulated_runtime(config, virtual=True, log=tmp_path / "run.uplog",
                                reference=source)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        sender.sendto(json.dumps({"gains": new.tolist(), "ramp": 0.2}).encode(),
                      ("127.0.0.1", source.port))
        sender.sendto(json.dumps({"gains": [[1.0]], "ramp": 0.2}).encode(),
                      ("127.0.0.1", source.port))  # the newest wins: a wrong shape
        sender.sendto(json.dumps({"gains": new.tolist(), "ramp": 0.2}).encode(),
                      ("127.0.0.1", source.port))
        result = runtime.run(2.0)
    source.close()
    gains = [e for e in result.events if e["kind"] == "gains"]
    assert len(gains) == 1 and gains[0]["tick"] == 0 and gains[0]["K"] == new.tolist()
    assert np.array_equal(_drive(runtime.controller).K, new)
    from upright.runtime.telemetry import read_log

    logged = [e for e in read_log(tmp_path / "run.uplog").events if e["kind"] == "gains"]
    assert logged == gains
    assert result.status == "completed"


def test_run_udp_reports_the_gains_it_took_in_one_line(tmp_path) -> None:
    """The command line's run lists its events by their reason (an event without one ended
    ``upright run`` with an internal error)."""
    import subprocess
    import sys
    import threading
    import time

    (tmp_path / "turning.toml").write_text(config_template("turning"))
    new = _drive(_turning(400.0).controller("lqr")).K
    process = subprocess.Popen([sys.executable, "-m", "upright_cli", "run", "turning.toml",
                                "--sim", "--udp", "0", "--duration", "3", "-v",
                                "--log", "run.uplog"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    assert process.stderr is not None
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(process.stderr), daemon=True)
    reader.start()
    deadline = time.monotonic() + 120
    port = None
    while port is None and time.monotonic() < deadline:
        found = [ln for ln in list(lines) if "udp://127.0.0.1:" in ln]
        if found:
            port = int(found[0].rsplit(":", 1)[1].split()[0])
        time.sleep(0.05)
    assert port is not None, lines
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        sender.sendto(json.dumps({"gains": new.tolist()}).encode(), ("127.0.0.1", port))
    process.wait(timeout=120)
    reader.join(timeout=10)
    process.stderr.close()
    text = "".join(lines)
    assert process.returncode == 0, text
    assert "gains: new gains, reached over 0.5 s" in text
    assert "internal error" not in text


def test_gains_of_the_wrong_shape_are_refused_and_the_run_goes_on(tmp_path) -> None:
    config = _turning(100.0)
    source = UdpCommands(0, timeout=100.0)
    runtime = simulated_runtime(config, virtual=True, reference=source)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        sender.sendto(b'{"gains": [[1.0, 2.0]]}', ("127.0.0.1", source.port))
        result = runtime.run(1.0)
    source.close()
    refused = [e for e in result.events if e["kind"] == "gains refused"]
    assert len(refused) == 1 and "K" in refused[0]["reason"]
    assert result.status == "completed"


def test_the_two_wheelers_run_takes_gains_over_udp_and_steps_to_them(tmp_path) -> None:
    """The hobby two-wheeler (no commands): --udp takes gains only; the state feedback under
    its PWM mapper reaches them over the ramp, each tick's K a 1/N step, logged."""
    from upright.control.controllers import StateFeedback
    from upright.runtime.telemetry import read_log

    def feedback(controller: object) -> StateFeedback:
        block = controller
        while not isinstance(block, StateFeedback):
            block = block.inner  # type: ignore[attr-defined]
        return block

    data = tomllib.loads(config_template("hobby"))
    config = parse_config(data)
    data["lqr"]["R"] = 400.0
    new = feedback(parse_config(data).controller("lqr")).K
    source = UdpCommands(0)
    runtime = simulated_runtime(config, virtual=True, log=tmp_path / "run.uplog",
                                tuning=source)
    old = feedback(runtime.controller).K.copy()
    assert not np.allclose(old, new)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        sender.sendto(json.dumps({"gains": new.tolist(), "ramp": 0.1}).encode(),
                      ("127.0.0.1", source.port))
        result = runtime.run(1.0)
    source.close()
    assert [e["K"] for e in result.events if e["kind"] == "gains"] == [new.tolist()]
    assert np.array_equal(feedback(runtime.controller).K, new)
    assert result.status == "completed"
    log = read_log(tmp_path / "run.uplog")
    assert [e["kind"] for e in log.events] == ["gains"]
    # the blend itself: from K_old to K_new in equal steps
    law = StateFeedback(old)
    law.retune(new, 4)
    x = np.array([[0.01, -0.02, 0.03, 0.1]])
    bounds = runtime.backend.bounds()
    steps = [law.step(x, runtime.dt, bounds)[0, 0] for _ in range(6)]
    expected = [-(x @ (old + min(1, (i + 1) / 4) * (new - old)).T)[0, 0] for i in range(6)]
    assert steps == pytest.approx(expected, rel=1e-12, abs=1e-15)
