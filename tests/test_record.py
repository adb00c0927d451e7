"""``upright record`` reads a pseudo-terminal on whose other end a simulated robot prints its
telemetry byte for byte as the exported sketch does: the sketch's own formatting code
(``upright_telemetry.c``, compiled for the host, with its NMEA check) and its header line
(``Serial.println``: CR LF), with boot noise before it and a row that lost a byte inside.
The recorded CSV holds exactly the numbers the lines say, and ``upright identify`` reads
it."""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import json
import os
import re
import select
import shutil
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
import tty
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from upright import presets
from upright.app.cli import main
from upright.identify.logs import read_samples

GCC = shutil.which("gcc")
pytestmark = pytest.mark.skipif(GCC is None, reason="needs the system's C compiler (gcc)")

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "upright_telemetry.h"
/* rows of "t_us v1 ... vn battery" on stdin -> the sketch's lines on stdout */
int main(int argc, char **argv) {
    int count = argc > 1 ? atoi(argv[1]) : 0, i, n;
    unsigned long t;
    float values[16], battery;
    char text[192];
    while (scanf("%lu", &t) == 1) {
        for (i = 0; i < count; ++i) if (scanf("%f", &values[i]) != 1) return 1;
        if (scanf("%f", &battery) != 1) return 1;
        n = up_telemetry_line(text, (int)sizeof text, t, values, count, battery);
        if (n == 0) return 2;
        fwrite(text, 1, (size_t)n, stdout);
    }
    return 0;
}
"""


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bytes, list[str]]:
    """The hobby robot's config, the bytes its sketch prints for a simulated wheels-off run,
    and the header's columns."""
    folder = tmp_path_factory.mktemp("record")
    config = folder / "hobby.toml"
    assert main(["init", "--robot", "hobby", str(config)]) == 0
    assert main(["export", str(config), "--target", "arduino", "--out", str(folder / "x"),
                 "--estimator", "kalman", "--telemetry-rate", "200", "--baud", "500000"]) == 0
    sketch = folder / "x" / "upright_robot"
    assert "#define UP_BAUD 500000UL" in (sketch / "upright_board.h").read_text()
    header = re.search(r'UP_TELEMETRY_HEADER "(t,[^"]+)"', (sketch / "upright_board.h")
                       .read_text())
    assert header is not None
    names = header.group(1).split(",")
    assert names == ["t", "accel_fwd", "accel_up", "gyro", "encoder", "duty", "battery"]
    (folder / "driver.c").write_text(DRIVER)
    program = folder / "telemetry"
    subprocess.run([GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-I", str(sketch), "-o",
                    str(program), str(folder / "driver.c"), str(sketch / "upright_telemetry.c"),
                    "-lm"], check=True)
    assert main(["run", str(config), "--sim", "--experiment", "wheels", "--log",
                 str(folder / "truth.csv")]) == 0
    columns, _ = read_samples(folder / "truth.csv")
    t_us = np.round(columns["t"] * 1e6).astype(np.int64)
    rows = "\n".join(" ".join([str(t), *(repr(float(columns[c][k])) for c in names[1:])])
                     for k, t in enumerate(t_us))
    lines = subprocess.run([str(program), str(len(names) - 2)], input=rows.encode(),
                           capture_output=True, check=True).stdout
    return config, b"MPU-6050 ok\r\n" + header.group(1).encode() + b"\r\n" + lines, names


def unread(slave: int) -> int:
    """Bytes in the pseudo-terminal's queue that its reader has not read yet."""
    return int(struct.unpack("i", fcntl.ioctl(slave, termios.FIONREAD, b"\0" * 4))[0])


