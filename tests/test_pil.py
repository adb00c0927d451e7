"""Processor-in-the-loop (issue 27): the exported sketch built with avr-gcc against the Arduino
core, on simavr's ATmega328P at 16 MHz, in closed loop with the robot.

The oracles: the MPU-6050's register map from its datasheet (the values the sketch must
write, read from tests/mpu6050_part.py's tables, not from the exporter); the double-precision
step compiled for the host, fed the AVR's own inputs and run as a twin of the same closed
loop; the board's memory from boards.txt; the part's absence on the bus, which must stop the
motors within the [runtime] sensor timeout. Skipped, with the reason, only where the Debian
packages are absent and ``UPRIGHT_REQUIRE_PIL`` is unset (CI sets it)."""

from __future__ import annotations

import json
import math
import os
import shutil
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from upright.app.cli import main
from upright.app.template import config_template
from upright.config import parse_config

from .mpu6050_part import ACCEL_FS_SEL, DLPF_CFG, GYRO_FS_SEL

MISSING = [tool for tool in ("avr-gcc", "avr-g++", "avr-objdump", "avr-nm")
           if shutil.which(tool) is None]
if not Path("/usr/include/simavr/sim_avr.h").is_file():
    MISSING.append("libsimavr-dev")
if not Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino/main.cpp").is_file():
    MISSING.append("arduino-core-avr")
if MISSING and os.environ.get("UPRIGHT_REQUIRE_PIL"):
    raise RuntimeError(f"UPRIGHT_REQUIRE_PIL is set but {', '.join(MISSING)} is missing")
pytestmark = pytest.mark.skipif(bool(MISSING), reason=f"the PIL needs {', '.join(MISSING)} "
                                "(apt install gcc-avr avr-libc arduino-core-avr simavr "
                                "libsimavr-dev)")


def _hobby(**scenario: Any) -> dict[str, Any]:
    data = tomllib.loads(config_template("hobby"))
    data["scenario"].update(scenario)
    return data


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The hobby robot's sketch (steady-state Kalman filter, the Uno, 200 Hz) for 10 s of
    its loop, through the scenario's push at 5 s."""
    from upright.pil.run import run_pil

    config = parse_config(_hobby())
    return config, run_pil(config, tmp_path_factory.mktemp("pil"), estimator="steady_kalman",
                           duration=10.0)


def test_the_hobby_sketch_keeps_the_robot_up_on_the_uno(run: Any) -> None:
    config, pil = run
    assert pil.fell_at is None and pil.stopped_at is None and pil.crashed_at is None
    assert pil.t[-1] == pytest.approx(10.0, abs=0.001)
    push = np.abs(np.degrees(pil.theta[(pil.t > 5.0) & (pil.t < 7.0)])).max()
    assert 5.0 < push < 35.0  # the push moved it, and it came back
    assert np.abs(np.degrees(pil.theta[pil.t > 9.0])).max() < 2.0
    # the same inputs each tick: float on the AVR against double (the precision bound)
    assert pil.duty_error < 1e-4 and pil.tilt_error < math.radians(1e-3)
    # the double-precision twin: the same robot, noise and timing, the step on the host. At
    # rest the two commands fall either side of the mapper's friction step hundreds of times
    # (a ±0.066 duty apart for a tick): that, not the arithmetic, parts them, and how far
    # depends on every rounding in the run (measured here 0.39° and 0.016 on the duty where
    # the two agree in sign); bounded, not pinned
    assert pil.twin_flips > 0
    assert math.degrees(pil.twin_tilt_gap) < 1.0
    assert pil.twin_duty_gap < 0.05
    assert len(pil.timeline.seen) == len(pil.timeline.steps) >= 1999
    # upright simulate's metrics, of the loop on the chip and of the design's own run
    from upright.sim.metrics import metrics

    reference = config.run("lqr", estimator="steady_kalman")
    on_chip = pil.result()
    on_chip.meta["disturbances"] = reference.meta["disturbances"]
    chip, design = metrics(on_chip), metrics(reference)
    assert chip.verdict == design.verdict == "up"
    assert chip.peak_tilt == pytest.approx(design.peak_tilt, rel=0.15)
    assert chip.settling_time == pytest.approx(design.settling_time, abs=0.5)


