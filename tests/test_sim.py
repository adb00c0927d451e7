"""The simulator against oracles: energy, RK4's order, solve_ivp, the LQR cost, and its timing."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from upright import (
    PID,
    ConstantForce,
    ConstantTorque,
    ParameterError,
    Push,
    Robot,
    Saturation,
    Scenario,
    SimResult,
    StateFeedback,
    lqr,
    simulate,
    simulate_batch,
)
from upright.interfaces import Bounds
from upright.sim.metrics import metrics

from .conftest import SEED_Q, SEED_R

ZERO = StateFeedback(np.zeros((1, 4)))


class Generic(StateFeedback):
    """The same law, but not the exact type, so the simulator takes its Python loop."""


@pytest.fixture
def design(seed_robot: Robot):  # type: ignore[no-untyped-def]
    return lqr(seed_robot.linearize(), SEED_Q, SEED_R)


def test_energy_is_conserved_swinging_through_every_angle(seed_robot: Robot) -> None:
    run = simulate(seed_robot, ZERO, x0=[0, 0, 0.1, 0], duration=10.0, tilt_limit=None)
    theta = run.x[:, 2]
    assert theta.max() - theta.min() > 2 * math.pi - 0.3  # it really swings right round
    E = seed_robot.energy(run.x)
    assert np.max(np.abs(E - E[0])) / abs(E[0]) < 1e-8


def test_rk4_error_falls_as_h_to_the_fourth(seed_robot: Robot) -> None:
    def final(substeps: int) -> np.ndarray:
        return simulate(seed_robot, ZERO, x0=[0, 0, 0.5, 0], duration=0.2, rate=50.0,
                        substeps=substeps, tilt_limit=None).x[-1]

    reference = final(2048)
    errors = [np.abs(final(s) - reference).max() for s in (4, 8, 16, 32)]
    ratios = [errors[i] / errors[i + 1] for i in range(3)]
    for ratio in ratios:  # halving h divides the error by 2⁴
        assert 15.0 < ratio < 17.0, ratios


def test_open_loop_run_matches_solve_ivp(seed_robot: Robot) -> None:
    x0 = np.array([0.0, 0.1, 0.3, -0.5])
    run = simulate(seed_robot, ZERO, x0=x0, duration=1.0, rate=100.0, substeps=20,
                   tilt_limit=None)
    ref = solve_ivp(lambda _t, x: seed_robot.dynamics(x, 0.0), (0, 1.0), x0, t_eval=run.tk,
                    rtol=1e-10, atol=1e-12, method="DOP853")
    np.testing.assert_allclose(run.x_hat, ref.y.T, atol=1e-8, rtol=0)


def test_closed_loop_with_hold_matches_solve_ivp_interval_by_interval(
        seed_robot: Robot, design) -> None:  # type: ignore[no-untyped-def]
    run = simulate(seed_robot, Generic(design.K), x0=[0, 0, 0.2, 0], duration=1.0,
                   rate=100.0, substeps=20)
    x = np.array([0, 0, 0.2, 0.0])
    for k in range(run.tk.size):
        np.testing.assert_allclose(run.x_hat[k], x, atol=1e-8)
        u = float(run.u_held[k, 0])
        x = solve_ivp(lambda _t, s, u=u: seed_robot.dynamics(s, u), (0, 0.01), x,
                      rtol=1e-11, atol=1e-13, method="DOP853").y[:, -1]


def test_lqr_sampled_data_cost_is_x0_p_x0(seed_robot: Robot, design) -> None:  # type: ignore[no-untyped-def]
    x0 = np.array([0.0, 0.0, 0.01, 0.0])
    run = simulate(seed_robot, StateFeedback.from_design(design), x0=x0, duration=30.0,
                   rate=1000.0, substeps=2)
    cost = metrics(run, design.Q, design.R).cost
    assert cost == pytest.approx(design.cost(x0), rel=0.01)
    assert cost >= design.cost(x0) * 0.999  # a sampled controller cannot beat the optimum


def test_command_is_held_across_substeps_and_delay_shifts_it(seed_robot: Robot) -> None:
    pid = PID(30.0, 5.0, 2.5)
    S = 7
    run = simulate(seed_robot, pid, x0=[0, 0, 0.1, 0], duration=1.0, rate=100.0, substeps=S)
    for k in range(run.tk.size):
        block = run.u[k * S:(k + 1) * S, 0]
        assert np.all(block == run.u_held[k, 0])
    late = simulate(seed_robot, PID(30.0, 5.0, 2.5), x0=[0, 0, 0.1, 0], duration=1.0,
                    rate=100.0, substeps=S, delay_ticks=1)
    assert late.u_held[0, 0] == 0.0
    np.testing.assert_array_equal(late.u_held[1:, 0], late.u_cmd[:-1, 0])
    # fused state feedback: the same shift
    sf = StateFeedback(np.array([[-1.0, -2.0, 24.6, 3.07]]))
    fused = simulate(seed_robot, sf, x0=[0, 0, 0.1, 0], duration=1.0, delay_ticks=2)
    assert np.all(fused.u_held[:2] == 0.0)
    np.testing.assert_array_equal(fused.u_held[2:], fused.u_cmd[:-2])


def test_fused_and_python_loops_agree(seed_robot: Robot, design) -> None:  # type: ignore[no-untyped-def]
    kwargs = {"x0": [0.05, 0, 0.15, 0], "duration": 3.0, "actuator": Saturation(3.0),
              "disturbances": [Push(time=1.0, impulse=0.3), ConstantForce(2.0, 2.5, 1.0),
                               ConstantTorque(0.01)], "delay_ticks": 1}
    fused = simulate(seed_robot, StateFeedback(design.K), **kwargs)
    python = simulate(seed_robot, Generic(design.K), **kwargs)
    for name in ("x", "u", "x_hat", "u_cmd", "u_held"):  # the same sums: the same bits
        np.testing.assert_array_equal(getattr(fused, name), getattr(python, name), name)


def test_same_seed_same_arrays_bit_for_bit(seed_robot: Robot) -> None:
    runs = [simulate(seed_robot, PID(30.0, 20.0, 2.5), x0=[0, 0, 0.1, 0], duration=2.0,
                     seed=7, disturbances=[Push(time=0.5, impulse=0.2)]) for _ in range(2)]
    for name in ("t", "x", "u", "x_hat", "u_cmd"):
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name))


def test_seed_lqr_recovers_and_settles(seed_robot: Robot, design) -> None:  # type: ignore[no-untyped-def]
    ctrl = StateFeedback.from_design(design)
    tilt = metrics(simulate(seed_robot, ctrl, x0=[0, 0, 0.2, 0], duration=10.0))
    assert not tilt.fell and tilt.settling_time is not None and tilt.settling_time < 5.0
    push = simulate(seed_robot, ctrl, x0=[0, 0, 0, 0], duration=10.0,
                    disturbances=[Push(time=1.0, impulse=0.5)])
    pushed = metrics(push)
    assert not pushed.fell and pushed.settling_time is not None and pushed.settling_time < 5.0
    limited = simulate(seed_robot, ctrl, x0=[0, 0, 0.1, 0], duration=10.0,
                       actuator=Saturation(5.0))
    assert not limited.fell and abs(limited.x[-1, 2]) < 1e-3
    assert np.abs(limited.u).max() <= 5.0


def test_the_push_changes_the_velocities_by_the_inverse_mass_matrix(seed_robot: Robot) -> None:
    J, h = 0.5, 0.1
    run = simulate(seed_robot, ZERO, x0=[0, 0, 0.3, 0], duration=0.01, rate=100.0,
                   substeps=1, disturbances=[Push(time=0.0, impulse=J, height=h)])
    M, m, l, I = 0.5, 0.5, 0.15, seed_robot.I
    c = math.cos(0.3)
    mass = np.array([[M + m, -m * l * c], [-m * l * c, I + m * l**2]])
    dv = np.linalg.solve(mass, [J, -J * h * c])
    np.testing.assert_allclose(run.x[0, [1, 3]], dv, rtol=1e-12)
    # momentum: the system's horizontal momentum grows by exactly J
    p = (M + m) * run.x[0, 1] - m * l * c * run.x[0, 3]
    assert p == pytest.approx(J, rel=1e-12)


def test_constant_force_and_torque_are_the_generalised_forces(seed_robot: Robot) -> None:
    P, h, tau = 0.8, 0.1, 0.02
    run = simulate(seed_robot, ZERO, x0=[0, 0, 0.05, 0], duration=0.5, rate=100.0,
                   substeps=20, tilt_limit=None,
                   disturbances=[ConstantForce(0.0, 1.0, P, height=h), ConstantTorque(tau)])
    ref = solve_ivp(lambda _t, x: seed_robot.dynamics(x, 0.0, w=(P, tau - P * h * np.cos(x[2]))),
                    (0, 0.5), [0, 0, 0.05, 0], t_eval=run.tk, rtol=1e-11, atol=1e-13,
                    method="DOP853")
    np.testing.assert_allclose(run.x_hat, ref.y.T, atol=1e-8)


def test_falling_ends_the_run(seed_robot: Robot, design) -> None:  # type: ignore[no-untyped-def]
    run = simulate(seed_robot, StateFeedback(design.K), x0=[0, 0, 0.6, 0], duration=5.0,
                   actuator=Saturation(5.0))
    assert run.fell and run.status == "fell"
    assert run.fell_at is not None and run.fell_at == pytest.approx(run.t[-1])
    assert abs(run.x[-1, 2]) >= math.pi / 2 > abs(run.x[-2, 2])
    assert "floor" in run.reason and f"{run.fell_at:.6g}" in run.reason
    assert run.tk.size == math.ceil(run.fell_at * 200.0 - 1e-9)


def test_a_non_finite_command_is_never_applied(seed_robot: Robot) -> None:
    class Broken:
        def reset(self) -> None:
            self.calls = 0

        def step(self, x_hat: np.ndarray, dt: float, bounds: Bounds) -> np.ndarray:
            self.calls += 1
            return np.full((x_hat.shape[0], 1), np.nan if self.calls > 10 else 0.1)

    run = simulate(seed_robot, Broken(), x0=[0, 0, 0.01, 0], duration=1.0)
    assert run.status == "diverged" and "non-finite force at t = 0.05 s" in run.reason
    assert np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.u))
    assert run.tk.size == 10 and run.t[-1] == pytest.approx(0.05)
    assert np.all(run.u_held == 0.1)


def test_a_state_that_blows_up_stops_the_run(seed_robot: Robot) -> None:
    class Huge:
        def reset(self) -> None: ...

        def step(self, x_hat: np.ndarray, dt: float, bounds: Bounds) -> np.ndarray:
            return np.full((x_hat.shape[0], 1), 1e306)

    run = simulate(seed_robot, Huge(), x0=[0, 0, 0.0, 0], duration=1.0, tilt_limit=None)
    assert run.status == "diverged" and "non-finite" in run.reason
    assert np.all(np.isfinite(run.x))
    assert run.t.size < 2001


def test_batch_is_the_same_code_as_single_runs(seed_robot: Robot, design) -> None:  # type: ignore[no-untyped-def]
    X0 = np.array([[0, 0, 0.1, 0], [0.2, 0, -0.05, 0.3], [0, 0, 0.7, 0]], dtype=float)
    for ctrl in (StateFeedback(design.K), Generic(design.K)):
        batch = simulate_batch(seed_robot, ctrl, x0=X0, duration=2.0, actuator=Saturation(5.0),
                               disturbances=[Push(time=0.5, impulse=np.array([0.1, 0.2, 0.0]))],
                               record="substeps")
        assert batch.x.shape == (3, 4001, 4) and batch.is_batch
        for i in range(3):
            one = simulate(seed_robot, ctrl, x0=X0[i], duration=2.0, actuator=Saturation(5.0),
                           disturbances=[Push(time=0.5, impulse=[0.1, 0.2, 0.0][i])])
            n = one.t.size
            np.testing.assert_allclose(batch.x[i, :n], one.x, rtol=1e-13, atol=1e-14)
            assert bool(batch.fell[i]) == one.fell
        assert list(batch.fell) == [False, False, True]
        assert np.all(batch.x[2, -1] == batch.x[2, int(batch.fell_at[2] / 0.0005)])


def test_batch_of_parameters(design) -> None:  # type: ignore[no-untyped-def]
    robots = [Robot(base_mass=0.5, body_mass=m, com_height=0.15) for m in (0.3, 0.5, 0.8)]
    batch = simulate_batch(robots, StateFeedback(design.K), x0=np.tile([0, 0, 0.1, 0], (3, 1)),
                           duration=1.0, record="ticks")
    for i, robot in enumerate(robots):
        one = simulate(robot, StateFeedback(design.K), x0=[0, 0, 0.1, 0], duration=1.0)
        np.testing.assert_allclose(batch.x[i, :-1], one.x_hat, rtol=1e-13, atol=1e-14)
    assert batch.x.shape == (3, 201, 4)


def test_save_load_and_csv(tmp_path: Path, seed_robot: Robot, design) -> None:  # type: ignore[no-untyped-def]
    run = Scenario(x0=[0, 0, 0.1, 0], duration=1.0, disturbances=(Push(0.5, 0.2),)).simulate(
        seed_robot, StateFeedback(design.K), actuator=Saturation(5.0))
    back = SimResult.load(run.save(tmp_path / "run.npz"))
    for name in ("t", "x", "u", "tk", "x_hat", "u_cmd", "u_held"):
        assert np.array_equal(getattr(back, name), getattr(run, name))
    assert (back.fell, back.fell_at, back.status, back.meta) == (
        run.fell, run.fell_at, run.status, run.meta)
    table = np.loadtxt(run.to_csv(tmp_path / "run.csv"), delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 3], run.x[:, 2], rtol=1e-9)
    header = (tmp_path / "run.csv").read_text().splitlines()[0]
    assert header == "t,x,x_dot,theta,theta_dot,u"


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"duration": 0.0}, r"^duration = 0\.0"),
    ({"duration": -1.0}, "^duration"),
    ({"rate": 0.0}, "^rate"),
    ({"substeps": 0}, "^substeps = 0"),
    ({"substeps": 2.5}, "^substeps = 2.5: expected an integer"),
    ({"duration": 1.0012}, "whole number of control periods"),
    ({"x0": [0, 0, 0.1]}, r"^x0 = .*shape \(4,\)"),
    ({"x0": [0, 0, math.nan, 0]}, "^x0 = .*finite"),
    ({"disturbances": [Push(time=5.0, impulse=0.1)]}, r"^Push\.time = 5\.0.*before the end"),
    ({"delay_ticks": -1}, "^delay_ticks"),
])
def test_bad_input_is_a_clear_error(seed_robot: Robot, kwargs: dict, match: str) -> None:  # type: ignore[type-arg]
    args = {"x0": [0, 0, 0.1, 0], "duration": 2.0, **kwargs}
    with pytest.raises(ParameterError, match=match):
        simulate(seed_robot, ZERO, **args)


def test_record_ticks_and_none_keep_the_same_run(seed_robot: Robot, design) -> None:  # type: ignore[no-untyped-def]
    """The record only chooses what is kept: the states at the control instants, the
    estimates and the commands are those of the full record, bit for bit."""
    for ctrl in (StateFeedback(design.K), Generic(design.K)):
        kwargs = dict(x0=[0, 0, 0.1, 0], duration=1.0, actuator=Saturation(5.0),
                      disturbances=[Push(time=0.5, impulse=0.2)])
        full = simulate(seed_robot, ctrl, **kwargs)  # type: ignore[arg-type]
        ticks = simulate(seed_robot, ctrl, record="ticks", **kwargs)  # type: ignore[arg-type]
        none = simulate(seed_robot, ctrl, record="none", **kwargs)  # type: ignore[arg-type]
        assert ticks.t.size == 201 and np.array_equal(ticks.t, full.t[::10])
        # at t = 0.5 s the substep record holds the velocities just after the push, the tick
        # record the state the controller sampled just before it
        kept = np.arange(201) != 100
        assert np.array_equal(ticks.x[kept], full.x[::10][kept])
        assert np.array_equal(ticks.x[100], full.x_hat[100])
        assert np.array_equal(ticks.x[100, [0, 2]], full.x[1000, [0, 2]])
        assert np.array_equal(ticks.x_hat, full.x_hat) and np.array_equal(ticks.u_cmd, full.u_cmd)
        assert none.x.shape == (1, 4) and np.array_equal(none.x[0], full.x[-1])


def test_a_record_beyond_the_memory_limit_is_refused_before_it_is_allocated(
        seed_robot: Robot, design) -> None:  # type: ignore[no-untyped-def]
    from upright.errors import ParameterError
    from upright.sim.simulate import record_bytes

    ctrl = StateFeedback(design.K)
    # 1000 s at 2 kHz with 10 substeps: 2e7 states, 0.8 GB
    assert record_bytes("substeps", 1, 2_000_000, 10) > 8e8
    with pytest.raises(ParameterError, match=r"^substeps = .*record='substeps'.*memory_limit"):
        simulate(seed_robot, ctrl, x0=[0, 0, 0.1, 0], duration=1000.0, rate=2000.0,
                 memory_limit=1e8)
    with pytest.raises(ParameterError, match=r"^x0 = \"100000 robots × 2000 ticks"):
        simulate_batch(seed_robot, ctrl, x0=np.zeros((100_000, 4)), duration=10.0,
                       memory_limit=1e9)
    with pytest.raises(ParameterError, match="memory_limit"):
        simulate(seed_robot, ctrl, x0=[0, 0, 0.1, 0], duration=1.0, memory_limit=-1)
    # the default (a quarter of the memory) lets 100,000 robots x 10 s through with no record
    assert record_bytes("none", 100_000, 2000, 10) < 2**30


def test_the_record_estimate_bounds_what_a_run_allocates(seed_robot: Robot, design) -> None:  # type: ignore[no-untyped-def]
    import tracemalloc

    from upright.sim.simulate import record_bytes

    ctrl = Generic(design.K)
    simulate(seed_robot, ctrl, x0=[0, 0, 0.1, 0], duration=0.1)  # compile outside the trace
    for record in ("substeps", "ticks"):
        tracemalloc.start()
        simulate(seed_robot, ctrl, x0=[0, 0, 0.1, 0], duration=20.0, record=record)  # type: ignore[arg-type]
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        estimate = record_bytes(record, 1, 4000, 10)  # type: ignore[arg-type]
        assert 0.5 * estimate < peak < 2.5 * estimate + 2e6


def test_record_ticks_with_sensors_keeps_the_true_states(seed_robot: Robot, design) -> None:  # type: ignore[no-untyped-def]
    from upright import (
        MPU6050,
        ExtendedKalmanFilter,
        RobotFilterModel,
        SensorSuite,
        WheelEncoder,
        noise_covariances,
    )

    suite = SensorSuite(imu=MPU6050(height=0.1), encoder=WheelEncoder(1000, 1.0, 0.04))
    Qn, Rn = noise_covariances(suite, seed_robot, rate=200.0)

    def run(record: str):  # type: ignore[no-untyped-def]
        ekf = ExtendedKalmanFilter(RobotFilterModel(seed_robot, suite), Qn, Rn,
                                   channels=suite.channels)
        return simulate(seed_robot, StateFeedback(design.K), x0=[0, 0, 0.05, 0], duration=1.0,
                        sensors=suite, estimator=ekf, seed=3, record=record)  # type: ignore[arg-type]

    full, ticks = run("substeps"), run("ticks")
    assert np.array_equal(ticks.x, full.x[::10]) and np.array_equal(ticks.x_hat, full.x_hat)
    assert np.array_equal(ticks.y, full.y)


@pytest.mark.parametrize("kind", ["ekf", "kalman", "complementary"])
def test_record_none_through_sensors_and_an_estimator_is_the_ticks_runs_end(kind: str) -> None:
    """Regression: with sensors and an estimator on the compiled engine, record="none" wrote
    every tick's x̂ and commands into arrays sized for none (a heap error or a segfault; CI runs
    this file with numba's bounds checks). Now it ends where record="ticks" ends."""
    from upright.config import parse_config

    config = parse_config({"sensors": {"imu": {}, "encoder": {}},
                           "estimator": {"kind": kind}, "scenario": {"duration": 3.0}})
    runs = {}
    for record in ("substeps", "ticks", "none"):  # every mode, under the bounds checks in CI
        scenario = config.scenario
        assert scenario is not None
        suite = config.sensors()
        runs[record] = scenario.simulate(
            config.robot, config.controller("lqr"), actuator=config.actuator, sensors=suite,
            estimator=config.estimator(kind, suite, scenario.rate), seed=3, record=record,
            engine="compiled")
    assert runs["none"].x_hat.shape[0] == 0 and runs["none"].x.shape[0] == 1
    np.testing.assert_array_equal(runs["none"].x[-1], runs["ticks"].x[-1])
    np.testing.assert_array_equal(runs["substeps"].x[-1], runs["ticks"].x[-1])


def test_a_diverged_run_did_not_stay_up() -> None:
    """Regression: a run whose state stopped being finite reported "fell": false."""
    from upright import StateFeedback, metrics, simulate
    from upright.presets import SEED

    run = simulate(SEED, StateFeedback([[0.0, 0.0, -1e300, 0.0]]), x0=[0, 0, 0.05, 0],
                   duration=1.0)
    assert run.status == "diverged", run.status
    m = metrics(run)
    assert m.fell and m.verdict == "fell"
