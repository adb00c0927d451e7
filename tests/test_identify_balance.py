"""The loop closes: the hobby robot configured 30% wrong in its centre of mass's height (so its
inertia, m l²/3, 69% wrong) balances, but falls from a push the right design survives; its own
balancing log — its wrong design driving the true robot slowly with the excitation added —
identifies the robot, and the redesign survives the push. The truth is the simulator's robot,
which the identifier does not see."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from upright.app.cli import main
from upright.config.build import DesignConfig, load_config
from upright.identify.balance import balance_log, fit_balance
from upright.plants.disturbances import Push
from upright.sim.simulate import Scenario

from .conftest import hobby_and_wrong

PUSH = 0.4  # N·s at the centre of mass: the wrong design falls, the right one leans 6°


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
    assert pushed(right, right)[0] == "completed" and pushed(wrong, right)[0] == "fell"
    log = balance_log(wrong, robot=right.robot, seed=1)
    suite = right.sensors(default=True)
    assert suite is not None and suite.imu is not None and suite.encoder is not None
    imu, bandwidth = suite.imu, suite.imu.bandwidth
    sigma = (imu.gyro.noise_density * math.sqrt(bandwidth),
             imu.accel.noise_density * math.sqrt(bandwidth),
             suite.encoder.radians_per_count / math.sqrt(12.0))
    assert wrong.drive is not None
    fit = fit_balance(log["duty"], log["battery"], log["gyro"], log["accel_fwd"],
                      log["encoder"], rate=200.0, robot=wrong.robot, motor=wrong.drive.motor,
                      imu_height=imu.height, sigma=sigma)
    l, I = fit["com_height"], fit["body_inertia"]
    assert l.value is not None and I.value is not None
    truth = right.robot
    # from 30% and 69% wrong to within 10% and 35% (seeds 0-4: 0.3-7.3% and 0.8-27%; on
    # seed 5 the wrong design fell during its own experiment), the truth inside the intervals
    assert l.value == pytest.approx(truth.com_height, rel=0.10) and l.covers(truth.com_height)
    assert I.value == pytest.approx(truth.I, rel=0.35) and I.covers(truth.I)
    redesigned = replace(wrong, robot=replace(wrong.robot, com_height=l.value,
                                              body_inertia=I.value))
    status, tilt = pushed(redesigned, right)
    assert status == "completed" and tilt < 1.2 * pushed(right, right)[1]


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
    assert robot["com_height"] == pytest.approx(0.1, rel=0.03)
    assert robot["body_inertia"] == pytest.approx(0.003, rel=0.10)
    assert result["parameters"]["com_height"]["ci"][0] <= 0.1
    assert main(["run", str(right), "--experiment", "balance"]) == 2  # on the robot: not yet
    assert "on the robot not yet" in capsys.readouterr().err
