"""Designed for the robot it drives (issue 23): the hobby preset designed on the duty, with the
motors' back-EMF damping in the plant, meets classical margins on the loop it runs with every
estimator, and its nonlinear robot stays up where the torque design fell.

Each test here failed on the torque design with the mapper's back-EMF feed-forward (0.952–1.28
in gain and 4.3° of phase; every tilt filter's loop unstable; the friction compensation taken
from the estimated speed's sign)."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from upright.actuate.motors import POLOLU_25D_HP_12V_47
from upright.app.template import config_template
from upright.config import parse_config
from upright.robust.loops import sampled_loop
from upright.robust.margins import margins

MODEL_BASED = ("ekf", "kalman")
TILT_FILTERS = ("complementary", "tilt_kalman")


def _preset(robot: str) -> dict[str, Any]:
    """What `upright init --robot ROBOT` writes, parsed."""
    return tomllib.loads(config_template(robot))  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def hobby() -> dict[str, Any]:
    return _preset("hobby")


@pytest.mark.parametrize("estimator", MODEL_BASED + TILT_FILTERS)
def test_the_hobby_presets_margins_on_the_duty(hobby: dict[str, Any], estimator: str) -> None:
    """The done-when's numbers: gain ≤ 0.5 and ≥ 2, phase ≥ 30°, delay ≥ 2 periods with the EKF
    and the Kalman filter; ≤ 0.6 and ≥ 1.6 with the complementary filter (τ = 1 s) and the
    angle/bias Kalman filter (the margins of the loop the robot runs: its estimator, the
    mapper at the battery it believes, the plant at the battery it has)."""
    data = copy.deepcopy(hobby)
    data["estimator"]["kind"] = estimator
    assert data["estimator"]["tau"] == 1.0
    m = margins(sampled_loop(parse_config(data), estimator))
    low, high = (0.5, 2.0) if estimator in MODEL_BASED else (0.6, 1.6)
    assert m.stable and m.gain_down is not None and m.gain_up is not None
    assert m.gain_down <= low and m.gain_up >= high, (m.gain_down, m.gain_up)
    assert m.phase is not None and m.phase >= 30.0
    assert m.delay_periods is not None and m.delay_periods >= 2.0


def test_the_seed_robot_with_the_ekf_meets_the_first_set() -> None:
    config = parse_config(_preset("seed"))
    for loop in (sampled_loop(config), sampled_loop(config, "ekf")):
        m = margins(loop)
        assert m.gain_down is not None and m.gain_down <= 0.5
        assert m.gain_up is not None and m.gain_up >= 2.0
        assert m.phase is not None and m.phase >= 30.0
        assert m.delay_periods is not None and m.delay_periods >= 2.0


def _motor(kt_scale: float) -> dict[str, Any]:
    m = POLOLU_25D_HP_12V_47
    return {"preset": "custom", "resistance": m.resistance,
            "torque_constant": m.torque_constant * kt_scale, "efficiency": m.efficiency,
            "friction_torque": m.friction_torque, "rated_voltage": m.rated_voltage}


@pytest.mark.parametrize("estimator", MODEL_BASED + TILT_FILTERS)
def test_the_hobby_robot_survives_a_minute_off_its_battery_and_motor_constant(
        hobby: dict[str, Any], estimator: str) -> None:
    """The full stack (sensors, estimator, mapper, friction, sag) through the preset's push,
    60 s, with the battery anywhere from 9.9 to 12.6 V while the mapper believes [hardware]'s
    fixed 11.1 V, and the motor constant ±20% (measured: the last 10 s within 0.06–2.2° peak
    to peak)."""
    for volts in (9.9, 12.6):
        for kt in (0.8, 1.2):
            data = copy.deepcopy(hobby)
            data["estimator"]["kind"] = estimator
            data["scenario"]["duration"] = 60.0
            data["battery"].update(voltage=volts, empty_voltage=min(9.9, volts - 0.5))
            data["motor"] = _motor(kt)
            assert data["hardware"]["battery_monitor"] == "fixed"
            run = parse_config(data).run("lqr")
            assert run.status == "completed", (estimator, volts, kt, run.reason)
            late = run.x[run.t > 50.0, 2]
            assert np.ptp(late) < math.radians(5.0), (estimator, volts, kt)


def test_the_nominal_robot_settles_instead_of_rocking(hobby: dict[str, Any]) -> None:
    """Regression: the friction compensation took its direction from the estimated wheel
    speed; near standstill that sign was wrong, it cancelled the balance command, the wheels
    stuck and the nominal robot rocked ±6° forever. With ideal sensors (the true state) and
    through the EKF, the tilt after 10 s now stays within 0.5° peak to peak."""
    data = copy.deepcopy(hobby)
    data["scenario"]["duration"] = 20.0
    data["disturbance"] = []
    config = parse_config(data)
    for sensed in (False, True):
        run = config.run("lqr", sensed=sensed)
        assert run.status == "completed"
        late = run.x[run.t > 10.0, 2]
        assert np.ptp(late) < math.radians(0.5), (sensed, math.degrees(np.ptp(late)))


def test_the_mapper_scales_by_the_battery_the_robot_believes(hobby: dict[str, Any]) -> None:
    """A fixed monitor: the mapper (and the C export's starting voltage) believe [hardware]'s
    constant whatever the charge, so a flat battery gives less torque than designed; an INA219:
    the reading follows the charge, in its 4 mV steps."""
    from upright.export.record import design_record

    fixed = parse_config(hobby)
    assert fixed.drive is not None
    assert fixed.drive.battery.open_circuit == 12.6 and fixed.drive.battery_voltage() == 11.1
    assert fixed.controller("lqr").inner.voltage == 11.1  # type: ignore[attr-defined]
    assert design_record(fixed, "lqr")["pwm"]["battery_voltage"] == 11.1
    data = copy.deepcopy(hobby)
    data["hardware"]["battery_monitor"] = "ina219"
    data["battery"]["charge"] = 0.5
    measured = parse_config(data)
    assert measured.drive is not None
    truth = measured.drive.battery.open_circuit
    assert truth == pytest.approx(11.25)
    reading = measured.drive.battery_voltage()
    assert abs(reading - truth) <= 0.002 and round(reading / 0.004) * 0.004 == reading
    # the sampled loop's gain at the plant is the true voltage over the believed one: a
    # fixed 11.1 V on a full 12.6 V pack puts the loop 12.6/11.1 above its design, which
    # the margins are measured from
    full = margins(sampled_loop(fixed))
    ideal = copy.deepcopy(hobby)
    ideal["hardware"]["battery_voltage"] = 12.6
    matched = margins(sampled_loop(parse_config(ideal)))
    assert full.gain_down == pytest.approx(matched.gain_down * 11.1 / 12.6, rel=1e-5)


def test_the_duty_gains_are_the_torque_gains_over_beta_v(hobby: dict[str, Any],
                                                          tmp_path: Path) -> None:
    """`upright design`'s duty gains are K/(β V_believed): no back-EMF term."""
    from upright.app.report import design_report

    config = parse_config(hobby)
    assert config.drive is not None
    report = design_report(config.robot, config.Q, config.R, drive=config.drive)
    section = report.motor_section()
    assert section is not None
    m = config.drive.motor
    beta = config.drive.motors * m.efficiency * m.torque_constant / m.resistance
    np.testing.assert_allclose(section["duty_gain"], config.lqr().K[0] / (beta * 11.1),
                               rtol=1e-12)
    assert section["believed_voltage"] == 11.1 and section["battery_voltage"] == 12.6


ACCEPTED = ("wheeled_robot.body_mass", "wheeled_robot.com_height", "wheeled_robot.wheel_radius",
            "wheeled_robot.wheel_mass", "wheeled_robot.rotor_inertia",
            "wheeled_robot.gear_ratio", "motor.resistance", "motor.torque_constant",
            "motor.efficiency", "motor.friction_torque", "battery.voltage",
            "battery.internal_resistance", "battery.charge", "sensors.imu.height",
            "sensors.imu.bandwidth", "sensors.encoder.counts_per_rev", "scenario.x0[2]",
            "disturbance[0].impulse", "disturbance[0].time", "hardware.battery_voltage")


def _study(hobby: dict[str, Any], key: str) -> Any:
    from upright.robust.monte_carlo import Study

    data = copy.deepcopy(hobby)
    data["scenario"]["duration"] = 8.0
    data["robust"] = {"samples": 2, "duration": 8.0, key: {"dist": "uniform", "rel_range": 0.2}}
    return Study.from_data(data)


@pytest.mark.parametrize("key", ACCEPTED)
def test_every_key_a_monte_carlo_accepts_reaches_the_robot(hobby: dict[str, Any],
                                                          key: str) -> None:
    """Regression: motor keys on a preset motor were silently ignored (six draws, six
    identical runs). Each accepted key, 15% below its nominal value, changes the run."""
    from upright.robust.monte_carlo import run_document

    study = _study(hobby, key)
    (parameter,) = study.parameters
    runs = []
    for factor in (1.0, 0.85):
        data = study.with_values({key: parameter.nominal * factor})
        _, run = run_document(study, data, 0, {}, record=True, catch=False)
        assert run is not None
        runs.append(run)
    a, b = runs
    n = min(a.x.shape[0], b.x.shape[0])
    assert np.max(np.abs(a.x[:n] - b.x[:n])) > 1e-9, key


@pytest.mark.parametrize("key", ["lqr.R", "estimator.tau", "pid.kp", "safety.tilt_cutoff_deg",
                                 "scenario.rate", "hardware.i2c_bus", "motor.rated_voltage",
                                 "runtime.max_late"])
def test_a_key_no_sample_would_see_is_refused_by_name(hobby: dict[str, Any], key: str) -> None:
    import re

    from upright.errors import ConfigError

    with pytest.raises(ConfigError, match="^" + re.escape(f"robust.{key}: not varied")):
        _study(hobby, key)


ISSUE_TABLE = """
[robust]
samples = 500
duration = 8.0
"wheeled_robot.body_mass" = {dist = "uniform", rel_range = 0.1}
"wheeled_robot.wheel_mass" = {dist = "uniform", rel_range = 0.1}
"wheeled_robot.com_height" = {dist = "uniform", rel_range = 0.1}
"motor.torque_constant" = {dist = "uniform", rel_range = 0.1}
"motor.resistance" = {dist = "uniform", rel_range = 0.1}
"battery.charge" = {dist = "uniform", low = 0.01, high = 1.0}
"""


def test_the_monte_carlo_of_the_hobby_preset_survives_with_99_percent_confidence(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The done-when's study: ±10% masses, centre-of-mass height, motor constant and
    resistance (on the preset motor), the battery anywhere over its charge (9.9–12.6 V, the
    mapper believing [hardware]'s fixed 11.1 V), the IMU's bias and scale drawn by every run,
    through the full stack and the preset's 0.3 N·s push: the 95% interval's lower end of the
    survival at least 99% (500 of 500 measured; the torque design fell beyond a 0.952–1.28
    duty error, i.e. below 10.57 V on this belief)."""
    import json

    from upright.app.cli import main

    path = tmp_path / "hobby.toml"
    text = config_template("hobby")  # without its own [robust]: the issue's table instead
    path.write_text(text[:text.index("\n# [robust]")] + "\n" + ISSUE_TABLE)
    assert main(["robust", str(path), "--out", str(tmp_path / "out"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)["summary"]
    assert summary["valid"] == 500 and summary["survival_ci95"][0] >= 0.99, summary


def test_check_warns_where_a_fixed_battery_belief_leaves_thin_margins(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The preset: no warning. The complementary filter with a tick of delay on a pack run
    down to 7 V: its lower gain margin (through the IMU's DLPF, 0.464) is within 1.25× of the
    empty pack against the fixed 11.1 V belief, and check says so, naming the key; an INA219
    makes the belief follow the pack."""
    import json

    import tomli_w

    from upright.app.cli import main
    from upright.robust.loops import sampled_loop
    from upright.robust.margins import margins

    def check(data: dict[str, Any]) -> list[str]:
        path = tmp_path / "robot.toml"
        path.write_text(tomli_w.dumps(data))
        assert main(["check", str(path), "--json"]) == 0
        result = json.loads(capsys.readouterr().out)
        assert result["ok"]
        return list(result["warnings"])

    hobby = _preset("hobby")
    # its margins hold over the pack's range; what the belief does to its EKF is said (the
    # issue-24 warning: tests/test_estimation.py measures it)
    (ekf,) = check(hobby)
    assert "torque than the EKF is told" in ekf and "gain margins" not in ekf
    late = copy.deepcopy(hobby)
    late["scenario"]["delay_ticks"] = 1
    late["estimator"]["kind"] = "complementary"
    late["battery"]["empty_voltage"] = 7.0
    (warning,) = check(late)
    m = margins(sampled_loop(parse_config(late), "complementary"))
    factor = (7.0 / 12.6) / m.gain_down  # the empty pack's duty gain against the margin
    assert factor < 1.25
    assert warning.startswith('hardware.battery_monitor = "fixed"') and f"{factor:.2f}×" in warning
    late["hardware"]["battery_monitor"] = "ina219"
    assert check(late) == []


@pytest.fixture(scope="module")
def turning() -> Any:
    return parse_config(_preset("turning"))


def test_the_turning_loop_closes_as_the_state_feedback_it_is(turning: Any) -> None:
    """Oracle: closed (f = 1), the turning robot's loop broken at both duties, and at either
    alone, has the eigenvalues of Φ − Γ K_d built independently (the duty model's ZOH by the
    matrix exponential, K_d = K/(β V_believed), at the config's battery)."""
    from scipy.linalg import expm

    from upright.actuate.pwm import damped_model
    from upright.robust.turning import turning_loop

    d = turning.drive
    m = d.motor
    beta = (d.motors / 2) * m.efficiency * m.torque_constant / m.resistance
    model = damped_model(turning.robot, m, d.motors)
    A, B = np.asarray(model.A), np.asarray(model.B) * beta * d.battery.open_circuit
    dt = 1.0 / turning.scenario.rate
    block = np.zeros((8, 8))
    block[:6, :6], block[:6, 6:] = A * dt, B * dt
    E = expm(block)
    K_d = turning.lqr().K / (beta * d.battery_voltage())
    expected = np.sort_complex(np.linalg.eigvals(E[:6, :6] - E[:6, 6:] @ K_d))
    for broken in ("both", "left", "right"):
        loop = turning_loop(turning, None, broken)
        eig = np.linalg.eigvals(loop.closed(1.0))
        eig = np.sort_complex(eig[np.abs(eig) > 1e-9])  # less the input history's zeros
        np.testing.assert_allclose(eig, expected, atol=1e-9)


@pytest.mark.parametrize("estimator", [None, "ekf", "kalman"])
def test_the_turning_robots_margins_meet_the_first_set(turning: Any,
                                                       estimator: str | None) -> None:
    """Its margins were refused ("two inputs"); now both wheels' duties together (the
    battery, the motor constant) and each wheel's alone: ≤ 0.5 and ≥ 2, ≥ 30°, ≥ 2 periods."""
    from upright.robust.turning import turning_loop

    for broken in ("both", "left", "right"):
        m = margins(turning_loop(turning, estimator, broken))
        assert m.stable, broken
        assert m.gain_down is not None and m.gain_down <= 0.5, broken
        assert m.gain_up is not None and m.gain_up >= 2.0, broken
        assert m.phase is not None and m.phase >= 30.0, broken
        assert m.delay_periods is not None and m.delay_periods >= 2.0, broken
        assert (m.disk is None) is (broken == "both")  # a MIMO disk margin is not claimed


def test_design_require_finds_weights_that_meet_the_margins(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """R = 0.1 on the hobby robot is unstable at 200 Hz (the review's table); --require finds
    weights whose loops, the true state's and the EKF's, meet gain ≤ 0.5 and ≥ 2, 30° and two
    periods — checked here independently on the config it writes, whose comments are kept —
    without slowing the design below half its pace."""
    import json

    from upright.app.cli import main
    from upright.config import load_config

    text = config_template("hobby").replace("\nR = 100.0 ", "\nR = 0.1 ")
    assert "\nR = 0.1 " in text
    path, out = tmp_path / "fast.toml", tmp_path / "tuned.toml"
    path.write_text(text)
    assert not margins(sampled_loop(load_config(path))).stable
    assert main(["design", str(path), "--require", "--out", str(out), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["met"] and result["written"] == str(out)
    tuned = load_config(out)
    for estimator in (None, "ekf"):
        m = margins(sampled_loop(tuned, estimator))
        assert m.gain_down <= 0.5 and m.gain_up >= 2.0 and m.phase >= 30.0, estimator
        assert m.delay_periods >= 2.0, estimator
    slowest = float(np.min(np.abs(tuned.lqr().poles.real)))
    assert slowest >= 0.5 * float(np.min(np.abs(load_config(path).lqr().poles.real)))
    kept = [line for line in text.splitlines() if not line.startswith(("Q = ", "R = "))]
    assert [line for line in out.read_text().splitlines()
            if not line.startswith(("Q = ", "R = "))] == kept  # every other line as it was
    assert main(["design", str(path), "--require", "--out", str(out)]) == 2  # exists


def test_design_require_says_which_requirement_cannot_be_met(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """The complementary filter cannot reach 4× up on this robot at 200 Hz (through the IMU's
    DLPF, which takes the accelerometer's high-frequency path out of the loop; without it an
    independent search found 1.6–1.7× at best): exit 1, and why, naming the loop and the
    margin."""
    import json

    from upright.robust.require import Requirement, meet

    data = _preset("hobby")
    data["estimator"]["kind"] = "complementary"
    tuned = meet(parse_config(data), requirement=Requirement(gain=4.0), max_evaluations=40)
    assert not tuned.met
    assert tuned.binding.startswith("complementary: gain up") and "gain up" in tuned.why
    path = tmp_path / "cf.toml"
    import tomli_w

    path.write_text(tomli_w.dumps(data))
    from upright.app.cli import main

    assert main(["design", str(path), "--require", "--min-gain", "1.6", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["met"]  # 1.6× it meets as it is


def test_the_robust_pages_margins_table_is_what_the_code_computes() -> None:
    from .doc_tables import margins_table

    page = (Path(__file__).parent.parent / "docs" / "robust.md").read_text()
    assert margins_table() in page


def _small_robot() -> dict[str, Any]:
    """The issue's hobbyist robot: 0.6 kg, its centre of mass at 8 cm, no controller tables."""
    data = _preset("hobby")
    data["wheeled_robot"].update(body_mass=0.6, com_height=0.08)
    for table in ("pid", "cascade", "place"):
        del data[table]
    return data


def test_the_controllers_defaults_come_from_the_robot() -> None:
    """Regression: [pid], [cascade] and [place] defaulted to the seed's constants whatever the
    robot (on this one the PID fell at 0.30 s and the cascade chattered at full duty, 4 m
    away, both called "stayed up"). Now the cascade is the LQR's own (its inner PD k₃, k₄ and
    outer PD −k₁/k₃, −k₂/k₃), [place] the LQR's poles, and each run's verdict is up."""
    from upright import metrics
    from upright.control.controllers import CascadePID

    config = parse_config(_small_robot())
    K = config.lqr().K
    tables = config.tables
    assert tables is not None
    expected = CascadePID.from_state_feedback(K)
    assert tables.cascade.inner_kp == pytest.approx(expected.inner.kp)
    assert tables.cascade.inner_kd == pytest.approx(expected.inner.kd)
    assert tables.cascade.outer_kp == pytest.approx(expected.outer.kp)
    assert tables.cascade.outer_kd == pytest.approx(expected.outer.kd)
    placed = np.sort_complex([complex(p[0], p[1]) if isinstance(p, list) else complex(p)
                              for p in tables.place.poles])
    np.testing.assert_allclose(placed, np.sort_complex(config.lqr().poles), rtol=1e-9)
    for name in ("lqr", "cascade", "place", "pid"):
        m = metrics(config.run(name))
        assert m.verdict == "up", (name, m.verdict)
    # the PID's integral of the tilt stands in for half the LQR's speed feedback
    model = config.model
    A, B = np.asarray(model.A), np.asarray(model.B)[:, 0]
    lean = 1.0 / (A[1, 2] - B[1] * A[3, 2] / B[3])
    assert tables.pid.ki == pytest.approx(0.5 * abs(K[0, 1] / lean))
    assert (tables.pid.kp, tables.pid.kd) == pytest.approx((K[0, 2], K[0, 3]))


def test_a_runaway_is_not_stayed_up() -> None:
    """The seed's PID on the tilt rolls 9.8 m away: "drifted", not up; a bang-bang gain on the
    seed's 5 N limit: "chatter"; the seed's LQR through its push: up."""
    from upright import StateFeedback, metrics, simulate
    from upright.actuate.saturation import Saturation
    from upright.presets import SEED

    seed = parse_config(_preset("seed"))
    assert metrics(seed.run("pid")).verdict == "drifted"
    assert metrics(seed.run("lqr")).verdict == "up"
    bang = simulate(SEED, StateFeedback([[0.0, 0.0, 5000.0, 0.0]]), x0=[0, 0, 0.05, 0],
                    duration=4.0, actuator=Saturation(5.0), delay_ticks=1)
    m = metrics(bang)
    if not m.fell:
        assert m.verdict == "chatter", m


def test_the_benchmark_numbers_in_the_docs_are_its_results() -> None:
    """docs/robust.md's cost table and the README's Monte Carlo row are what
    benchmarks/bench_robust.py wrote to benchmarks/results/robust.json."""
    import json

    from .doc_tables import bench_rows

    root = Path(__file__).parent.parent
    table, readme = bench_rows(json.loads((root / "benchmarks" / "results" /
                                           "robust.json").read_text()))
    assert table in (root / "docs" / "robust.md").read_text()
    assert readme in (root / "README.md").read_text()


def test_the_robust_pages_dlpf_figures_are_what_the_code_computes() -> None:
    from .doc_tables import dlpf_numbers

    page = (Path(__file__).parent.parent / "docs" / "robust.md").read_text()
    n = dlpf_numbers()
    assert (f"upper gain margin is {n['cf_raw']}× and its delay {n['cf_raw_delay']} periods"
            in page)
    assert f"filtered out: {n['cf']}× and\n  {n['cf_delay']} periods" in page
    assert f"the EKF {n['ekf_raw']} → {n['ekf']} ms of delay" in page
    assert f"falls from {n['cf']} to {n['cf_late']} ({n['cf_raw']} to {n['cf_raw_late']}" in page
    assert float(n["cf"]) > float(n["cf_raw"]) and float(n["ekf"]) < float(n["ekf_raw"])
