"""``upright run --sim --experiment`` writes the bench experiments' logs as the documented CSV,
and ``upright identify swing|wheels`` reads them back into a config ``upright design`` takes:
the hobby robot's own numbers (hidden truth: the identifier sees only the logs and what the
config says is known)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from upright import presets
from upright.app.cli import main
from upright.identify.logs import read_samples


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The hobby robot's config and its three logs: two swings and the wheels."""
    folder = tmp_path_factory.mktemp("bench")
    config = folder / "hobby.toml"
    assert main(["init", "--robot", "hobby", str(config)]) == 0
    for name, extra in (("bare", []), ("loaded", ["--added-mass", "0.2", "--added-distance",
                                                  "0.25"])):
        assert main(["run", str(config), "--sim", "--experiment", "swing", "--duration", "10",
                     "--log", str(folder / f"{name}.csv"), *extra]) == 0
    assert main(["run", str(config), "--sim", "--experiment", "wheels",
                 "--log", str(folder / "wheels.csv")]) == 0
    return folder


def identified(folder: Path, capsys: pytest.CaptureFixture[str], *argv: str
               ) -> tuple[dict, dict]:
    out = folder / f"{argv[0]}-identified.toml"
    capsys.readouterr()
    assert main(["identify", *argv, "--config", str(folder / "hobby.toml"), "--out", str(out),
                 "--plot", str(folder / f"{argv[0]}.png"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert (folder / f"{argv[0]}.png").stat().st_size > 10_000
    assert main(["design", str(out)]) == 0  # the config upright takes as it is
    return result, tomllib.loads(out.read_text())


def test_the_experiment_logs_are_the_documented_csv(bench: Path) -> None:
    columns, rate = read_samples(bench / "wheels.csv")
    assert rate == pytest.approx(200.0)
    assert {"t", "duty", "battery", "accel_fwd", "accel_up", "gyro", "encoder"} <= set(columns)
    assert np.max(np.abs(columns["duty"])) == pytest.approx(0.6)
    # the battery sags under the steps' current and is at its open circuit at rest
    rest = columns["duty"] == 0.0
    assert np.all(columns["battery"][rest] == pytest.approx(12.6))
    assert np.min(columns["battery"]) < 12.6 - 0.1


def test_two_swings_give_the_com_height_and_inertia_into_the_config(
        bench: Path, capsys: pytest.CaptureFixture[str]) -> None:
    result, config = identified(bench, capsys, "swing", str(bench / "bare.csv"),
                                str(bench / "loaded.csv"), "--added-mass", "0.2",
                                "--added-distance", "0.25")
    truth = presets.HOBBY.robot
    robot = config["wheeled_robot"]
    assert robot["com_height"] == pytest.approx(truth.com_height, rel=0.01)
    assert robot["body_inertia"] == pytest.approx(truth.I, rel=0.02)
    for name, value in (("com_height", truth.com_height), ("body_inertia", truth.I)):
        low, high = result["parameters"][name]["ci"]
        assert low <= value <= high, name
    assert all(fit["r2"] > 0.999 for fit in result["fits"])


def test_the_wheels_give_the_motor_into_the_config(bench: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    result, config = identified(bench, capsys, "wheels", str(bench / "wheels.csv"))
    motor, truth = config["motor"], presets.HOBBY.motor
    assert motor["torque_constant"] == pytest.approx(truth.torque_constant, rel=0.01)
    assert motor["friction_torque"] == pytest.approx(truth.friction_torque, rel=0.02)
    assert config["wheeled_robot"]["rotor_inertia"] == pytest.approx(
        presets.HOBBY.robot.rotor_inertia, rel=0.05)
    # the preset has no deadband: the static friction hides it, and the log says so
    assert result["wheels"]["encoder"]["parameters"]["deadband"]["value"] is None
    assert any("deadband" in warning for warning in result["warnings"])


@pytest.mark.parametrize(("argv", "message"), [
    (["run", "NOHW", "--experiment", "swing"], "a [hardware] table (pins, I²C bus) is needed"),
    (["run", "HOBBY", "--sim", "--experiment", "swing", "--angle", "120"], "--angle 120.0"),
    (["run", "--sim", "--experiment", "wheels"], "expected a config with a [wheeled_robot]"),
    (["identify", "swing", "BARE", "BARE", "--config", "HOBBY"], "--added-mass KG"),
    (["identify", "swing", "WHEELS", "--config", "HOBBY"], "no swing"),
    (["identify", "wheels", "BARE", "--config", "HOBBY"], "no battery column"),
    (["identify", "wheels", "WHEELS"], "[wheeled_robot] and [motor]"),
])
def test_bad_experiment_requests_are_one_line(bench: Path, capsys: pytest.CaptureFixture[str],
                                              argv: list[str], message: str) -> None:
    (bench / "nohw.toml").write_text("[wheeled_robot]\n[sensors.imu]\n[sensors.encoder]\n")
    files = {"HOBBY": bench / "hobby.toml", "BARE": bench / "bare.csv",
             "WHEELS": bench / "wheels.csv", "NOHW": bench / "nohw.toml"}
    code = main([str(files[a]) if a in files else a for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_the_wheels_script_runs_on_the_robot_through_the_runtime(
        bench: Path, tmp_path: Path) -> None:
    """On the robot (a fake MPU-6050 on I²C, fake encoders and H-bridge): the runtime plays
    the wheels-off script open loop through the safety layer and logs what identify reads."""
    from upright.app.runtime_setup import experiment_loop
    from upright.config.build import load_config
    from upright.control.script import DutyScript
    from upright.drivers.battery import FixedBattery
    from upright.drivers.mpu6050 import MPU6050Driver
    from upright.runtime import HardwareBackend, VirtualClock
    from upright.sim.experiments import quasistatic_and_dynamic

    from .test_drivers import Encoder, FakeMPU6050Bus, Motors

    config = load_config(bench / "hobby.toml")
    imu = MPU6050Driver(FakeMPU6050Bus(), sleep=lambda s: None, calibration_samples=10)
    motors = Motors()
    backend = HardwareBackend(imu, [Encoder(), Encoder()], motors, FixedBattery(12.3))
    corners = quasistatic_and_dynamic(peak=0.5, ramp=0.5, step=0.4, rest=0.2, hold=0.3)
    script = DutyScript(corners)
    suite = config.sensors(default=True)
    assert suite is not None
    runtime = experiment_loop(config, backend, script, log=tmp_path / "wheels.uplog",
                              guarded=True, clock=VirtualClock(),
                              estimator=config.estimator("complementary", suite, 200.0))
    run = runtime.run(script.duration)
    assert run.status == "completed"
    times = np.arange(run.ticks) / 200.0
    expected = np.interp(times, [c[0] for c in corners], [c[1] for c in corners])
    np.testing.assert_allclose(motors.duties[:run.ticks], expected, atol=1e-12)
    columns, rate = read_samples(tmp_path / "wheels.uplog")
    assert rate == pytest.approx(200.0)
    np.testing.assert_allclose(columns["duty"], expected, atol=1e-12)
    assert np.all(columns["battery"] == 12.3) and "gyro" in columns and "encoder" in columns


def test_identify_out_refuses_what_it_did_not_create(bench: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """Regression: --out overwrote any file without --force, the log it read included (the
    only copy of a measurement replaced by TOML); a log's name went unescaped into the TOML."""
    log = bench / "wheels.csv"
    before = log.read_bytes()
    assert main(["identify", "wheels", str(log), "--out", str(log), "--force"]) == 2
    assert "is one of the files this reads" in capsys.readouterr().err
    assert log.read_bytes() == before
    taken = bench / "taken.toml"
    taken.write_text("# mine\n")
    assert main(["identify", "wheels", str(log), "--config", str(bench / "hobby.toml"),
                 "--out", str(taken)]) == 2
    assert "exists; give --force" in capsys.readouterr().err
    assert taken.read_text() == "# mine\n"
    odd = bench / "a\nb = 1.csv"
    odd.write_bytes(before)
    assert main(["identify", "wheels", str(odd), "--config", str(bench / "hobby.toml"),
                 "--out", str(taken), "--force"]) == 0
    capsys.readouterr()
    text = taken.read_text()
    assert tomllib.loads(text) and "\nb = 1.csv" not in text and "a\\nb = 1.csv" in text


def test_identify_out_edits_the_users_config_in_place(bench: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    """Issue 25: `identify --out` rewrote the whole config (comments and units gone, lists
    exploded, 17-digit floats, tables moved). Now the user's file is edited in place: every
    line it had is kept but the identified keys', which carry a comment saying where the
    value came from and its 95% interval."""
    import json
    import tomllib

    config = bench / "hobby.toml"
    out = tmp_path / "identified.toml"
    assert main(["identify", "swing", str(bench / "bare.csv"), str(bench / "loaded.csv"),
                 "--added-mass", "0.2", "--added-distance", "0.25", "--config", str(config),
                 "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    before, after = config.read_text().splitlines(), out.read_text().splitlines()
    changed = [line for line in after if "identify swing" in line and not line.startswith("#")]
    keys = {line.split("=")[0].strip() for line in changed}
    assert keys == {"com_height", "body_inertia"}, changed
    assert [line for line in before if line.split("=")[0].strip() not in keys] == [
        line for line in after[1:] if line.split("=")[0].strip() not in keys]  # all else kept
    height = result["parameters"]["com_height"]
    line = next(line for line in changed if line.startswith("com_height"))
    low, high = height["ci"]
    assert f"{height['value']:.4g} [{low:.4g}, {high:.4g}] m (95%)" in line
    value = tomllib.loads(out.read_text())["wheeled_robot"]["com_height"]
    assert value == pytest.approx(height["value"], rel=1e-5) and len(repr(value)) <= 10


def test_a_log_without_a_measured_battery_takes_the_configured_pack(
        bench: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The Arduino sketch without a divider logs 0.000 V (issue 27): the fits multiply the
    duty by the battery, so the configured pack's voltage stands in, said on stderr, and the
    motor comes out as from the log's own (sagging) battery to within the sag; a column that
    is zero only in part is refused."""
    from upright.identify.logs import read_samples, write_samples

    columns, _ = read_samples(bench / "wheels.csv")
    sag = 1.0 - float(np.min(columns["battery"])) / 12.6
    flat = dict(columns)
    flat["battery"] = np.zeros_like(columns["battery"])
    write_samples(bench / "wheels-nobattery.csv", flat)
    capsys.readouterr()
    assert main(["identify", "wheels", str(bench / "wheels-nobattery.csv"), "--config",
                 str(bench / "hobby.toml"), "--json"]) == 0
    out, err = capsys.readouterr()
    assert "the battery column is 0 V" in err and "12.6 V throughout" in err
    fit = json.loads(out)["wheels"]["encoder"]["parameters"]
    assert main(["identify", "wheels", str(bench / "wheels.csv"), "--config",
                 str(bench / "hobby.toml"), "--json"]) == 0
    measured = json.loads(capsys.readouterr().out)["wheels"]["encoder"]["parameters"]
    for key in ("kS", "kV", "kA"):  # SysId's constants, in volts: as the pack's, within its sag
        assert fit[key]["value"] == pytest.approx(measured[key]["value"], rel=sag + 0.02), key
    partial = dict(columns)
    partial["battery"] = np.where(np.arange(columns["battery"].size) % 2 == 0,
                                  columns["battery"], 0.0)
    write_samples(bench / "wheels-partial.csv", partial)
    assert main(["identify", "wheels", str(bench / "wheels-partial.csv"), "--config",
                 str(bench / "hobby.toml")]) == 2
    assert "rows at or below 0 V among measured ones" in capsys.readouterr().err
