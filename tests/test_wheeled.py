"""The two-wheeled robot against an independent Lagrangian derivation, finite differences, the
seed's cart-pole as its special case, and the simulator's physics oracles."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from upright import ParameterError, Robot, StateFeedback, lqr, simulate
from upright.plants import WheeledRobot
from upright.plants.robot import cartpole_accel
from upright.plants.wheeled import wheeled_accel


@cache
def lagrangian() -> tuple[object, object]:
    """ẍ, θ̈ from T and V written out with every body's velocity (no mass matrix typed in)."""
    t = sp.symbols("t")
    m, l, I, g, r, mw, Jw, Jm, N, n, b, c, tau = sp.symbols(
        "m l I g r m_w J_w J_m N n b c tau", positive=True)
    x, th = sp.Function("x")(t), sp.Function("theta")(t)
    xd, thd = x.diff(t), th.diff(t)
    body_v2 = (xd - l * sp.cos(th) * thd) ** 2 + (l * sp.sin(th) * thd) ** 2
    wheel_ccw = -xd / r                       # rolling towards +x turns the wheels clockwise
    rotor_ccw = thd + N * (wheel_ccw - thd)   # the motor on the body, geared to the wheel
    T = (sp.Rational(1, 2) * m * body_v2 + sp.Rational(1, 2) * I * thd**2
         + sp.Rational(1, 2) * mw * xd**2 + sp.Rational(1, 2) * Jw * wheel_ccw**2
         + n * sp.Rational(1, 2) * Jm * rotor_ccw**2)
    V = m * g * l * sp.cos(th)
    L = T - V
    rel = xd / r + thd  # the wheels relative to the body, clockwise: what τ does work on
    # virtual work of τ on that relative rotation, and of the dissipations
    Q = {x: tau / r - b * xd - c * rel / r, th: tau - c * rel}
    eqs = [sp.diff(L.diff(q.diff(t)), t) - L.diff(q) - Q[q] for q in (x, th)]
    a, al, v, w, X, TH = sp.symbols("a alpha v w X TH")
    eqs = [e.subs({x.diff(t, 2): a, th.diff(t, 2): al}).subs({xd: v, thd: w})
           .subs({x: X, th: TH}) for e in eqs]
    sol = sp.solve(eqs, [a, al], dict=True)[0]
    args = (m, l, I, g, r, mw, Jw, Jm, N, n, b, c, v, TH, w, tau)
    return sp.lambdify(args, sol[a]), sp.lambdify(args, sol[al])


@st.composite
def wheeled_robots(draw: st.DrawFn) -> WheeledRobot:
    m = draw(st.floats(0.2, 10.0))
    l = draw(st.floats(0.03, 0.8))
    r = draw(st.floats(0.02, 0.2))
    rate = (9.81 / l) ** 0.5
    return WheeledRobot(
        body_mass=m, com_height=l, wheel_radius=r, wheel_mass=draw(st.floats(0.02, 3.0)),
        body_inertia=draw(st.floats(0.05, 2.0)) * m * l**2,
        wheel_inertia=draw(st.floats(0.1, 1.0)) * 0.5 * r**2,
        rotor_inertia=draw(st.floats(0.0, 1e-5)), gear_ratio=draw(st.floats(1.0, 100.0)),
        motors=draw(st.integers(1, 4)),
        rolling_friction=draw(st.floats(0.0, 1.0)) * m * rate,
        gear_friction=draw(st.floats(0.0, 1.0)) * m * l**2 * rate)


