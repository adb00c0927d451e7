"""Issue 25's "done when": the hobbyist's first hour, end to end, as a user runs it.

``upright init --robot hobby``, three parameters edited to the hobbyist's own robot (0.6 kg, its
centre of mass at 8 cm, a driver with a 5% deadband), then ``check``, ``design``,
``simulate``, ``compare --animate``, ``robust``, the identification experiments and
``identify --out`` (the docs' path, docs/identify.md), ``design --compare``, ``export --target
arduino`` and ``run --sim --teleop`` driven through a pseudo-terminal. Every command runs in
a fresh process on a terminal (a pseudo-terminal: what rich draws there is what a user sees),
and each must end with exit 0, print no traceback, nothing non-finite and nothing the docs
contradict, and never leave the terminal silent for longer than :data:`SILENCE` seconds."""

from __future__ import annotations

import os
import pty
import re
import select
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

SILENCE = 2.0
"""The longest a command may leave the terminal without a new character (s), on an idle
machine."""
SLACK = 3.0
"""What a machine adds to it, in units of its own bare start (:func:`_bare_start`: Python,
numpy, scipy and matplotlib imported, then a word), measured beside each step: a command's
first word comes after those imports, 1.0–1.3 s on an idle machine where the bare start is
0.5–0.7 s; the suite's two workers and a shared host stretch both alike (a step measured
4.5 s silent while the host ran everything 2–3× slower). A wait the issue means (compare
--animate was 21 s without a word) is far beyond it."""

BARE = "import numpy, scipy.linalg, matplotlib.pyplot; print('ready', flush=True)"


def _bare_start(cwd: Path) -> float:
    """Seconds from a bare Python's start to its first word (the imports every upright
    command makes before it can speak): this machine's speed now."""
    start = time.monotonic()
    subprocess.run([sys.executable, "-c", BARE], cwd=cwd, check=True, capture_output=True)
    return time.monotonic() - start


def _terminal(argv: list[str], cwd: Path, keys: list[tuple[float, bytes]] | None = None,
              timeout: float = 240.0) -> tuple[int, str, list[tuple[float, float]]]:
    """Run ``upright argv`` on a pseudo-terminal: (exit code, everything it wrote, the silent
    stretches as (start, length) in seconds from the start, the longest first)."""
    leader, follower = pty.openpty()
    env = {**os.environ, "COLUMNS": "110", "LINES": "40", "TERM": "xterm-256color"}
    env.pop("NO_COLOR", None)
    start = time.monotonic()
    process = subprocess.Popen([sys.executable, "-m", "upright", *argv], cwd=cwd,
                               stdin=follower, stdout=follower, stderr=follower, env=env,
                               close_fds=True)
    os.close(follower)
    chunks: list[bytes] = []
    last, gaps = start, []
    pending = sorted(keys or [])
    try:
        while True:
            now = time.monotonic()
            if now - start > timeout:
                process.kill()
                raise AssertionError(f"upright {' '.join(argv)}: still running after {timeout} s")
            while pending and now - start >= pending[0][0]:
                os.write(leader, pending.pop(0)[1])
            ready, _, _ = select.select([leader], [], [], 0.05)
            if ready:
                try:
                    data = os.read(leader, 65536)
                except OSError:  # the follower closed: the process ended
                    break
                if not data:
                    break
                now = time.monotonic()
                gaps.append((last - start, now - last))
                last = now
                chunks.append(data)
            elif process.poll() is not None and not pending:
                break
    finally:
        os.close(leader)
    code = process.wait(timeout=30)
    gaps.append((last - start, time.monotonic() - last))
    text = b"".join(chunks).decode(errors="replace")
    return code, text, sorted(gaps, key=lambda g: -g[1])


def _plain(text: str) -> str:
    """What the terminal shows, without its colour and cursor codes."""
    return re.sub(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b\][^\x07]*\x07|\r", "", text)


