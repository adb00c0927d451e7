"""Issue 26, item 6: logs a user's tools write, and logs that cannot be fitted, get one clear
line naming the file, the column and the line (each of these exited 0 with numpy warnings,
exited 3, or said something untrue before)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from upright.app.cli import main

pytestmark = pytest.mark.filterwarnings("error")  # a RuntimeWarning is a failure here


def _still(path: Path, *, rows: int = 4000, rate: float = 200.0, bom: bool = False,
           reverse: bool = False, nan_at: int | None = None) -> Path:
    """A robot standing still: MPU-6050-like noise around 0, +g and 0."""
    rng = np.random.default_rng(0)
    t = np.arange(rows) / rate
    table = np.column_stack([t, rng.normal(0, 0.05, rows), 9.81 + rng.normal(0, 0.05, rows),
                             rng.normal(0, 0.01, rows)])
    if nan_at is not None:
        table[nan_at, 3] = math.nan
    if reverse:
        table = table[::-1]
    lines = ["t,accel_fwd,accel_up,gyro"] + [",".join(repr(float(v)) for v in r)
                                             for r in table]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8-sig" if bom else "utf-8")
    return path


def _error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("upright: error: ") and "\n" not in err, err
    return err


def test_excels_csv_utf8_is_read(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plain = _still(tmp_path / "plain.csv")
    excel = _still(tmp_path / "excel.csv", bom=True)
    assert excel.read_bytes()[:3] == b"\xef\xbb\xbf"  # the byte-order mark Excel writes
    assert main(["identify", "imu", str(plain), "--json"]) == 0
    expected = capsys.readouterr().out
    assert main(["identify", "imu", str(excel), "--json"]) == 0  # was: "no 't' column"
    assert capsys.readouterr().out == expected.replace("plain.csv", "excel.csv")


def test_a_missing_reading_is_named_with_its_file_column_and_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _still(tmp_path / "gap.csv", nan_at=500)
    err = _error(capsys, ["identify", "imu", str(path)])
    # data row 500 (from 0) is line 502: the header is line 1
    assert f"{path}: gyro = nan at line 502 (1 such in all)" in err


def test_a_reversed_log_is_called_reversed(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = _still(tmp_path / "reversed.csv", reverse=True)
    err = _error(capsys, ["identify", "imu", str(path)])
    assert "expected increasing times" in err and "at line 3" in err
    assert "not evenly spaced" not in err  # what it was called


@pytest.fixture(scope="module")
def hobby(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """The hobby config, and its simulated wheels and swing logs."""
    folder = tmp_path_factory.mktemp("hobby")
    config = folder / "hobby.toml"
    assert main(["init", "--robot", "hobby", str(config)]) == 0
    wheels, swing = folder / "wheels.csv", folder / "bare.csv"
    assert main(["run", str(config), "--sim", "--experiment", "wheels", "--log",
                 str(wheels)]) == 0
    assert main(["run", str(config), "--sim", "--experiment", "swing", "--log",
                 str(swing)]) == 0
    return config, wheels, swing


def _with(path: Path, out: Path, column: str, value: str) -> Path:
    with path.open() as f:
        rows = list(csv.reader(f))
    header = next(i for i, r in enumerate(rows) if r and r[0] == "t")
    k = rows[header].index(column)
    for row in rows[header + 1:]:
        if len(row) == len(rows[header]):
            row[k] = value
    with out.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    return out


def test_a_wheels_log_without_drive_or_battery_is_refused_and_writes_nothing(
        hobby: tuple[Path, Path, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    config, wheels, _ = hobby
    capsys.readouterr()
    idle = _with(wheels, tmp_path / "idle.csv", "duty", "0.0")
    out = tmp_path / "out.toml"
    err = _error(capsys, ["identify", "wheels", str(idle), "--config", str(config), "--out",
                          str(out)])
    assert "duty = '0 throughout'" in err and not out.exists()  # --out was written before
    # a battery column of zeros is the Arduino sketch's without a divider: the configured
    # pack stands in, said (tests/test_identify_cli.py measures the fit); zeros among
    # measured volts are refused
    dead = _with(wheels, tmp_path / "dead.csv", "battery", "0.0")
    assert main(["identify", "wheels", str(dead), "--config", str(config)]) == 0
    assert "the battery column is 0 V" in capsys.readouterr().err


def test_the_same_swing_as_bare_and_loaded_is_refused(
        hobby: tuple[Path, Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    config, _, swing = hobby
    capsys.readouterr()
    err = _error(capsys, ["identify", "swing", str(swing), str(swing), "--added-mass", "0.2",
                          "--added-distance", "0.25", "--config", str(config)])
    assert "a loaded swing whose length differs from the bare one's" in err


def test_the_documented_arduino_flow_records_at_a_rate_identify_takes(tmp_path: Path) -> None:
    """Issue 26, item 4: docs/identify.md recorded the IMU at the sketch's default 50 Hz, then
    ran ``identify imu --bandwidth 94``, which needs 188 Hz or more. Every command line the
    page gives parses, and the rate it exports and records at takes the bandwidth it fits."""
    import re
    import shlex

    from upright.app.parser import build_parser

    page = (Path(__file__).parents[1] / "docs" / "identify.md").read_text()
    lines = [line.strip() for line in page.splitlines()
             if line.startswith("    upright ") or line.startswith("upright ")]
    parser = build_parser()
    exported = [parser.parse_args(shlex.split(line)[1:]) for line in lines
                if line.startswith("upright export") and "arduino" in line]
    recorded = [parser.parse_args(shlex.split(line)[1:]) for line in lines
                if line.startswith("upright record")]
    assert exported and recorded
    rate = min(args.telemetry_rate for args in exported)
    assert all(args.baud == exported[0].baud for args in recorded)  # the sketch's port speed
    bandwidths = [float(b) for b in re.findall(r"identify imu \S+ --bandwidth (\S+)", page)]
    assert bandwidths and all(b <= rate / 2 for b in bandwidths), (rate, bandwidths)


def test_the_identify_page_holds_the_study_as_measured() -> None:
    """docs/identify.md's table is benchmarks/results/identify_study.json as
    benchmarks/study_identify.py wrote it (numbers in the docs are made by code), and the
    study covered what issue 26 asks: at least 50 robots, a fifth of whose swings clipped;
    and the page's sentence on what fell short is made from it too."""
    import json
    from pathlib import Path

    from .doc_tables import study_shortfalls, study_table

    root = Path(__file__).parents[1]
    result = json.loads((root / "benchmarks" / "results" / "identify_study.json").read_text())
    page = (root / "docs" / "identify.md").read_text()
    assert study_table(result) in page
    assert study_shortfalls(result) in " ".join(page.split())
    assert result["robots"] >= 50 and result["swings_that_clipped"] >= result["robots"] // 5
    assert set(result["quantities"]) >= {"imu density", "swing l", "swing I", "balance l",
                                         "wheels kA"}
