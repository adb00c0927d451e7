"""Margins of the loop broken at the plant input (issue 15): by the closed loop's eigenvalues
(bisection) and by the crossings python-control finds on the same loop transfer function."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest

from upright.config.build import load_config
from upright.robust.loops import ideal_loop, sampled_loop
from upright.robust.margins import Loop, crossings, margins

SEED, HOBBY = "seed", "hobby"


@pytest.fixture(scope="module")
def configs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    from upright.app.template import config_template

    found = {}
    for robot in (SEED, HOBBY):
        path = tmp_path_factory.mktemp(robot) / "robot.toml"
        path.write_text(config_template(robot))  # what `upright init --robot ROBOT` writes
        found[robot] = load_config(path)
    return found


def _ss(loop: Loop) -> ct.StateSpace:
    return ct.ss(loop.A, loop.B, -loop.C, 0, loop.dt if loop.dt is not None else 0)


def _frd(loop: Loop) -> ct.FrequencyResponseData:
    omega = loop.grid(3000)
    return ct.frd(_ss(loop), omega[omega < loop.nyquist()])


def test_the_ideal_lqr_has_its_guaranteed_margins_and_python_controls_crossings(configs):
    for robot in (SEED, HOBBY):
        loop = ideal_loop(configs[robot])
        m = margins(loop)
        # the textbook guarantee of state-feedback LQR: gain from 1/2 to ∞, phase ≥ 60°
        assert m.stable and m.gain_down <= 0.5 and m.gain_up is None and m.phase >= 60.0
        gm, pm, _, wpc, wgc, _ = ct.stability_margins(_ss(loop), returnall=True)
        found = crossings(loop)
        assert len(gm) == len(found.gain_margin) == 1 and len(pm) == 1
        assert m.gain_down == pytest.approx(gm[0], rel=1e-6)
        assert m.phase == pytest.approx(pm[0], rel=1e-6)
        assert found.phase_crossover[0] == pytest.approx(wpc[0], rel=1e-6)
        assert found.gain_crossover[0] == pytest.approx(wgc[0], rel=1e-6)
        # the continuous delay margin: the phase margin spent at the crossover
        assert m.delay == pytest.approx(math.radians(pm[0]) / wgc[0], rel=1e-6)
        alpha, _, _ = ct.disk_margins(_ss(loop), loop.grid(5000), skew=0.0)
        assert m.disk == pytest.approx(alpha, rel=1e-5)


def test_the_sampled_loops_margins_agree_by_eigenvalues_and_by_crossings(configs):
    for robot in (SEED, HOBBY):
        for estimator in (None, "ekf"):
            loop = sampled_loop(configs[robot], estimator)
            m = margins(loop)
            assert m.stable
            # python-control on the frequency response of the same state space
            gm, pm, _, _wpc, _wgc, _ = ct.stability_margins(_frd(loop), returnall=True)
            below = [g for g in gm if g < 1]
            above = [g for g in gm if g > 1]
            assert m.gain_down == pytest.approx(max(below), rel=1e-6)
            nyquist = 1.0 / abs(loop.L(loop.nyquist())[0])  # a crossing at ω = π/dt
            assert m.gain_up == pytest.approx(min([*above, nyquist]), rel=1e-6)
            # the phase margin: the smallest |∠L + 180°| over the gain crossovers
            assert m.phase == pytest.approx(min(abs(p) for p in pm), rel=1e-6)
            # the eigenvalues cross the unit circle exactly there
            for f, inside in ((m.gain_down * (1 + 1e-6), True), (m.gain_down * (1 - 1e-6), False),
                              (m.gain_up * (1 - 1e-6), True), (m.gain_up * (1 + 1e-6), False)):
                assert loop.stable(f) is inside, (robot, estimator, f)
            phase = math.radians(m.phase)
            assert loop.stable(np.exp(-1j * phase * (1 - 1e-6)))
            assert not loop.stable(np.exp(-1j * phase * (1 + 1e-6)))


def test_python_controls_polynomial_route_names_crossings_that_are_not_there(configs):
    """Converted to a transfer function, the sampled loop's polynomials are ill-conditioned:
    python-control then lists a gain crossover where |L| is far from 1 (so the report uses
    the state space's own frequency response)."""
    loop = sampled_loop(configs[SEED])
    _, pm, _, _, wgc, _ = ct.stability_margins(_ss(loop), returnall=True)
    magnitudes = np.abs(loop.L(np.asarray(wgc)))
    assert np.max(np.abs(magnitudes - 1.0)) > 0.5  # a "crossover" with |L| ≠ 1
    assert min(pm) < 0  # and a negative phase margin on a loop that is stable
    assert margins(loop).stable and margins(loop).phase > 60


def test_the_delay_margin_by_latency_eigenvalues_and_by_whole_periods(configs):
    for robot, estimator in ((SEED, None), (SEED, "ekf"), (HOBBY, None), (HOBBY, "ekf")):
        loop = sampled_loop(configs[robot], estimator)
        m = margins(loop)
        assert loop.latency is not None and m.delay_route == "eigenvalues"
        rebuilt = loop.latency
        assert rebuilt(m.delay * (1 - 1e-6)).stable()
        assert not rebuilt(m.delay * (1 + 1e-6)).stable()
        # whole periods of latency are z^−d L(z): the crossings' lag/ω decides them exactly
        lag = min(crossings(loop).lag_delay) / loop.dt
        assert rebuilt(math.floor(lag) * loop.dt).stable()
        assert not rebuilt(math.ceil(lag) * loop.dt).stable()
        assert abs(m.delay_periods - lag) < 0.1 * lag  # the fraction: close to lag/ω


def test_the_disk_margin_is_where_a_complex_perturbation_first_destabilises(configs):
    loop = sampled_loop(configs[HOBBY], "ekf")
    m = margins(loop)
    psi = np.linspace(0, 2 * np.pi, 721)

    def worst(alpha: float) -> float:
        delta = alpha * np.exp(1j * psi)
        return max(loop.growth((1 + d / 2) / (1 - d / 2)) for d in delta)

    assert worst(m.disk * 0.999) < 0 < worst(m.disk * 1.01)
    alpha, _, _ = ct.disk_margins(_ss(loop), loop.grid(5000)[:-1], skew=0.0)
    assert m.disk == pytest.approx(alpha, rel=1e-5)


def test_a_gain_inside_the_margin_settles_and_outside_grows_in_the_linear_loop(configs):
    loop = sampled_loop(configs[HOBBY], "ekf")
    m = margins(loop)
    x0 = np.zeros(loop.A.shape[0])
    x0[2] = 0.01  # a tilt

    def peak_late(f: float) -> float:
        Acl = loop.closed(f)
        x = x0.copy()
        for _ in range(40000):  # 200 s: the slowest mode near the margin is slow
            x = Acl @ x
            if np.max(np.abs(x)) > 1e6:  # grown (far beyond the upper margin it grows fast)
                break
        return float(np.max(np.abs(x[:4])))

    for f in (m.gain_down, m.gain_up):
        assert peak_late(f * (1.01 if f < 1 else 0.99)) < 1e-3
        assert peak_late(f * (0.99 if f < 1 else 1.01)) > 1.0


def test_the_nonlinear_robot_survives_the_delay_the_margin_allows(configs):
    """The seed's sampled state feedback with whole periods of delay: the simulator's own loop
    (the controller's command held ``delay_ticks`` late) stays up below the margin and falls
    beyond it."""
    config = configs[SEED]
    periods = margins(sampled_loop(config)).delay_periods
    scenario = dataclasses.replace(config.scenario, duration=10.0, disturbances=(),
                                   x0=[0.0, 0.0, 0.02, 0.0])
    for delay, up in ((math.floor(periods), True), (math.ceil(periods), False)):
        run = dataclasses.replace(config, scenario=scenario, delay_ticks=delay).run(
            "lqr", sensed=False)
        fell = run.x[:, 2].size < 2001 or np.max(np.abs(run.x[-200:, 2])) > 0.5
        assert fell is not up, (delay, periods)


def test_design_reports_the_margins_and_warns_below_two_periods(configs, tmp_path: Path,
                                                                capsys):
    from upright.app.cli import main

    base = tmp_path / "seed.toml"
    assert main(["init", str(base)]) == 0
    late = tmp_path / "late.toml"
    late.write_text(base.read_text().replace("delay_ticks = 0", "delay_ticks = 10"))
    capsys.readouterr()
    for path, warned in ((base, False), (late, True)):
        assert main(["design", str(path), "--json"]) == 0
        done = capsys.readouterr()
        rows = {r["loop"]: r for r in json.loads(done.out)["margins"]["loops"]}
        assert set(rows) == {"lqr", "sampled", "ekf"}
        assert rows["lqr"]["gain_down"] <= 0.5 and rows["lqr"]["phase_deg"] >= 60
        periods = rows["ekf"]["delay_periods"]
        assert (periods < 2) is warned
        assert ("less than two" in done.err) is warned


def test_the_nonlinear_hobby_robot_stays_up_across_its_duty_margins(configs, monkeypatch):
    """Designed on the duty: the sampled loop's gain margins are classical practice's (≤ 0.5
    and ≥ 2), and the nonlinear robot with its motors' friction and the battery's sag stays up
    with the duty reaching the motors anywhere from 0.6 to 2 times what the mapper means (the
    mapper told a battery voltage 1/f of the true one). Regression: designed on torque with the
    back-EMF cancelled, the margins were 0.952–1.28 and the robot fell at f = 0.93."""
    from upright.sim import plant

    config = configs[HOBBY]
    m = margins(sampled_loop(config))
    assert m.gain_down <= 0.5 and m.gain_up >= 2.0 and m.phase >= 30.0
    scenario = dataclasses.replace(config.scenario, duration=30.0, disturbances=(),
                                   x0=[0.0, 0.0, 0.02, 0.0])
    run_config = dataclasses.replace(config, scenario=scenario)
    reading = plant.SimulatedPlant.battery_voltage
    for f in (0.6, 0.8, 0.93, 1.25, 2.0):
        monkeypatch.setattr(plant.SimulatedPlant, "battery_voltage",
                            lambda self, f=f: reading(self) / f)
        run = run_config.run("lqr", sensed=False)
        assert not run.fell, (f, m.gain_down, m.gain_up)


def test_the_seeds_slow_filter_grows_and_the_hobby_filters_hold(configs):
    """The tilt filters are not told the input; linearised, the seed's complementary filter
    (τ = 1 s; the cart-pole's accelerometer carries no DC tilt) closes a loop that grows
    e-fold every ~20 s — the 10 s scenario stays up, a long run falls. On the hobby robot,
    designed on the duty, the complementary filter and the angle/bias Kalman filter close
    stable loops with ≥ 30° of phase and the robot stays up (regression: designed on torque,
    both loops grew and the robot fell within 2 s)."""
    seed = configs[SEED]
    loop = sampled_loop(seed, "complementary")
    radius = 1.0 + loop.growth()
    assert not loop.stable() and 1.0 < radius < 1.001
    efold = loop.dt / math.log(radius)
    assert 10.0 < efold < 40.0
    for robot, estimator, duration, falls in ((SEED, "complementary", 10.0, False),
                                              (SEED, "complementary", 150.0, True),
                                              (HOBBY, "complementary", 20.0, False),
                                              (HOBBY, "tilt_kalman", 20.0, False)):
        config = configs[robot]
        if robot == HOBBY:
            m = margins(sampled_loop(config, estimator))
            assert m.stable and m.gain_down <= 0.6 and m.gain_up >= 1.6 and m.phase >= 30.0
            assert m.delay_periods >= 2.0
        scenario = dataclasses.replace(config.scenario, duration=duration, disturbances=(),
                                       x0=[0.0, 0.0, 0.02, 0.0])
        run = dataclasses.replace(config, scenario=scenario).run("lqr", estimator=estimator)
        assert run.fell is falls, (robot, estimator, duration)
    # the same filters' linearisation is right where the loop is stable: the EKF's
    assert sampled_loop(seed, "ekf").stable()


def test_the_dlpf_on_the_readings_is_the_parts_filter_on_the_continuous_measurement(configs):
    """The loop's readings through the IMU's DLPF (issue 26): the augmented plant's samples
    equal the plant's continuous measurement filtered by scipy's analogue Butterworth and
    sampled (lsim at 1/200 of a period), an independent route to the same readings."""
    from scipy import signal

    from upright.actuate.pwm import duty_model
    from upright.estimate.kalman import LinearFilterModel
    from upright.robust.loops import _dlpf, _held

    config = configs[HOBBY]
    suite = config.sensors(default=True)
    dt = 1.0 / config.scenario.rate
    d = config.drive
    plant = duty_model(config.robot, d.motor, d.battery.open_circuit, d.motors)
    true = LinearFilterModel.from_robot(config.robot, suite, dt)
    n = plant.A.shape[0]
    C_y, D_y = true.C[:, :n], true.D * 1.0
    (A_aug, B_aug), C_aug, D_aug = _dlpf(plant, C_y, D_y, tuple(suite.channels),
                                         suite.imu.bandwidth)
    Phi, late = _held((A_aug, B_aug), dt)
    _, Gamma, _ = late(0.0)
    rng = np.random.default_rng(3)
    u = rng.normal(0.0, 0.05, 60)  # a held duty each period
    x = np.zeros(A_aug.shape[0])
    x[2] = 0.01
    sampled = []
    for k in range(60):
        sampled.append(C_aug @ x + D_aug[:, 0] * u[k])
        x = Phi @ x + Gamma[:, 0] * u[k]
    sampled = np.asarray(sampled)
    # the independent route: the plant alone, finely, then each IMU channel through the filter
    fine = 200
    t = np.arange(60 * fine + 1) * dt / fine
    u_fine = np.repeat(u, fine)
    u_fine = np.append(u_fine, u[-1])
    x0 = np.zeros(n)
    x0[2] = 0.01
    plant_ss = signal.StateSpace(plant.A, plant.B, C_y, D_y)
    _, y, _ = signal.lsim(plant_ss, u_fine, t, X0=x0, interp=False)
    b, a = signal.butter(2, 2 * np.pi * suite.imu.bandwidth, analog=True)
    for row, name in enumerate(suite.channels):
        if name in ("accel_fwd", "accel_up", "gyro"):
            _, filtered, _ = signal.lsim((b, a), y[:, row], t)  # linear between samples
        else:
            filtered = y[:, row]
        assert np.allclose(sampled[:, row], filtered[::fine][:60], atol=2e-3 * np.abs(
            filtered).max(), rtol=0), name


def test_the_dlpf_takes_delay_margin_from_the_model_based_filters(configs):
    config = configs[HOBBY]
    for estimator in ("ekf", "steady_kalman"):
        without = margins(sampled_loop(config, estimator, dlpf=False))
        with_it = margins(sampled_loop(config, estimator))
        group = math.sqrt(2.0) / (2 * math.pi * config.sensors(default=True).imu.bandwidth)
        assert with_it.delay < without.delay - group  # at least the filter's own lag
        assert with_it.stable


def test_the_searchs_coarse_scan_finds_the_default_scans_margins(configs):
    """The design search's margins (a quarter of the scan, bisected to 1e-4: SCAN,
    SEARCH_TOL) are the default's to 1e-3 on the seed's and the hobby robot's loops, each
    estimator's, where the boundaries are no band narrower than the coarse step."""
    from upright.robust.require import SCAN, SEARCH_TOL

    for name, config in configs.items():
        for kind in (None, "kalman", "steady_kalman", "ekf"):
            loop = sampled_loop(config, kind)
            fine, coarse = margins(loop, disk=False), margins(loop, disk=False, scan=SCAN,
                                                               tol=SEARCH_TOL)
            assert fine.stable and coarse.stable, (name, kind)
            for key in ("gain_down", "gain_up", "phase", "delay"):
                a, b = getattr(fine, key), getattr(coarse, key)
                assert (a is None) == (b is None), (name, kind, key)
                if a is not None:
                    assert b == pytest.approx(a, rel=1e-3), (name, kind, key)