class Port:
    """A pseudo-terminal standing in for the sketch's serial port (raw: a USB serial port does
    not echo), written in step with its reader — no clock anywhere, so a loaded machine only
    makes it slower. ``reads`` counts the bytes the reader has read from the port: this
    process's pyserial reads (:func:`counting_reads`), or the reader's process's ``rchar``
    (``/proc/PID/io``) once it has the port open."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.name = os.ttyname(self.slave)
        self.reads: Any = None
        self.stop = threading.Event()

    def _wait(self, until: Any) -> bool:
        deadline = time.monotonic() + 300
        while not until():
            if self.stop.is_set() or time.monotonic() > deadline:
                return False
            time.sleep(0.0002)
        return True

    def start(self, reads: Any, opened: Any = None) -> None:
        """Until the reader reads the port: pyserial's open flushes what came before it, so
        the sketch's boot line goes again until one is read (record skips boot lines)."""
        self.reads = reads
        if opened is not None:
            assert self._wait(opened), "the reader never opened the port"
        base = reads()
        while reads() == base and not self.stop.is_set():
            before = reads()
            write_all(self.master, b"MPU-6050 ok\r\n")
            # in the queue (a moment after the write) or read; else flushed by the open: again
            for _ in range(500):
                if unread(self.slave) or reads() != before:
                    break
                time.sleep(0.0002)
            self._wait(lambda: unread(self.slave) == 0)
        self.taken = reads()

    def send(self, data: bytes) -> bool:
        """``data`` into the port, and until the reader has read all of it; False if the
        reader stopped first."""
        target = self.taken + len(data)
        write_all(self.master, data)
        done = self._wait(lambda: self.reads() >= target)
        self.taken = target
        return done

    def close(self, thread: threading.Thread | None = None) -> None:
        """Stop the writer (it may be waiting for a reader that has gone), then close."""
        self.stop.set()
        if thread is not None:
            thread.join()
        for fd in (self.slave, self.master):
            with contextlib.suppress(OSError):
                os.close(fd)


def write_all(master: int, data: bytes) -> None:
    """Every byte of ``data`` (a write into a terminal may take only part of it)."""
    view = memoryview(data)
    while view:
        view = view[os.write(master, view):]


@pytest.fixture
def counting_reads(monkeypatch: pytest.MonkeyPatch) -> Any:
    """The bytes this process's pyserial has read, as a function (record runs in-process)."""
    import serial

    count = [0]
    real = serial.Serial.read

    def read(self: Any, size: int = 1) -> bytes:
        data = real(self, size)
        count[0] += len(data)
        return bytes(data)

    monkeypatch.setattr(serial.Serial, "read", read)
    return lambda: count[0]


def serve(data: bytes, reads: Any) -> tuple[Port, threading.Thread]:
    """A port, and a thread writing ``data`` into it in chunks once the reader reads, each
    chunk once the one before was read."""
    port = Port()

    def write() -> None:
        port.start(reads)
        for i in range(0, len(data), 997):
            if not port.send(data[i:i + 997]):
                return

    thread = threading.Thread(target=write, daemon=True)
    thread.start()
    return port, thread


def test_record_reads_the_sketchs_stream_into_the_csv(robot: tuple[Path, bytes, list[str]],
                                                      tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str],
                                                      counting_reads: Any) -> None:
    config, data, names = robot
    lines = data.split(b"\r\n", 2)[2].splitlines()
    # the first row damaged on the wire: a byte lost (a row lost later would leave a gap,
    # which `identify` refuses: it needs one row a tick)
    broken = lines[0][:10] + lines[0][11:]
    data = data.replace(lines[0] + b"\n", broken + b"\n", 1)
    port, thread = serve(data, counting_reads)
    out = tmp_path / "wheels.csv"
    try:
        assert main(["record", "--port", port.name, "--out", str(out), "--lines",
                     str(len(lines) - 1)]) == 0
    finally:
        port.close(thread)
    assert "1 malformed" in capsys.readouterr().out
    columns, rate = read_samples(out)
    assert list(columns) == names and rate == pytest.approx(200.0)
    expected = np.array([[float(v) for v in line.decode().split("*")[0].split(",")]
                         for line in lines[1:]])
    got = np.column_stack([columns[n] for n in names])
    np.testing.assert_array_equal(got, expected)  # every number as the sketch printed it
    assert main(["identify", "wheels", str(out), "--config", str(config), "--json"]) == 0
    result = capsys.readouterr().out
    kV = float(re.search(r'"kV": \{"value": ([0-9.e-]+)', result).group(1))  # type: ignore[union-attr]
    assert kV == pytest.approx(presets.HOBBY.motor.torque_constant, rel=0.01)


