"""The loop closes: the hobby robot configured 30% wrong in its centre of mass's height (so its
inertia, m l²/3, 69% wrong) balances, but falls from a push the right design survives; its own
balancing log — its wrong design driving the true robot slowly with the excitation added —
identifies the robot, and the redesign survives the push. The truth is the simulator's robot,
which the identifier does not see."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from upright.app.cli import main
from upright.config.build import DesignConfig, load_config
from upright.identify.balance import balance_log, channel_sigmas, fit_balance
from upright.plants.disturbances import Push
from upright.sim.simulate import Scenario

from .conftest import hobby_and_wrong

PUSH = 0.4  # N·s at the centre of mass: the right design leans 16°, the wrong one 19°


@pytest.fixture(scope="module")
def configs(tmp_path_factory: pytest.TempPathFactory) -> tuple[DesignConfig, DesignConfig]:
    right, wrong = hobby_and_wrong(tmp_path_factory.mktemp("balance"))
    return load_config(right), load_config(wrong)


def pushed(design: DesignConfig, truth: DesignConfig) -> tuple[str, float]:
    """``design``'s controller and estimator on the true robot through the push."""
    suite = truth.sensors(default=True)
    run = Scenario(x0=np.zeros(4), duration=5.0, disturbances=(Push(2.0, PUSH),)).simulate(
        truth.robot, design.controller("lqr"), actuator=truth.actuator, sensors=suite,
        estimator=design.estimator("ekf", suite, 200.0), seed=1)
    return run.status, float(np.degrees(np.max(np.abs(run.x[:, 2]))))


def test_a_wrong_design_is_identified_from_its_own_balancing_log_and_redesigned(
        configs: tuple[DesignConfig, DesignConfig]) -> None:
    right, wrong = configs
    # designed on the duty, the design for a centre of mass 30% high no longer falls through
    # the push (it did when designed on torque); it leans further (measured 19.2° against
    # 15.9°)
    (status_right, tilt_right), (status_wrong, tilt_wrong) = (pushed(right, right),
                                                              pushed(wrong, right))
    assert status_right == status_wrong == "completed" and tilt_wrong > 1.1 * tilt_right
    suite = right.sensors(default=True)
    assert suite is not None and suite.imu is not None and suite.encoder is not None
    imu, sigma = suite.imu, channel_sigmas(suite)
    assert wrong.drive is not None
    truth = right.robot
    fits, errors = [], []
    for seed in range(6):  # six logs: the claim is about the fit's spread, not one draw's
        log = balance_log(wrong, robot=truth, seed=seed)
        fit = fit_balance(log["duty"], log["battery"], log["gyro"], log["accel_fwd"],
                          log["encoder"], rate=200.0, robot=wrong.robot,
                          motor=wrong.drive.motor, imu_height=imu.height, sigma=sigma)
        l, I = fit["com_height"], fit["body_inertia"]
        assert l.value is not None and I.value is not None
        fits.append((l.value, I.value))
        errors.append((abs(l.value / truth.com_height - 1), abs(I.value / truth.I - 1)))
    # from 30% and 69% wrong to within 1.2% and 4.1% on seeds 0–11 (medians 0.2% and 0.6%;
    # it was 1.0% and 4.3%, 5.3% and 19% on seed 8, and 24% once the IMU's noise was the
    # DLPF's: the wrong design sways ±5° at 3 Hz, its wheels reversing every sway, and the
    # fit now leaves out the ticks whose friction it cannot know and fits its noise level).
    # The bounds sit 2× beyond the worst measured, so a CPU's rounding cannot cross them.
    worst_l, worst_I = np.max(np.array(errors), axis=0)
    assert worst_l < 0.025 and worst_I < 0.09, errors
    l_value, I_value = fits[int(np.argsort([e[0] for e in errors])[2])]  # a middling fit
    redesigned = replace(wrong, robot=replace(wrong.robot, com_height=l_value,
                                              body_inertia=I_value))
    status, tilt = pushed(redesigned, right)
    assert status == "completed" and tilt < 1.05 * tilt_right < tilt_wrong