@settings(max_examples=40, deadline=None)
@given(robot=wheeled_robots(), data=st.data())
def test_dynamics_match_the_lagrangian(robot: WheeledRobot, data: st.DataObject) -> None:
    xdd_f, thdd_f = lagrangian()
    state = np.array(data.draw(st.lists(st.floats(-2.0, 2.0), min_size=4, max_size=4)))
    tau = data.draw(st.floats(-3.0, 3.0))
    f = robot.dynamics(state, tau)
    args = (robot.body_mass, robot.com_height, robot.I, robot.gravity, robot.wheel_radius,
            robot.wheel_mass, robot.wheel_inertia, robot.rotor_inertia, robot.gear_ratio,
            robot.motors, robot.rolling_friction, robot.gear_friction, state[1], state[2],
            state[3], tau)
    assert f[1] == pytest.approx(float(xdd_f(*args)), rel=1e-8, abs=1e-8)
    assert f[3] == pytest.approx(float(thdd_f(*args)), rel=1e-8, abs=1e-8)


@settings(max_examples=30, deadline=None)
@given(robot=wheeled_robots(), data=st.data())
def test_jacobian_and_linearisation_match_finite_differences(robot: WheeledRobot,
                                                             data: st.DataObject) -> None:
    state = np.array(data.draw(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)))
    tau = data.draw(st.floats(-2.0, 2.0))
    A, B = robot.jacobian(state, tau)
    h = 1e-6
    J = np.array([(robot.dynamics(state + h * e, tau) - robot.dynamics(state - h * e, tau))
                  / (2 * h) for e in np.eye(4)]).T
    scale = max(1.0, np.abs(A).max())
    np.testing.assert_allclose(A, J, atol=1e-6 * scale, rtol=1e-6)
    dB = (robot.dynamics(state, tau + h) - robot.dynamics(state, tau - h)) / (2 * h)
    np.testing.assert_allclose(B[:, 0], dB, atol=1e-6 * max(1.0, np.abs(dB).max()))
    model = robot.linearize()
    A0, B0 = robot.jacobian(np.zeros(4), 0.0)
    np.testing.assert_array_equal(model.A, A0 + 0.0)
    np.testing.assert_array_equal(model.B, B0)


def test_the_seed_robot_is_the_special_case() -> None:
    """No wheel or rotor inertia, wheel mass = M, the reaction on the body cancelled
    (Q_θ = −τ added), F = τ/r: the seed's equations 1 and 2."""
    M, m, l, r = 0.5, 0.5, 0.15, 0.04
    seed = Robot(base_mass=M, body_mass=m, com_height=l, base_friction=0.2)
    wheeled = WheeledRobot(body_mass=m, com_height=l, wheel_radius=r, wheel_mass=M,
                           wheel_inertia=1e-300, rolling_friction=0.2)
    rng = np.random.default_rng(0)
    for _ in range(20):
        v, th, om, tau = rng.normal(size=4)
        ours = wheeled_accel(wheeled.kernel_params, v, th, om, tau, 0.0, -tau)
        theirs = cartpole_accel(seed.kernel_params, v, th, om, tau / r, 0.0, 0.0)
        np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-12)


def test_the_reaction_torque_changes_b(seed_robot: Robot) -> None:
    """What the seed's model leaves out: the reaction τ on the body adds M⁻¹(0, τ), i.e.
    (m l, M + m)/p per N·m, to the seed's B/r."""
    wheeled = WheeledRobot(body_mass=0.5, com_height=0.15, wheel_radius=0.04, wheel_mass=0.5,
                           wheel_inertia=1e-300)
    B = wheeled.linearize().B[:, 0]
    seed_B = seed_robot.linearize().B[:, 0] / 0.04  # per N·m of wheel torque, F = τ/r
    p = seed_robot.p
    np.testing.assert_allclose(B, seed_B + np.array([0, 0.5 * 0.15 / p, 0, 1.0 / p]),
                               rtol=1e-9)
    assert B[3] / seed_B[3] == pytest.approx(1 + 0.04 * 1.0 / (0.5 * 0.15), rel=1e-9)


