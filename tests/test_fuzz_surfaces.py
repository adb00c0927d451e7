"""Issue 24: the fuzzer (hypothesis, a fixed budget and ``derandomize``: CI runs the same cases
each time) over the surfaces the last rounds added, where what a user, a phone or a wire sends
reaches upright: UDP datagrams, command CSVs, identify's logs, the sketch's serial lines, the
[robust] table, telemetry logs, and the folder an export writes into. Whatever comes:

- the library returns, or raises its own ``UprightError`` (a ``ValueError``) — nothing else;
- a command ends 0, 1 or 2, with one line on stderr for 2, never 3 and never a traceback;
- what passes is finite; an export deletes nothing outside its folder.
"""

from __future__ import annotations

import json
import math
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from upright.errors import UprightError

from .test_fuzz import judge

FUZZ = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
FEW = settings(FUZZ, max_examples=12)

NUMBERS = st.one_of(
    st.sampled_from(["0", "-0", "1e308", "1e309", "-1e400", "nan", "inf", "-inf", "1" * 400,
                     "0x10", "1_000", "１", "", " ", "+", "-", ".", "1e", "true", "null"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str))


# ---- UDP datagrams ---------------------------------------------------------------------------

JSONISH = st.recursive(
    st.one_of(st.none(), st.booleans(), st.floats(allow_nan=True, allow_infinity=True),
              st.integers(-(10**400), 10**400), st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.sampled_from(["speed", "yaw_rate", "x", ""]),
                                            inner, max_size=3)),
    max_leaves=12)


@st.composite
def datagrams(draw: st.DrawFn) -> bytes:
    kind = draw(st.sampled_from(["bytes", "json", "command", "nested"]))
    if kind == "bytes":
        return draw(st.binary(max_size=300))
    if kind == "nested":
        depth = draw(st.integers(1, 6000))
        return draw(st.sampled_from([b"[", b"{\"speed\":", b"[{\"a\":"])) * depth
    if kind == "json":
        return json.dumps(draw(JSONISH), allow_nan=True).encode()
    return (f'{{"speed": {draw(NUMBERS)}, "yaw_rate": {draw(NUMBERS)}}}').encode(
        errors="surrogatepass")


@FUZZ
@given(data=datagrams())
def test_any_datagram_is_a_finite_command_or_refused(data: bytes) -> None:
    from upright.runtime.commands import parse_command

    parsed = parse_command(data)  # never raises: what a sender controls cannot stop the loop
    assert parsed is None or (len(parsed) == 2 and all(
        isinstance(v, float) and math.isfinite(v) for v in parsed))


@FEW
@given(batch=st.lists(datagrams(), min_size=1, max_size=20))
def test_a_real_socket_takes_any_burst_and_counts_it(batch: list[bytes]) -> None:
    import socket
    import time

    from upright.runtime.commands import UdpCommands, parse_command

    udp = UdpCommands(0, timeout=0.5)
    sent = [d for d in batch if len(d) <= 4096]  # what a datagram of the server's size holds
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
            for data in sent:
                out.sendto(data, ("127.0.0.1", udp.port))
        time.sleep(0.05)
        command = udp(0.0)
    finally:
        udp.close()
    valid = [parse_command(d) for d in sent]
    assert udp.received + udp.rejected == len(sent)
    assert udp.received == sum(v is not None for v in valid)
    assert all(math.isfinite(v) for v in command)


# ---- command CSVs and identify's logs ------------------------------------------------------

@st.composite
def csv_texts(draw: st.DrawFn, header: str) -> str:
    rows = []
    for _ in range(draw(st.integers(0, 12))):
        cells = draw(st.lists(NUMBERS, min_size=0, max_size=6))
        rows.append(draw(st.sampled_from([",", ", ", ";", "\t"])).join(cells))
    noise = draw(st.sampled_from(["", "# a comment\n", "\n\n", "\ufeff", "\r\n", "x" * 5000]))
    head = draw(st.sampled_from([header, header.upper(), "", "t", header + ",extra"]))
    return noise + head + "\n" + "\n".join(rows) + draw(st.sampled_from(["", "\n", "\r\n"]))