@pytest.mark.parametrize("gyro_scale", [0.03, -0.03, None])
def test_the_gyro_scale_is_identified_and_l_and_i_hold_their_intervals(
        configs: tuple[DesignConfig, DesignConfig], gyro_scale: float | None,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 26, item 2: the balance fit found +2.4% of gyro scale error on a log with none, l
    absorbing 3× the error and I 10×, l from −15% to +7% with the datasheet's ±3% drawn, and
    its intervals missed l 1 time in 4. With its noise level fitted (maximum likelihood) the
    log pins the scale: on four logs each of the design driving the robot with a +3%, a −3%
    and the part's own drawn scale error, l within 3% (measured: 0.5% at worst) and I within
    3% (1.3%), and the 95% intervals hold l and the scale at least 3 times in 4 (measured:
    l 21 of 24 over 8 seeds each)."""
    from upright.sense.sensors import SensorSuite

    right, _ = configs
    if gyro_scale is not None:
        drawn = SensorSuite.reset

        def reset(self: SensorSuite, rng: np.random.Generator) -> object:
            state = drawn(self, rng)
            state.scale[2] = 1.0 + gyro_scale
            return state

        monkeypatch.setattr(SensorSuite, "reset", reset)
    suite = right.sensors(default=True)
    assert suite is not None and suite.imu is not None and suite.encoder is not None
    imu, sigma = suite.imu, channel_sigmas(suite)
    assert right.drive is not None
    truth = right.robot
    held = {"l": 0, "scale": 0}
    for seed in range(4):
        log = balance_log(right, seed=seed)
        rng = np.random.default_rng(seed)  # the run's own draws, in the simulator's order
        right.actuator.reset(rng)
        true_scale = SensorSuite.reset(suite, rng).scale[2] - 1.0
        fit = fit_balance(log["duty"], log["battery"], log["gyro"], log["accel_fwd"],
                          log["encoder"], rate=200.0, robot=right.robot,
                          motor=right.drive.motor, imu_height=imu.height, sigma=sigma)
        l, I, scale = fit["com_height"], fit["body_inertia"], fit["gyro_scale_error"]
        assert l.value == pytest.approx(truth.com_height, rel=0.03)
        assert I.value == pytest.approx(truth.I, rel=0.03)
        assert scale.value == pytest.approx(true_scale, abs=0.01)
        held["l"] += l.ci[0] <= truth.com_height <= l.ci[1]
        held["scale"] += scale.ci[0] <= true_scale <= scale.ci[1]
    assert min(held.values()) >= 3, held


def test_the_fit_says_when_the_wheels_hover_about_standstill(
        configs: tuple[DesignConfig, DesignConfig], tmp_path: Path) -> None:
    right, _ = configs
    log = balance_log(right, seed=1, speed=0.0, seconds=10.0)
    assert right.drive is not None
    fit = fit_balance(log["duty"], log["battery"], log["gyro"], log["accel_fwd"],
                      log["encoder"], rate=200.0, robot=right.robot, motor=right.drive.motor,
                      imu_height=0.12, sigma=(8e-4, 0.04, 8e-4))
    assert any("reversed" in w for w in fit.warnings), fit.warnings


def test_the_balancing_experiment_from_the_command_line(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    import json
    import tomllib

    right, wrong = hobby_and_wrong(tmp_path)
    log, out = tmp_path / "balance.csv", tmp_path / "identified.toml"
    assert main(["run", str(right), "--sim", "--experiment", "balance", "--log", str(log)]) == 0
    capsys.readouterr()
    assert main(["identify", "balance", str(log), "--config", str(wrong), "--out", str(out),
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    robot = tomllib.loads(out.read_text())["wheeled_robot"]
    # measured 0.09% high and 1.0% low, the truth in both intervals (it was 3.8% low and 11%
    # high, and 4.9% and 17% once the IMU's noise was the DLPF's: the filter's process noise,
    # fixed five times too high, biased the closed-loop fit; its level is fitted now)
    assert robot["com_height"] == pytest.approx(0.1, rel=0.02)
    assert robot["body_inertia"] == pytest.approx(0.003, rel=0.05)
    assert result["whitened_rms"] == pytest.approx(1.0, abs=0.1)  # the noise as modelled
    low, high = result["parameters"]["com_height"]["ci"]
    assert low <= 0.1 <= high



def test_the_balancing_experiment_on_the_robot_adds_the_excitation(tmp_path: Path) -> None:
    """On the robot (a fake MPU-6050, encoders and H-bridge): the balancing runtime's
    controller adds the excitation's ±0.01 sequence, a new sign with probability 0.1 a tick,
    to what the mapper asks (the first tick, from the same state, differs by exactly it)."""
    from upright.app.runtime_setup import _runtime
    from upright.drivers.battery import FixedBattery
    from upright.drivers.mpu6050 import MPU6050Driver
    from upright.runtime import HardwareBackend, VirtualClock

    from .test_drivers import Encoder, FakeMPU6050Bus, Motors

    right, _ = hobby_and_wrong(tmp_path)
    config = load_config(right)
    assert config.tables is not None  # the fake IMU is no robot: its tilt would trip the cut-off
    config = replace(config, tables=config.tables.model_copy(update={"safety": None}))
    suite = config.sensors(default=True)
    assert suite is not None
    from upright.control.excitation import Excited

    duties, controllers = [], []
    for excitation in (None, {"amplitude": 0.01, "switch": 0.1, "seed": 4}):
        imu = MPU6050Driver(FakeMPU6050Bus(), sleep=lambda s: None, calibration_samples=10)
        motors = Motors()
        backend = HardwareBackend(imu, [Encoder(), Encoder()], motors, FixedBattery(12.0))
        runtime = _runtime(config, backend, config.estimator("ekf", suite, 200.0), "lqr",
                           VirtualClock(), None, rate=200.0, x0=[0.0] * 4, label="test",
                           reference=lambda t: [0.15 * t, 0.15, 0.0, 0.0],
                           excitation=excitation)
        run = runtime.run(1.0)
        assert run.status == "completed"
        duties.append(np.array(motors.duties[:run.ticks]))
        controllers.append(runtime.controller)
    excited = controllers[1]
    assert isinstance(excited, Excited) and not isinstance(controllers[0], Excited)
    sequence = np.array(excited.excitation)
    assert sequence.size >= run.ticks and np.all(np.abs(sequence) == 0.01)
    assert 5 < np.count_nonzero(np.diff(sequence)) < 60  # ~0.1 a tick of 200
    first = duties[1][0] - duties[0][0]
    assert first == pytest.approx(sequence[-run.ticks], abs=1e-12)


def test_the_simulated_logs_battery_is_its_terminals_with_the_sag(
        configs: tuple[DesignConfig, DesignConfig], tmp_path: Path) -> None:
    """Issue 26, item 7: upright's simulated balancing log wrote the open-circuit voltage in
    its battery column, where the docs (and a real robot's divider or INA219) give the
    terminal voltage, sagging with the motors' current. Checked against the current the drive
    law's own torque implies (τ = n(ηK i − τ_c) driving forward): V = V_oc − n R_b d i."""
    from upright.actuate.motors import motor_torque
    from upright.identify.balance import terminal_column
    from upright.identify.logs import read_samples

    right, _ = configs
    drive = right.actuator
    suite = right.sensors(default=True)
    run = Scenario(x0=np.zeros(4), duration=2.0).simulate(
        right.robot, right.controller("lqr"), actuator=drive, sensors=suite,
        estimator=right.estimator("ekf", suite, 200.0), seed=3,
        reference=lambda t: [0.15 * t, 0.15, 0.0, 0.0])
    column = terminal_column(drive, run)
    q = drive.drive_params()
    n, K, eta, tc, Voc, Rb = q[0], q[2], q[3], q[4], q[7], q[8]
    S = int(run.meta["substeps"])
    x = run.x[: run.tk.size * S]
    speeds = (x[:, 1] / drive.wheel_radius + x[:, 3]).reshape(-1, S).mean(axis=1)
    duty = run.u_held[:, 0]
    forward = (speeds > 0.5) & (np.abs(duty) > 0.05)
    assert forward.sum() > 100
    current = np.array([(motor_torque(q, d, w) / n + tc) / (eta * K)
                        for d, w in zip(duty[forward], speeds[forward], strict=True)])
    expected = Voc - n * Rb * duty[forward] * current
    lsb = 0.004 if drive.monitor is not None and drive.monitor.kind == "ina219" else 1e-9
    np.testing.assert_allclose(column[forward], expected, atol=lsb)
    assert np.ptp(column) > 0.1 and column.min() < Voc - 0.1  # it sags, by tenths of a volt
    # and the runtime's log, what `identify balance` reads, holds the same kind of reading
    log = tmp_path / "balance.csv"
    hobby, _ = hobby_and_wrong(tmp_path)
    assert main(["run", str(hobby), "--sim", "--experiment", "balance", "--log",
                 str(log)]) == 0
    columns, _ = read_samples(log)
    assert np.ptp(columns["battery"]) > 0.1 and columns["battery"].min() < Voc - 0.1


def test_behind_a_narrow_dlpf_the_noise_is_modelled_coloured_and_the_intervals_hold(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 26: the balance fit read the IMU's noise as white; behind a 21 Hz DLPF (at a
    200 Hz loop the noise of neighbouring ticks is nearly the same) the closed loop turned
    that into a bias its intervals did not allow for. With ``bandwidth`` the fit carries the
    DLPF's noise states (its innovations form, ``sense.dlpf.innovations``). On the hobby robot
    with its gyro 3% off, six logs: the coloured fit's intervals hold I and the scale on all
    six and l on five (measured on 12: I and the scale 12, l 10; |z| at most 1.9, 1.7); the
    white fit's miss the scale on four or more (measured: 10 of 12, |z| 2.5–6)."""
    import tomllib

    from upright.app.template import config_template
    from upright.config import parse_config
    from upright.sense.sensors import SensorSuite

    data = tomllib.loads(config_template("hobby"))
    data["sensors"]["imu"]["bandwidth"] = 21.0
    config = parse_config(data)
    drawn = SensorSuite.reset

    def reset(self: SensorSuite, rng: np.random.Generator) -> object:
        state = drawn(self, rng)
        state.scale[2] = 1.03
        return state

    monkeypatch.setattr(SensorSuite, "reset", reset)
    suite = config.sensors(default=True)
    assert suite is not None and suite.imu is not None and config.drive is not None
    truth = {"com_height": config.robot.com_height, "body_inertia": config.robot.I,
             "gyro_scale_error": 0.03}
    held: dict[object, dict[str, int]] = {bw: dict.fromkeys(truth, 0) for bw in (None, 21.0)}
    for seed in range(6):
        log = balance_log(config, seed=seed)
        for bandwidth in (None, 21.0):
            fit = fit_balance(log["duty"], log["battery"], log["gyro"], log["accel_fwd"],
                              log["encoder"], rate=200.0, robot=config.robot,
                              motor=config.drive.motor, imu_height=suite.imu.height,
                              sigma=channel_sigmas(suite), bandwidth=bandwidth)
            for name, value in truth.items():
                ci = fit[name].ci
                assert ci is not None
                held[bandwidth][name] += ci[0] <= value <= ci[1]
    coloured, white = held[21.0], held[None]
    assert coloured["body_inertia"] == coloured["gyro_scale_error"] == 6, held
    assert coloured["com_height"] >= 5, held
    assert white["gyro_scale_error"] <= 2, held