def test_record_without_a_header_or_a_port_is_one_line(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str],
                                                       monkeypatch: pytest.MonkeyPatch,
                                                       counting_reads: Any) -> None:
    import upright.app.record as record

    monkeypatch.setattr(record, "HEADER_WAIT", 0.5)
    port, thread = serve(b"boot noise\r\nmore noise\r\n", counting_reads)
    try:
        assert main(["record", "--port", port.name, "--out", str(tmp_path / "x.csv")]) == 2
    finally:
        port.close(thread)
    assert main(["record", "--port", str(tmp_path / "nothing"), "--out", "x.csv"]) == 2
    assert main(["export", "--target", "arduino", "--out", str(tmp_path / "s"), "--baud",
                 "123456"]) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if "error:" in line]
    assert len(err) == 3 and "no telemetry header in 0.5 s" in err[0]
    assert "cannot open it" in err[1] and "--baud 123456: expected one of" in err[2]
    assert not (tmp_path / "x.csv").exists()


def test_record_drives_the_wheels_experiment_with_duty_lines_the_sketch_parses(
        robot: tuple[Path, bytes, list[str]], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch, counting_reads: Any) -> None:
    """``--experiment wheels``: from the header on, ``duty D`` lines of the script every
    20 ms of the robot's clock, which the sketch's own parser (compiled for the host) takes,
    following the script; it stops half a second after the script's end."""
    import upright.app.record as record

    corners = [(0.0, 0.0), (0.2, 0.3), (0.4, 0.3), (0.6, -0.3), (0.8, 0.0)]
    monkeypatch.setattr(record, "_corners", lambda: corners)
    config, data, _ = robot
    parse = parser(config.parent, "up_parse_duty", 1)
    duties = []
    for at, line in conversation(data, tmp_path, "wheels", counting_reads):
        value = ctypes.c_double(7.0)
        assert parse(line, ctypes.byref(value)) == 1, line  # every line the sketch takes
        duties.append((at, value.value))
    times, values = np.array(duties).T
    assert 40 < len(values) < 90  # 20 ms apart over the script and its half-second rest
    assert max(values) == pytest.approx(0.3, abs=0.02)
    assert min(values) == pytest.approx(-0.3, abs=0.02)
    script = np.interp(times - 0.01, [c[0] for c in corners], [c[1] for c in corners])
    assert np.median(np.abs(values - script)) < 0.05  # on the script's time, within latency
    assert times[-1] == pytest.approx(corners[-1][0] + 0.5, abs=0.15)


def test_record_drives_the_balancing_experiment(robot: tuple[Path, bytes, list[str]],
                                                tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch,
                                                counting_reads: Any) -> None:
    """``--experiment balance``: ``balance 0.15 0.01`` lines (which the sketch's parser
    takes) for the experiment's time, then ``balance 0 0``: it stops where it is."""
    from upright.identify import balance

    monkeypatch.setitem(balance.EXPERIMENT, "seconds", 0.6)
    config, data, _ = robot
    parse = parser(config.parent, "up_parse_balance", 2)
    pairs = []
    for _, line in conversation(data, tmp_path, "balance", counting_reads):
        speed, amplitude = ctypes.c_double(7.0), ctypes.c_double(7.0)
        assert parse(line, ctypes.byref(speed), ctypes.byref(amplitude)) == 1, line
        pairs.append((speed.value, amplitude.value))
    assert pairs[0] == (0.15, 0.01) and pairs[-1] == (0.0, 0.0)
    assert 20 < len(pairs) < 70 and pairs.count((0.15, 0.01)) > 20


def parser(folder: Path, name: str, outputs: int) -> Any:
    """The exported sketch's experiment-line parser ``name``, compiled for the host."""
    library = folder / "libexperiment.so"
    if not library.exists():
        subprocess.run([GCC, "-std=c99", "-shared", "-fPIC", "-o", str(library),
                        str(folder / "x" / "upright_robot" / "upright_experiment.c"), "-lm"],
                       check=True)
    function = getattr(ctypes.CDLL(str(library)), name)
    function.argtypes = [ctypes.c_char_p, *[ctypes.c_void_p] * outputs]
    return function


