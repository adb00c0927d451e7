"""The IMU at rest, identified from a stationary log by its Allan deviation, against the
simulator's MPU-6050 model whose numbers the identifier does not see (hidden truth): each
seed's own drawn biases, the datasheet's noise densities, the bias walks, the quantisation."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from upright import ParameterError
from upright.identify.imu import fit_allan, identify_imu
from upright.sense.sensors import MPU6050, SensorSuite

RATE, BANDWIDTH = 200.0, 94.0
SUITE = SensorSuite(imu=MPU6050(bandwidth=BANDWIDTH))


def still(seed: int, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """The robot upright and still for ``seconds``: its IMU log, and the biases drawn for it."""
    rng = np.random.default_rng(seed)
    state = SUITE.reset(rng)
    drawn = state.bias.copy()
    x = np.zeros(4)
    y = np.array([SUITE.sample(k / RATE, x, x, 9.81, 1.0 / RATE, rng, state)
                  for k in range(int(seconds * RATE))])
    return y, drawn


def test_noise_densities_bias_walk_and_bias_are_found_and_their_intervals_hold() -> None:
    imu = SUITE.imu
    assert imu is not None
    covered = {"gyro density": 0, "accel density": 0, "gyro walk": 0, "gyro bias": 0}
    for seed in range(50):
        y, drawn = still(seed, 30.0)
        fits = identify_imu(y, RATE, BANDWIDTH)
        gyro, accel = fits["gyro"], fits["accel_fwd"]
        # within 10% of the datasheet's densities (measured: 3.4% and 2.3% at worst)
        assert gyro.density == pytest.approx(imu.gyro.noise_density, rel=0.10)
        assert accel.density == pytest.approx(imu.accel.noise_density, rel=0.10)
        assert fits["accel_up"].density == pytest.approx(imu.accel.noise_density, rel=0.10)
        assert gyro.K is not None and gyro.K_ci is not None  # 30 s show the gyro's walk
        covered["gyro density"] += (gyro.density_ci[0] <= imu.gyro.noise_density
                                    <= gyro.density_ci[1])
        covered["accel density"] += (accel.density_ci[0] <= imu.accel.noise_density
                                     <= accel.density_ci[1])
        covered["gyro walk"] += gyro.K_ci[0] <= imu.gyro.bias_walk <= gyro.K_ci[1]
        covered["gyro bias"] += gyro.bias_ci[0] <= drawn[2] <= gyro.bias_ci[1]
    # the 95% intervals hold the truth in at least 90% of the seeds (measured: 49, 47, 48, 50)
    assert min(covered.values()) >= 45, covered


def test_a_log_too_short_for_the_bias_walk_says_so() -> None:
    y, _ = still(3, 30.0)
    fits = identify_imu(y, RATE, BANDWIDTH)
    accel = fits["accel_fwd"]
    # the accelerometer's walk (0.05 mg/√s) rises out of its noise only after √3 N / K ≈ 10 s
    # clusters: a 30 s log cannot show it, and it says so instead of giving a number
    assert accel.K is None and accel.K_ci is None
    assert any("bias random walk is not identifiable" in why for why in accel.why)
    short = identify_imu(still(3, 2.0)[0], RATE, BANDWIDTH)["gyro"]
    assert short.K is None and any("a longer log would" in why for why in short.why)
    assert short.instability is None  # still falling at its longest cluster


PART_CASES = [(200, 94), (200, 44), (500, 94), (50, 94), (100, 21), (1000, 184)]
"""(log rate, DLPF bandwidth) in Hz: a 200 Hz loop behind the default and a narrower filter,
a 500 Hz loop whose samples share most of their noise, the Arduino's 50 Hz telemetry behind
a 94 Hz filter (folded), a slow narrow pair, and the part read at its own 1 kHz."""


def test_densities_hold_on_an_mpu6050_modelled_from_its_datasheet() -> None:
    """Issue 26, item 3 (and 4): the part samples at 1 kHz, filters, and the log reads it at its
    own rate (tests/mpu6050_part.py, none of upright's code). Fitted as independent samples
    (N² / τ), the densities came out 4–6% high (9–12% at 200 Hz behind 44 Hz) with ±1.5%
    intervals that held the truth on 0 of 8 axes, and a 50 Hz log behind 94 Hz was refused
    (at 25 Hz: 2× too high). Over a minute's log, every axis in every case is within 5% and
    the 95% intervals hold the truth at least 90% of the time (measured over 20 seeds a case:
    3.3% at worst, the 50 Hz log's; 342 of 360 held), the gyro's bias too."""
    from .mpu6050_part import still_log

    errors, held, bias_held, count = [], 0, 0, 0
    for rate, bandwidth in PART_CASES:
        for seed in range(5):
            y, truth = still_log(np.random.default_rng(100 + seed), 60.0, rate, bandwidth)
            fits = identify_imu(y, rate, bandwidth)
            for axis in ("accel_fwd", "accel_up", "gyro"):
                fit = fits[axis]
                errors.append((rate, bandwidth, axis, fit.density / truth[axis] - 1.0))
                held += fit.density_ci[0] <= truth[axis] <= fit.density_ci[1]
                count += 1
            gyro = fits["gyro"]  # the part's own offset, behind the filter
            bias_held += gyro.bias_ci[0] <= truth["gyro_bias"] <= gyro.bias_ci[1]
    worst = max(errors, key=lambda e: abs(e[3]))
    assert abs(worst[3]) < 0.05, worst
    assert held >= 0.9 * count, (held, count)
    assert bias_held >= 0.9 * len(PART_CASES) * 5


def test_the_white_terms_are_the_allan_variance_of_the_filtered_reads() -> None:
    """The model's Allan variance of a unit density against allantools' on a long draw of the
    same part (tests/mpu6050_part.py), and its 1 / (2τ) asymptote (N = ρ / √2)."""
    import allantools

    from upright.identify.imu import _white_terms

    from .mpu6050_part import filtered_noise

    for rate, bandwidth in ((500, 94), (50, 94), (200, 21)):
        n = filtered_noise(np.random.default_rng(1), 2000.0, rate, bandwidth, 1.0)
        m = np.array([1, 2, 4, 16, 64])
        _, adev, _, _ = allantools.oadev(n, rate=rate, data_type="freq", taus=m / rate)
        g, edf = _white_terms(bandwidth, rate, m, n.size)
        spread = np.sqrt(2.0 / edf)
        assert np.all(np.abs(adev**2 / g - 1.0) < 4 * spread), (rate, adev**2 / g)
    # at long clusters 1 / (2τ) of the density's square, where the log is fast against the
    # filter; a slower log also holds what folded down (200 Hz behind 94 Hz: 6% more)
    g, _ = _white_terms(21, 1000, np.array([8192]), 10**6)
    assert g[0] * 2 * 8192 / 1000 == pytest.approx(1.0, rel=3e-3)
    from upright.sense.dlpf import autocovariance

    r = autocovariance(94, 1 / 200, 64)
    g, _ = _white_terms(94, 200, np.array([8192]), 10**6)
    assert g[0] * 8192 == pytest.approx(r[0] + 2 * r[1:].sum(), rel=1e-3)
    assert g[0] * 2 * 8192 / 200 == pytest.approx(1.06, abs=0.01)


def test_a_quantised_readings_step_is_found() -> None:
    from upright.identify.imu import quantum

    lsb = math.radians(1.0) / 131.0
    rng = np.random.default_rng(2)
    counts = np.round(rng.normal(40.0, 3.0, 5000))
    assert quantum(counts * lsb - 0.013) == pytest.approx(lsb, rel=1e-9)  # a bias taken off
    assert quantum(rng.normal(0.0, 1.0, 5000)) == 0.0  # not on a grid


@pytest.mark.parametrize(("samples", "message"), [
    (np.zeros(100), "a constant reading"),
    (np.r_[np.ones(50), np.nan, np.zeros(50)], "finite readings"),
    (np.arange(10.0), "at least 32 samples"),
])
def test_a_log_that_cannot_be_read_is_refused(samples: np.ndarray, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        fit_allan(samples, RATE, BANDWIDTH, name="gyro")


def write_csv(path: Any, y: np.ndarray, t: np.ndarray | None = None,
              names: str = "t,accel_fwd,accel_up,gyro") -> Any:
    t = np.arange(len(y)) / RATE if t is None else t
    np.savetxt(path, np.column_stack([t, y]), delimiter=",", header=names, comments="")
    return path


def test_upright_identify_imu_reads_a_csv_and_writes_a_config_design_takes(
        tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    from upright.app.cli import main
    from upright.config.build import load_config

    imu = SUITE.imu
    assert imu is not None
    y, _ = still(11, 30.0)
    log = write_csv(tmp_path / "still.csv", y)
    assert main(["init", "--robot", "hobby", str(tmp_path / "hobby.toml")]) == 0
    capsys.readouterr()
    out = tmp_path / "identified.toml"
    assert main(["identify", "imu", str(log), "--config", str(tmp_path / "hobby.toml"),
                 "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["rate"] == pytest.approx(RATE) and result["bandwidth"] == BANDWIDTH
    gyro = result["channels"]["gyro"]
    assert gyro["density"] == pytest.approx(imu.gyro.noise_density, rel=0.10)
    assert any("accel_fwd: the bias random walk is not identifiable" in w
               for w in result["warnings"])
    config = load_config(out)  # the hobby config with the identified densities in it
    suite = config.sensors()
    assert suite is not None and suite.imu is not None
    # written to 6 significant digits (the 95% interval is ±1%: a 17-digit float said more
    # than the fit knows)
    assert suite.imu.gyro.noise_density == pytest.approx(gyro["density"], rel=1e-5)
    assert suite.imu.accel.noise_density == pytest.approx(
        0.5 * (result["channels"]["accel_fwd"]["density"]
               + result["channels"]["accel_up"]["density"]), rel=1e-5)
    assert config.robot.gravity == 9.81 and type(config.robot).__name__ == "WheeledRobot"
    assert main(["design", str(out)]) == 0


def test_the_runtimes_telemetry_is_a_log_it_reads(tmp_path: Any) -> None:
    from upright.app.cli import main
    from upright.identify.logs import read_samples
    from upright.runtime.telemetry import read_log

    config = tmp_path / "sensed.toml"
    config.write_text("[sensors.imu]\n[sensors.encoder]\n")
    log = tmp_path / "run.uplog"
    assert main(["run", str(config), "--sim", "--virtual", "--duration", "1",
                 "--log", str(log)]) == 0
    columns, rate = read_samples(log)
    assert rate == pytest.approx(RATE) and len(columns["gyro"]) == 200
    np.testing.assert_array_equal(columns["gyro"], read_log(log).data["y[gyro]"])


@pytest.mark.parametrize(("argv", "message"), [
    (["identify", "sway", "LOG"], "experiment 'sway': expected one of imu, swing, wheels"),
    (["identify", "imu", "LOG", "LOG"], "2 logs: expected one"),
    (["identify", "imu", "GAPPY"], "t is not evenly spaced"),
    (["identify", "imu", "NOGYRO"], "no gyro column: expected accel_fwd, accel_up, gyro"),
    (["identify", "imu", "LOG", "--bandwidth", "0"], "expected a number of Hz > 0"),
])
def test_bad_identify_requests_are_one_line(tmp_path: Any, capsys: pytest.CaptureFixture[str],
                                            argv: list[str], message: str) -> None:
    from upright.app.cli import main

    y = np.random.default_rng(0).normal(0.0, 0.01, (400, 3))
    t = np.arange(400) / RATE
    files = {"LOG": write_csv(tmp_path / "log.csv", y),
             "GAPPY": write_csv(tmp_path / "gappy.csv", y, np.r_[t[:200], t[200:] + 0.5]),
             "NOGYRO": write_csv(tmp_path / "nogyro.csv", y, names="t,accel_fwd,accel_up,x")}
    code = main([str(files.get(a, a)) if a in files else a for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_the_allan_deviation_is_an_extra_and_its_absence_is_named(tmp_path: Path) -> None:
    """Issue 25: allantools was in the base install, and with it numpydoc, pytest, sphinx and
    docutils (pip resolved 52 packages for `pip install .`; 27 without it). It is the
    `identify` extra now: without it `identify imu` says so in one line, exit 2."""
    import tomllib

    from .conftest import without

    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    base = " ".join(project["project"]["dependencies"]).lower()
    extras = project["project"]["optional-dependencies"]
    assert "allantools" not in base and any("allantools" in d for d in extras["identify"])
    log = tmp_path / "still.csv"
    rows = "\n".join(f"{k / 200},{0.01 * (-1) ** k},9.81,{0.001 * (-1) ** k}"
                     for k in range(2000))
    log.write_text("t,accel_fwd,accel_up,gyro\n" + rows + "\n")
    done = without("allantools", ["identify", "imu", str(log)])
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "pip install 'upright[identify]'" in done.stderr