def test_energy_rk4_and_solve_ivp_through_the_simulator() -> None:
    robot = WheeledRobot(body_mass=1.2, com_height=0.12, wheel_radius=0.04, wheel_mass=0.15,
                         rotor_inertia=2e-6, gear_ratio=47.0)
    free = StateFeedback(np.zeros(4))
    swing = simulate(robot, free, x0=[0, 0, 0.1, 0], duration=10.0, tilt_limit=None)
    E = robot.energy(swing.x)
    assert np.ptp(swing.x[:, 2]) > 6.0
    assert np.max(np.abs(E - E[0])) / abs(E[0]) < 1e-8
    x0 = np.array([0.0, 0.1, 0.3, -0.5])
    run = simulate(robot, free, x0=x0, duration=0.5, rate=100.0, substeps=20, tilt_limit=None)
    ref = solve_ivp(lambda _t, x: robot.dynamics(x, 0.0), (0, 0.5), x0, t_eval=run.tk,
                    rtol=1e-11, atol=1e-13, method="DOP853")
    np.testing.assert_allclose(run.x_hat, ref.y.T, atol=1e-8)
    errors = []
    reference = simulate(robot, free, x0=x0, duration=0.2, rate=50.0, substeps=2048,
                         tilt_limit=None).x[-1]
    for s in (4, 8, 16):
        final = simulate(robot, free, x0=x0, duration=0.2, rate=50.0, substeps=s,
                         tilt_limit=None).x[-1]
        errors.append(np.abs(final - reference).max())
    assert 14.0 < errors[0] / errors[1] < 18.0 and 14.0 < errors[1] / errors[2] < 18.0


def test_lqr_balances_it_on_torque() -> None:
    robot = WheeledRobot(body_mass=1.2, com_height=0.12, wheel_radius=0.04, wheel_mass=0.15,
                         rotor_inertia=2e-6, gear_ratio=47.0)
    design = lqr(robot.linearize(), [1, 1, 10, 1], 10.0)
    run = simulate(robot, StateFeedback.from_design(design), x0=[0, 0, 0.15, 0], duration=10.0)
    assert not run.fell and abs(run.x[-1, 2]) < 1e-3


@pytest.mark.parametrize(("field", "value"), [
    ("wheel_radius", 0.0), ("wheel_mass", -1.0), ("gear_ratio", 0.5), ("rotor_inertia", -1e-6),
    ("motors", 0), ("gear_friction", float("nan")),
])
def test_bad_parameters(field: str, value: object) -> None:
    args: dict[str, object] = {"body_mass": 1.0, "com_height": 0.1, "wheel_radius": 0.04,
                               "wheel_mass": 0.1}
    args[field] = value
    with pytest.raises(ParameterError, match=f"^{field} = "):
        WheeledRobot(**args)  # type: ignore[arg-type]


def test_the_ekf_and_the_compiled_stack_work_on_it() -> None:
    from upright import Push
    from upright.estimate.kalman import ExtendedKalmanFilter, RobotFilterModel, noise_covariances
    from upright.sense.sensors import MPU6050, SensorSuite, WheelEncoder
    from upright.sim.metrics import metrics

    robot = WheeledRobot(body_mass=1.2, com_height=0.12, wheel_radius=0.04, wheel_mass=0.15,
                         rotor_inertia=2e-6, gear_ratio=47.0)
    suite = SensorSuite(imu=MPU6050(height=0.08), encoder=WheelEncoder(48, 47.0, 0.04))
    Q, R = noise_covariances(suite, robot, 200.0, force_sigma=0.01)  # N·m on this robot
    ekf = ExtendedKalmanFilter(RobotFilterModel(robot, suite), Q, R, channels=suite.channels)
    design = lqr(robot.linearize(), [1, 1, 10, 1], 10.0)
    run = simulate(robot, StateFeedback.from_design(design), x0=[0, 0, 0.05, 0], duration=6.0,
                   sensors=suite, estimator=ekf, seed=3, disturbances=[Push(2.0, 0.2)])
    assert not run.fell
    assert np.degrees(metrics(run).estimation_rms[2]) < 0.3  # type: ignore[index]
