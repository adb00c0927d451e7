"""Issue 24: files a user names that are not what the command expects — cut short, endless,
in other units, absurd — end the command in one line, exit 2, the file and what was wrong
named; none was an exit 3 ("internal error") or a machine's memory."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from upright.app.cli import main
from upright.identify.logs import read_samples, write_samples


def one_line_exit_2(args: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("upright: error: ") and "internal" not in err
    return err


def imu_log(path: Path, accel: float = 0.0, gyro: float = 0.0, rows: int = 4000) -> Path:
    rng = np.random.default_rng(1)
    columns = {"t": np.arange(rows) / 200.0, "accel_fwd": rng.normal(0, 0.02, rows),
               "accel_up": 9.81 + rng.normal(0, 0.02, rows), "gyro": rng.normal(0, 1e-3, rows)}
    columns["accel_fwd"][rows // 2] = accel or columns["accel_fwd"][rows // 2]
    columns["gyro"][rows // 3] = gyro or columns["gyro"][rows // 3]
    write_samples(path, columns)
    return path


@pytest.mark.parametrize(("accel", "gyro", "says"), [
    (1e300, 0.0, "accel_fwd = 1e+300 at sample 2001: expected at most 2000 m/s²"),
    (-1e300, 0.0, "accel_fwd = -1e+300"),
    (0.0, 250.0, "gyro = 250 at sample 1334: expected at most 100 rad/s in magnitude (5,700 "
                 "°/s, beyond any MEMS gyro's range: °/s?)"),
], ids=["accel-huge", "accel-huge-negative", "gyro-in-degrees"])
def test_a_reading_no_real_sensor_gives_is_refused_naming_the_column_and_sample(
        accel: float, gyro: float, says: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """±1e300 overflowed the Allan fit into a LinAlgError (exit 3); a gyro logged in °/s
    gave a fit 57x off without a word."""
    log = imu_log(tmp_path / "imu.csv", accel, gyro)
    assert says in one_line_exit_2(["identify", "imu", str(log)], capsys)


def test_a_log_of_plausible_readings_still_reads(tmp_path: Path) -> None:
    columns, rate = read_samples(imu_log(tmp_path / "imu.csv", accel=150.0, gyro=30.0))
    assert rate == pytest.approx(200.0) and columns["gyro"].size == 4000


@pytest.mark.parametrize("command", [["identify", "imu"],
                                     ["run", "TURNING", "--sim", "--virtual", "--duration",
                                      "1", "--commands"]], ids=["identify", "commands"])
def test_an_endless_file_is_refused_at_its_first_line(command: list[str], tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    """identify /dev/zero and --commands /dev/zero read until the memory ran out."""
    if "TURNING" in command:
        assert main(["init", "--robot", "turning", str(tmp_path / "t.toml")]) == 0
        capsys.readouterr()
        command = [str(tmp_path / "t.toml") if c == "TURNING" else c for c in command]
    err = one_line_exit_2([*command, "/dev/zero"], capsys)
    assert "/dev/zero: line 1 is longer than 4,096 characters" in err


def test_a_binary_file_and_a_folder_are_named_not_decoded(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    binary = tmp_path / "b.csv"
    binary.write_bytes(b"t,gyro\n\xff\xfe\x00\x01\n")
    assert "not a text file" in one_line_exit_2(["identify", "imu", str(binary)], capsys)
    assert "Is a directory" in one_line_exit_2(["identify", "imu", str(tmp_path)], capsys)


def test_reading_a_large_csv_streams_it(tmp_path: Path) -> None:
    """A 10-million-row log peaked at 4.25 GB, 11x the file (every line kept as text, every
    row as a list of floats). Read in a fresh process, the peak above the interpreter's is
    bounded by the numbers themselves and a chunk: here under 3x the numbers' bytes (measured
    2.2x; the old reader 14x)."""
    rows = 400_000
    path = tmp_path / "big.csv"
    t = np.arange(rows) / 200.0
    np.savetxt(path, np.column_stack([t, np.zeros(rows), np.full(rows, 9.81), np.zeros(rows)]),
               delimiter=",", header="t,accel_fwd,accel_up,gyro", comments="", fmt="%.6f")
    script = ("import resource, sys; from upright.identify.logs import read_samples; "
              "import numpy; before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss; "
              f"c, r = read_samples({str(path)!r}); "
              "after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss; "
              "print(c['t'].size, after - before)")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True).stdout.split()
    numbers = rows * 4 * 8 / 1024  # KiB, as ru_maxrss counts
    assert int(out[0]) == rows
    assert int(out[1]) < 3 * numbers, (int(out[1]), numbers)


def test_a_run_file_cut_short_is_named_not_an_internal_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A truncated .npz was zipfile's BadZipFile: an exit 3."""
    assert main(["simulate", "--out", str(tmp_path / "sim")]) == 0
    capsys.readouterr()
    whole = (tmp_path / "sim" / "run.npz").read_bytes()
    for size in (0, 300, len(whole) // 2, len(whole) - 30):
        cut = tmp_path / f"cut{size}.npz"
        cut.write_bytes(whole[:size])
        err = one_line_exit_2(["plot", str(cut), "--out", str(tmp_path / "p.png")], capsys)
        assert f"cut{size}.npz: not an upright run file, or a damaged one" in err


def test_a_figure_in_a_format_matplotlib_cannot_write_is_refused_before_the_fit(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """identify --plot x.txt ran the whole fit, then matplotlib's ValueError was an exit 3."""
    log = imu_log(tmp_path / "imu.csv")
    err = one_line_exit_2(["identify", "imu", str(log), "--plot", str(tmp_path / "x.txt")],
                          capsys)
    assert "--plot" in err and "expected a figure file ending in" in err and ".png" in err
    assert not (tmp_path / "x.txt").exists()