STEPS = [
    ("check", ["check", "robot.toml"]),
    ("design", ["design", "robot.toml"]),
    ("simulate", ["simulate", "robot.toml", "--out", "sim"]),
    ("compare", ["compare", "robot.toml", "--animate", "--out", "compare"]),
    ("robust", ["robust", "robot.toml", "--samples", "60", "--out", "robust"]),
    ("imu log", ["run", "robot.toml", "--sim", "--experiment", "imu", "--duration", "30",
                 "--log", "still.csv"]),
    ("identify imu", ["identify", "imu", "still.csv", "--config", "robot.toml", "--out",
                      "robot-imu.toml"]),
    ("bare swing", ["run", "robot.toml", "--sim", "--experiment", "swing", "--log", "bare.csv"]),
    ("loaded swing", ["run", "robot.toml", "--sim", "--experiment", "swing", "--added-mass",
                      "0.2", "--added-distance", "0.25", "--log", "loaded.csv"]),
    ("identify swing", ["identify", "swing", "bare.csv", "loaded.csv", "--added-mass", "0.2",
                        "--added-distance", "0.25", "--config", "robot-imu.toml", "--out",
                        "robot-swing.toml"]),
    ("wheels log", ["run", "robot.toml", "--sim", "--experiment", "wheels", "--log",
                    "wheels.csv"]),
    ("identify wheels", ["identify", "wheels", "wheels.csv", "--config", "robot-swing.toml",
                         "--out", "robot-identified.toml"]),
    ("design --compare", ["design", "robot-identified.toml", "--compare", "robot.toml"]),
    ("export", ["export", "robot-identified.toml", "--target", "arduino", "--out", "sketch"]),
]
"""The hobbyist's path after ``init`` and the edit, as docs/identify.md and the README give it."""


def _edit(path: Path) -> None:
    """The three keys a hobbyist changes for their robot, in the file ``init`` wrote."""
    text = path.read_text()
    for old, new in (("body_mass = 0.9 ", "body_mass = 0.6 "),
                     ("com_height = 0.1 ", "com_height = 0.08 "),
                     ("deadband = 0.0 ", "deadband = 0.05 ")):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path.write_text(text)


def test_the_hobbyists_first_hour_end_to_end(tmp_path: Path) -> None:
    code, out, _ = _terminal(["init", "--robot", "hobby", "robot.toml"], tmp_path)
    assert code == 0, out
    _edit(tmp_path / "robot.toml")
    seen: dict[str, str] = {}
    for name, argv in STEPS:
        bare = _bare_start(tmp_path)
        code, out, gaps = _terminal(argv, tmp_path)
        shown = _plain(out)
        seen[name] = shown
        assert code == 0, f"{name}: exit {code}\n{shown[-2000:]}"
        assert "Traceback" not in shown and "internal error" not in shown, f"{name}:\n{shown}"
        assert not re.search(r"\bnan\b|\binf\b", shown, re.IGNORECASE), f"{name}:\n{shown}"
        start, longest = gaps[0]
        assert longest <= SILENCE + SLACK * bare, (
            f"{name}: {longest:.1f} s without a word (from {start:.1f} s; a bare start took "
            f"{bare:.1f} s)\n{shown[-1500:]}")
    # the robot is the hobbyist's own, throughout: every step read the edited file
    data = tomllib.loads((tmp_path / "robot.toml").read_text())
    assert data["wheeled_robot"]["body_mass"] == 0.6 and data["motor"]["deadband"] == 0.05
    assert "stayed up" in seen["simulate"] or "ran the full" in seen["simulate"]
    # identify --out edited the user's file: its comments and its edits kept, the identified
    # keys changed and said where they came from
    identified = (tmp_path / "robot-identified.toml").read_text()
    assert "# kg" in identified and "body_mass = 0.6" in identified
    assert "identified" in identified or "from" in identified
    new = tomllib.loads(identified)
    assert new["wheeled_robot"]["com_height"] == pytest.approx(0.08, rel=0.15)  # the swing's
    assert any((tmp_path / "sketch").glob("*/*.ino"))  # the sketch folder Arduino opens
    # and the hobbyist drives it. The two-wheeler balances in place; driving it by hand needs
    # its track, which the refusal names (one line, exit 2), so the hobbyist adds it
    teleop = ["run", "robot.toml", "--sim", "--teleop", "--duration", "12",
              "--command-timeout", "2", "--log", "teleop.uplog"]
    code, out, _ = _terminal(teleop, tmp_path)
    refusal = _plain(out).strip()
    assert code == 2 and "track_width" in refusal and "\n" not in refusal, refusal
    config = tmp_path / "robot.toml"
    text = config.read_text().replace(
        "wheel_radius = 0.04   # m\n", "wheel_radius = 0.04   # m\ntrack_width = 0.16   # m\n", 1)
    # a shared test machine is not a robot: its ticks may start late without the watchdog
    # stopping the run (what is checked here is the driving, not the timing)
    config.write_text(text.replace("max_late = 2.0 ", "max_late = 100000.0 ", 1))
    keys = [(6.0 + 0.1 * n, b"\x1b[A") for n in range(3)] + [(7.0, b"\x1b[D")]
    code, out, gaps = _terminal(teleop, tmp_path, keys=keys)
    shown = _plain(out)
    assert code == 0, shown[-2000:]
    assert "command +0.30 m/s" in shown and "stops in" in shown, shown[-2000:]
    assert "no key for 2 s: stopped" in shown
    assert "Traceback" not in shown