def conversation(data: bytes, tmp_path: Path, experiment: str, reads: Any
                 ) -> list[tuple[float, bytes]]:
    """``upright record --experiment`` against a fake sketch on a pseudo-terminal that prints
    ``data``'s header and then its rows, each once the reader has read the one before (the
    robot's clock, its rows' t, is what record paces the experiment by): the lines record
    sent, each with the t of the last row written before it came (s after the first row)."""
    port = Port()
    received: list[tuple[float, bytes]] = []
    head, rest = data.split(b"\r\n", 2)[1], data.split(b"\r\n", 2)[2].splitlines(True)

    def robot_side() -> None:  # the sketch: its header, its rows, reading the port
        port.start(reads)
        pending, first = b"", None
        port.send(head + b"\r\n")
        for line in rest[:600]:
            t = float(line.split(b",")[0])
            first = t if first is None else first
            if not port.send(line):  # the reader has gone
                break
            while select.select([port.master], [], [], 0.002)[0]:
                pending += os.read(port.master, 4096)
            *lines, pending = pending.split(b"\n")
            received.extend((t - first, x) for x in lines)

    thread = threading.Thread(target=robot_side, daemon=True)
    thread.start()
    try:
        assert main(["record", "--port", port.name, "--out",
                     str(tmp_path / f"{experiment}.csv"), "--experiment", experiment]) == 0
    finally:
        port.close(thread)
    return received


def test_a_pulled_cable_keeps_what_was_read(robot: tuple[Path, bytes, list[str]],
                                            tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str],
                                            counting_reads: Any) -> None:
    """Regression: the port going away mid-recording (a USB cable pulled) lost every row. Now
    the rows read are written, and the command says so and exits 1."""
    _, data, names = robot
    lines = data.split(b"\r\n", 2)[2].splitlines()
    half = data[:data.index(lines[200])]  # the boot line, the header and 200 rows
    port = Port()

    def write_then_pull() -> None:
        port.start(counting_reads)
        port.send(half)
        port.send(b"\n")  # read too: the read before it, the rows, was handled
        os.close(port.slave)  # the device is gone: the reader's next read fails
        os.close(port.master)

    thread = threading.Thread(target=write_then_pull, daemon=True)
    thread.start()
    out = tmp_path / "half.csv"
    try:
        code = main(["record", "--port", port.name, "--out", str(out), "--json"])
    finally:
        thread.join()
    captured = capsys.readouterr()
    assert code == 1, captured.err
    result = json.loads(captured.out)
    assert result["rows"] == 200 and result["ended"].startswith("the port went away")
    assert "the recording ended early" in captured.err
    columns, _ = read_samples(out)
    assert list(columns) == names and len(columns["t"]) == 200


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_keeps_what_was_read(robot: tuple[Path, bytes, list[str]], tmp_path: Path,
                                      number: int) -> None:
    """Regression: Ctrl-C (the documented way to stop) and SIGTERM lost every row: the staged
    file was refused its move once an interrupt had come. A real process, a real signal: the
    rows read are written; Ctrl-C exits 0, SIGTERM 143."""
    _, data, _ = robot
    port = Port()
    out = tmp_path / "stopped.csv"
    job = subprocess.Popen([sys.executable, "-m", "upright", "record", "--port", port.name,
                            "--out", str(out), "--json"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE)
    fds = Path(f"/proc/{job.pid}/fd")

    def opened() -> bool:  # the reader's process has the port open
        with contextlib.suppress(OSError):
            return any(os.path.realpath(fds / fd) == port.name for fd in os.listdir(fds))
        return False

    def reads() -> int:  # the bytes it has read (nothing else, once the port is open)
        return int(re.search(rb"rchar: (\d+)", Path(f"/proc/{job.pid}/io").read_bytes())
                   .group(1))  # type: ignore[union-attr]

    try:
        port.start(reads, opened)  # however long a loaded machine takes to start it
        assert port.send(data[:data.index(data.split(b"\r\n", 2)[2].splitlines()[100])])
        assert port.send(b"\n")  # taken too: the rows before it were handled
        job.send_signal(number)
        stdout, stderr = job.communicate(timeout=60)
    finally:
        job.kill()
        port.close()
    assert job.returncode == (0 if number == signal.SIGINT else 128 + number), stderr.decode()
    result = json.loads(stdout)
    assert result["rows"] == 100 and result["ended"] in ("interrupted (Ctrl-C)",
                                                        "stopped by SIGTERM")
    columns, _ = read_samples(out)
    assert len(columns["t"]) == 100