@FUZZ
@given(text=csv_texts("time,speed,yaw_rate"), binary=st.binary(max_size=64))
def test_a_command_csv_is_rows_or_an_error_naming_the_file(text: str, binary: bytes,
                                                             tmp_path: Path) -> None:
    from upright.runtime.commands import ScriptCommands

    for name, content in (("a.csv", text.encode("utf-8", "surrogatepass")), ("b.csv", binary)):
        path = tmp_path / name
        path.write_bytes(content)
        try:
            script = ScriptCommands.from_csv(path)
        except UprightError as error:
            assert str(path) in str(error) or "commands" in str(error)
            continue
        assert np.all(np.isfinite(script.table)) and np.all(np.diff(script.table[:, 0]) > 0)


@FUZZ
@given(text=csv_texts("t,accel_fwd,accel_up,gyro"))
def test_an_identify_log_is_columns_or_an_error_naming_the_file(text: str,
                                                                tmp_path: Path) -> None:
    from upright.identify.logs import read_samples

    path = tmp_path / "log.csv"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    try:
        columns, rate = read_samples(path)
    except UprightError as error:
        assert str(path) in str(error)
        return
    assert math.isfinite(rate) and rate > 0 and np.all(np.isfinite(columns["t"]))


@FEW
@given(text=csv_texts("t,accel_fwd,accel_up,gyro"),
       experiment=st.sampled_from(["imu", "swing"]))