def test_it_fits_and_its_cycles_are_counted(run: Any) -> None:
    _, pil = run
    fw = pil.firmware
    assert fw.board.name == "uno" and fw.board.flash == 32256 and fw.board.sram == 2048
    assert 4000 < fw.flash < fw.board.flash and 500 < fw.sram < fw.board.sram
    assert pil.stack_used > 50 and pil.stack_headroom > 0
    assert fw.sram + pil.stack_used + pil.stack_headroom == fw.board.sram
    assert pil.period_cycles == 80000
    step, loop = pil.cycles("step"), pil.cycles("loop")
    assert 5000 < step["median"] < loop["median"] < loop["max"] < pil.period_cycles
    assert pil.late == 0 and pil.missed == 0 and pil.fits
    assert loop["percent"] == pytest.approx(100 * loop["max"] / 80000)
    # from the sample the tick read to its duty on the pins: the sample's age (under the
    # part's 1 ms), the I²C read and the step, within the tick's period
    assert pil.latency.size >= 1990
    assert step["median"] / 16e6 < np.median(pil.latency) < np.max(pil.latency) < 0.005


def test_the_telemetry_the_uart_carried(run: Any) -> None:
    from upright.export.arduino import telemetry_columns
    from upright.export.record import design_record

    config, pil = run
    assert pil.lines[0] == "MPU-6050 ok"
    assert pil.telemetry_columns == telemetry_columns(design_record(config, "lqr",
                                                                    "steady_kalman"))
    rows = np.asarray(pil.telemetry)
    assert rows.shape[0] >= 495  # 50 Hz for 10 s: every line out, none dropped
    gaps = np.diff(rows[:, 0])
    assert np.allclose(gaps, 0.02, atol=2e-4)  # every 4th tick (the encoders' interrupts jitter it)
    spacing = (rows[-1, 0] - rows[0, 0]) / (rows.shape[0] - 1)
    assert spacing == pytest.approx(0.02, abs=1e-6)  # absolute deadlines: no drift
    levels = rows[:, -2] * 255
    assert np.allclose(levels, np.round(levels), atol=2e-3)  # the duty the PWM applied
    assert np.abs(rows[:, 3]).max() > 0.5  # the gyro saw the push


def test_the_sketch_sets_the_part_up_as_the_datasheet_says(run: Any) -> None:
    config, pil = run
    imu = config.tables.sensors.imu
    writes = pil.register_writes
    assert writes[:2] == [(0x6B, 0x80), (0x6B, 0x01)]  # PWR_MGMT_1: reset, then PLL
    registers = dict(writes)
    assert registers[0x1A] == DLPF_CFG[imu.bandwidth if imu.bandwidth in DLPF_CFG else 94]
    assert registers[0x19] == 0  # SMPLRT_DIV: the 1 kHz rate the DLPF gives
    assert registers[0x1B] == GYRO_FS_SEL[imu.gyro_range] << 3
    assert registers[0x1C] == ACCEL_FS_SEL[imu.accel_range] << 3


@pytest.mark.parametrize("wedged", [False, True], ids=["no ACK", "bus held: bytes stuck"])
def test_a_part_gone_from_the_bus_stops_the_motors(tmp_path: Path, wedged: bool) -> None:
    """The part stops answering (NACK), or answers its address and then returns one stuck
    byte for every register (simavr's TWI reads its data register again: a bus held at one
    level): the sketch takes neither as a reading, and stops the motors within the sensor
    timeout; the robot does not fall."""
    from upright.pil.run import SLICE, run_pil

    config = parse_config(_hobby())
    pil = run_pil(config, tmp_path, duration=1.5, imu_gone_at=1.0, wedged=wedged,
                  compare=False)
    assert pil.fell_at is None
    timeout = config.tables.runtime.sensor_timeout
    assert pil.stopped_at is not None
    assert 1.0 < pil.stopped_at <= 1.0 + timeout + 2 * 0.005  # the timeout and a tick or two
    after = pil.t > pil.stopped_at + 2 * SLICE
    assert np.all(pil.duty[after] == 0.0)


def test_no_part_at_power_on_keeps_the_motors_off(tmp_path: Path) -> None:
    from upright.pil.run import run_pil

    config = parse_config(_hobby())
    pil = run_pil(config, tmp_path, duration=0.3, imu_gone_at=-1.0, compare=False)
    assert pil.lines[:1] == ["MPU-6050 not found: the motors stay off"]
    assert pil.step_cycles.size == 0 and np.all(pil.duty == 0.0)


def test_a_setup_that_does_not_fit_is_refused_with_its_numbers(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The steady-state filter at 500 Hz: its step and the I²C read outlast the 2 ms period."""
    config = tmp_path / "fast.toml"
    config.write_text(config_template("hobby").replace("rate = 200.0", "rate = 500.0"))
    assert tomllib.loads(config.read_text())["scenario"]["rate"] == 500.0
    code = main(["pil", str(config), "--duration", "0.5", "--out", str(tmp_path / "out"),
                 "--json"])
    out, err = capsys.readouterr()
    assert code == 1
    numbers = json.loads(out)
    assert numbers["period_cycles"] == 32000 and not numbers["fits"]
    assert numbers["late"] > 0 and numbers["loop_cycles"]["max"] > 32000
    assert err.strip().startswith("upright: pil: the loop overran its period")
    assert (tmp_path / "out" / "pil.json").is_file() and (tmp_path / "out" / "pil.png").is_file()


def test_the_full_kalman_filter_overflows_the_unos_memory(tmp_path: Path) -> None:
    from upright.pil.run import run_pil

    config = parse_config(_hobby())
    pil = run_pil(config, tmp_path, estimator="kalman", duration=0.5, compare=False)
    assert not pil.fits and pil.firmware.sram > 0.9 * pil.firmware.board.sram
    # the CPU crashes (in the gyro's calibration, its stack run into the static data), or
    # a step outlasts the period
    assert ((pil.crashed_at is not None and pil.stack_headroom <= 0)
            or pil.step_cycles.max() > pil.period_cycles)


def test_the_cost_table_in_the_docs_is_the_measured_one() -> None:
    from .doc_tables import pil_cost_table

    root = Path(__file__).resolve().parents[1]
    result = json.loads((root / "benchmarks" / "results" / "pil_costs.json").read_text())
    assert pil_cost_table(result) in (root / "docs" / "robot.md").read_text()
    steady = {row["rate_hz"]: row for row in result["rows"]
              if row["estimator"] == "steady_kalman"}
    assert steady[200.0]["fits"] and not steady[500.0]["fits"]


def test_a_gains_line_retunes_the_sketch_on_the_chip(tmp_path: Path) -> None:
    """export --retune: a host's "gains K1 K2 K3 K4" line on the simulated ATmega328P's serial
    port retunes the running loop (the duties the same until it arrives, then not); the
    transfer is bumpless (no larger duty step than the same run's without it); a sketch
    exported without --retune ignores the line. The option's cost is the chip's to report."""
    from upright.export.record import design_record
    from upright.pil.run import run_pil

    data = _hobby()
    config = parse_config(data)
    data["lqr"]["R"] = 400.0
    K = design_record(parse_config(data), "lqr", "steady_kalman")["controller"]["K"]
    line = ("gains " + " ".join(f"{k:.6g}" for k in K) + "\n").encode()
    plain = run_pil(config, tmp_path / "a", duration=1.5, compare=False, retune=True)
    retuned = run_pil(config, tmp_path / "b", duration=1.5, compare=False, retune=True,
                      serial=(0.5, line))
    ignored = run_pil(config, tmp_path / "c", duration=1.5, compare=False,
                      serial=(0.5, line))
    t = np.asarray(plain.t)
    a, b = np.asarray(plain.duty), np.asarray(retuned.duty)
    assert retuned.fits and retuned.crashed_at is None and retuned.fell_at is None
    assert np.array_equal(a[t < 0.5], b[t < 0.5])
    assert np.max(np.abs(a[t > 0.6] - b[t > 0.6])) > 0.05  # the new gains drive it now
    near = (t > 0.4) & (t < 0.7)
    assert np.max(np.abs(np.diff(b[near]))) <= np.max(np.abs(np.diff(a[near])))
    reference = run_pil(config, tmp_path / "d", duration=1.5, compare=False)
    assert np.array_equal(np.asarray(ignored.duty), np.asarray(reference.duty))
    assert retuned.firmware.sram > reference.firmware.sram  # what the option costs