def test_identify_on_any_log_is_exit_0_1_or_2(text: str, experiment: str, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "log.csv"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    judge(["identify", experiment, str(path)], out, capsys)


# ---- the sketch's serial lines -------------------------------------------------------------

@st.composite
def serial_lines(draw: st.DrawFn) -> str:
    cells = draw(st.lists(NUMBERS, min_size=0, max_size=9))
    body = ",".join(cells)
    check = 0
    for byte in body.encode("ascii", "replace"):
        check ^= byte
    tail = draw(st.sampled_from([f"*{check:02X}", f"*{check:02x}", "*ZZ", "*", "", "*0",
                                 f"*{(check + 1) % 256:02X}"]))
    return body + tail


@FUZZ
@given(line=st.one_of(serial_lines(), st.text(max_size=200)), count=st.integers(1, 9))
def test_a_serial_line_is_a_row_of_finite_numbers_or_left_out(line: str, count: int) -> None:
    from upright.export.arduino import telemetry_row

    row = telemetry_row(line, count)
    assert row is None or (len(row) == count and all(math.isfinite(v) for v in row))


# ---- the [robust] table --------------------------------------------------------------------

ROBUST_KEYS = ["samples", "seed", "duration", "sensed", "chunk", "com_height", "body_mass",
               "battery.voltage", "disturbance[0].impulse", "x0[2]", "x0[9]", "no.such.key",
               "motor.torque_constant", "scenario.rate", "lqr.R"]
DISTRIBUTIONS = st.one_of(
    st.fixed_dictionaries({"dist": st.sampled_from(["normal", "uniform", "lognormal", "x"])},
                          optional={"rel_sigma": st.sampled_from([0.1, -1.0, 1e300, math.nan]),
                                    "sigma": st.sampled_from([0.01, 0.0, -0.1, math.inf]),
                                    "low": st.sampled_from([0.0, -1.0, 1e300]),
                                    "high": st.sampled_from([1.0, -2.0, math.nan])}),
    st.sampled_from([0, -1, 10**12, 1.5, "many", True, [1, 2], math.nan]))


@FEW
@given(table=st.dictionaries(st.sampled_from(ROBUST_KEYS), DISTRIBUTIONS, max_size=4))
def test_any_robust_table_is_checked_or_refused_in_one_line(
        table: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from .test_fuzz import _value

    lines = ["[robust]"] + [f'"{k}" = {_value(v)}' for k, v in table.items()]
    path = tmp_path / "robot.toml"
    path.write_text('[scenario]\nduration = 1.0\n\n[[disturbance]]\nkind = "push"\n'
                    "time = 0.5\nimpulse = 0.2\n\n" + "\n".join(lines) + "\n")
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    judge(["check", str(path)], out, capsys)
    code = judge(["robust", str(path), "--samples", "3", "--out", str(out / "mc")], out,
                 capsys)
    if code == 0:
        summary = json.loads((out / "mc" / "summary.json").read_text())
        low, high = summary["survival_ci95"]
        assert 0.0 <= low <= summary["survival"] <= high <= 1.0


# ---- telemetry logs --------------------------------------------------------------------------

def _valid_log(path: Path) -> bytes:
    from upright.runtime import TelemetryLog

    with TelemetryLog(path, ["t", "x_hat[0]", "x_hat[1]", "x_hat[2]", "x_hat[3]",
                             "u_applied[0]"], {"rate": 100.0}, block_rows=8) as log:
        for k in range(30):
            log.row(np.array([k * 0.01, 0.0, 0.0, 0.01 * k, 0.0, 0.1]))
        log.event({"kind": "end", "ticks": 30, "status": "completed",
                   "reason": "ran the full 0.3 s"})
    return path.read_bytes()


@FUZZ
@given(cuts=st.lists(st.tuples(st.integers(0, 2000), st.integers(0, 255)), max_size=6),
       extra=st.one_of(st.just(b""), st.binary(max_size=40),
                       st.tuples(st.sampled_from([b"D", b"E", b"X"]), st.binary(max_size=40))
                       .map(lambda kp: struct.pack("<cII", kp[0], len(kp[1]),
                                                   zlib.crc32(kp[1])) + kp[1])),
       truncate=st.one_of(st.none(), st.integers(0, 2000)))
def test_a_damaged_telemetry_log_reads_up_to_the_damage_or_is_refused(
        cuts: list[tuple[int, int]], extra: bytes, truncate: int | None, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    from upright.runtime import read_log

    path = tmp_path / "run.uplog"
    raw = bytearray(_valid_log(path))
    for at, value in cuts:
        raw[at % len(raw)] = value
    raw = raw[:truncate] if truncate is not None else raw
    path.write_bytes(bytes(raw) + extra)
    try:
        log = read_log(path)
    except UprightError as error:
        assert str(path) in str(error)
    else:
        assert log.rows <= 30 + 5 and all(v.size == log.rows for v in log.data.values())
    out = tmp_path / "plots"
    out.mkdir(exist_ok=True)
    judge(["plot", str(path), "--out", str(out / "p.png")], out, capsys)


# ---- the folder an export writes into --------------------------------------------------------

@FEW
@given(entries=st.lists(st.tuples(
    st.sampled_from(["upright_loop.c", "sub/upright_loop.c", "../outside.txt", "/etc/passwd",
                     "link/upright_loop.h", "upright_loop.h", ".", "", "a" * 300, "x\ny"]),
    st.sampled_from(["file", "dir", "link-out", "manifest-only"])), max_size=5))
def test_an_export_into_a_hostile_folder_never_touches_what_is_outside(
        entries: list[tuple[str, str]], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    import tempfile

    tmp_path = Path(tempfile.mkdtemp(dir=tmp_path))  # a fresh one for each example
    outside = tmp_path / "victim"
    outside.mkdir()
    (outside / "upright_loop.c").write_text("keep me")
    (outside / "upright_loop.h").write_text("keep me")
    (tmp_path / "outside.txt").write_text("keep me")
    folder = tmp_path / "fw"
    folder.mkdir()
    manifest = []
    for name, kind in entries:
        target = folder / name
        if not name or name in (".",) or name.startswith("/") or ".." in name or len(name) > 200:
            manifest.append(name)
            continue
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            if kind == "file" and not target.exists():
                target.write_text("theirs")
            elif kind == "dir" and not target.exists():
                target.mkdir()
            elif kind == "link-out" and not target.exists() and not target.is_symlink():
                os.symlink(outside, target.parent / "link", target_is_directory=True)
        except OSError:
            pass
        manifest.append(name)
    (folder / ".upright-export.json").write_text(json.dumps(manifest))  # as an export writes
    judge(["export", "--target", "c", "--estimator", "kalman", "--out", str(folder)], folder,
          capsys)
    assert (outside / "upright_loop.c").read_text() == "keep me"
    assert (outside / "upright_loop.h").read_text() == "keep me"
    assert (tmp_path / "outside.txt").read_text() == "keep me"
