"""The two-wheeled robot that turns, against oracles: its equations derived again another way
(Lagrange with multipliers for the rolling constraints, in sympy), energy, the two-wheeler it
must reduce to, spinning in place and steady turns by hand, finite-difference Jacobians."""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import numpy as np
import pytest

from upright import DiffDriveRobot, ParameterError, WheeledRobot

from .conftest import rk4

PARTS = dict(body_mass=0.9, com_height=0.10, wheel_radius=0.04, wheel_mass=0.08,
             track_width=0.16, rotor_inertia=2e-7, gear_ratio=46.85)
ROBOT = DiffDriveRobot(**PARTS, rolling_friction=0.05, gear_friction=1e-3)
FREE = DiffDriveRobot(**PARTS)  # no friction
# a robot with every inertia its own, so that no default can hide a wrong term
ODD = DiffDriveRobot(body_mass=1.3, com_height=0.13, wheel_radius=0.05, wheel_mass=0.2,
                     track_width=0.21, body_inertia=4.1e-3, body_roll_inertia=6.3e-3,
                     body_yaw_inertia=2.2e-3, wheel_inertia=3.1e-4,
                     wheel_diameter_inertia=1.7e-4, rotor_inertia=3e-7, gear_ratio=30.0,
                     rolling_friction=0.11, gear_friction=2e-3)


@cache
def multiplier_model() -> Any:
    """The robot in the coordinates q = (X, Y, ψ, θ, φ_L, φ_R) (φ the wheels' spin angles),
    its three rolling constraints A(q) q̇ = 0 kept with Lagrange multipliers: returns a
    function (parameters, q, q̇, τ_L, τ_R) → q̈, solving M q̈ − Aᵀλ = Q − h, A q̈ = −Ȧ q̇."""
    import sympy as sp

    t = sp.symbols("t")
    X, Y, psi, th, pl, pr = (sp.Function(n)(t) for n in ("X", "Y", "psi", "th", "pl", "pr"))
    q = [X, Y, psi, th, pl, pr]
    qd = [c.diff(t) for c in q]
    (m, l, g, R, b, mw, Jw, Jd, Jm, N, Ixx, Iyy, Izz, fb, fc, tl, tr) = sp.symbols(
        "m l g R b mw Jw Jd Jm N Ixx Iyy Izz fb fc tl tr")
    e1 = sp.Matrix([sp.cos(psi), sp.sin(psi), 0])  # the heading, in the world
    e2 = sp.Matrix([-sp.sin(psi), sp.cos(psi), 0])  # the axle, to the left
    e3 = sp.Matrix([0, 0, 1])
    P = sp.Matrix([X, Y, R])
    body = P + l * (-sp.sin(th) * e1 + sp.cos(th) * e3)
    vb = body.diff(t)
    # the body's angular velocity ψ̇ e3 − θ̇ e2 in its own axes (forward, axle, up)
    wb = (psi.diff(t) * sp.sin(th), -th.diff(t), psi.diff(t) * sp.cos(th))
    T = (m * vb.dot(vb) + Ixx * wb[0] ** 2 + Iyy * wb[1] ** 2 + Izz * wb[2] ** 2) / 2
    for side, phi in ((1, pl), (-1, pr)):
        vc = (P + side * b * e2).diff(t)
        T += (mw / 2 * vc.dot(vc) + Jw / 2 * phi.diff(t) ** 2 + Jd / 2 * psi.diff(t) ** 2) / 2
        T += Jm * (N * (phi.diff(t) + th.diff(t)) - th.diff(t)) ** 2 / 2  # its rotor
    L = T - m * g * l * sp.cos(th)
    A = sp.Matrix([[-sp.sin(psi), sp.cos(psi), 0, 0, 0, 0],
                   [sp.cos(psi), sp.sin(psi), -b, 0, -R, 0],
                   [sp.cos(psi), sp.sin(psi), b, 0, 0, -R]])
    # generalised forces: the motors and gear friction on each wheel's turn relative to the
    # body (φ̇ + θ̇); rolling friction on each wheel's speed along the heading
    Q = sp.zeros(6, 1)
    for phi, tau, row in ((pl, tl, 1), (pr, tr, 2)):
        rel = phi.diff(t) + th.diff(t)
        torque = tau - fc / 2 * rel
        Q[q.index(phi)] += torque
        Q[3] += torque
        speed = sp.cos(psi) * qd[0] + sp.sin(psi) * qd[1] + (-b if row == 1 else b) * qd[2]
        for i in range(6):
            Q[i] += -fb / 2 * speed * sp.diff(speed, qd[i])
    qdd = [c.diff(t, 2) for c in q]
    EL = sp.Matrix([sp.diff(L.diff(qd[i]), t) - L.diff(q[i]) for i in range(6)])
    M = EL.jacobian(qdd)
    h = EL.subs([(a, 0) for a in qdd])  # EL is affine in q̈
    Adot_qd = A.diff(t) * sp.Matrix(qd)
    sq = sp.symbols("q0:6")
    sqd = sp.symbols("qd0:6")
    subs = [*zip(qd, sqd, strict=True), *zip(q, sq, strict=True)]  # the rates first
    args = (m, l, g, R, b, mw, Jw, Jd, Jm, N, Ixx, Iyy, Izz, fb, fc, tl, tr, sq, sqd)
    funcs = [sp.lambdify(args, expr.subs(subs), "numpy")
             for expr in (M, h, Q, A, Adot_qd)]

    def qdd_of(prm: tuple[float, ...], qv: Any, qdv: Any) -> Any:
        Mv, hv, Qv, Av, adv = (np.array(f(*prm, qv, qdv), dtype=float) for f in funcs)
        K = np.block([[Mv, -Av.T], [Av, np.zeros((3, 3))]])
        rhs = np.concatenate([(Qv - hv).ravel(), -adv.ravel()])
        return np.linalg.solve(K, rhs)[:6]

    return qdd_of


def _prm(robot: DiffDriveRobot, tl: float, tr: float) -> tuple[float, ...]:
    p = robot.parameters
    return (p["body_mass"], p["com_height"], p["gravity"], p["wheel_radius"],
            robot.half_track, p["wheel_mass"], p["wheel_inertia"], p["wheel_diameter_inertia"],
            p["rotor_inertia"], p["gear_ratio"], p["body_roll_inertia"], p["body_inertia"],
            p["body_yaw_inertia"], p["rolling_friction"], p["gear_friction"], tl, tr)


@pytest.mark.parametrize("robot", [ROBOT, ODD], ids=["hobby", "odd"])
def test_the_equations_are_those_of_lagrange_with_multipliers(robot: DiffDriveRobot) -> None:
    qdd_of = multiplier_model()
    rng = np.random.default_rng(11)
    r, b = robot.wheel_radius, robot.half_track
    for _ in range(12):
        v, th, om, psi, ps = rng.uniform([-1, -1.2, -3, -3, -4], [1, 1.2, 3, 3, 4])
        tl, tr = rng.uniform(-0.3, 0.3, 2)
        # a consistent (X, Y, ψ, θ, φ) velocity: on the heading, the wheels rolling
        qd = np.array([v * math.cos(psi), v * math.sin(psi), ps, om, (v - b * ps) / r,
                       (v + b * ps) / r])
        q = np.array([0.3, -0.2, psi, th, 1.0, 2.0])
        qdd = qdd_of(_prm(robot, tl, tr), q, qd)
        vdot = math.cos(psi) * qdd[0] + math.sin(psi) * qdd[1]  # the lateral speed is 0
        f = robot.dynamics([0.0, v, th, om, psi, ps], [tl, tr])
        np.testing.assert_allclose([f[1], f[3], f[5]], [vdot, qdd[3], qdd[2]], rtol=1e-9,
                                   atol=1e-9 * (1 + np.abs(f).max()))


def test_energy_is_conserved_while_it_tilts_and_turns() -> None:
    x0 = [0.0, 0.4, 0.3, -0.5, 0.0, 3.0]
    free = DiffDriveRobot(**{**ODD.parameters, "rolling_friction": 0.0, "gear_friction": 0.0})
    path = rk4(free, x0, [0.0, 0.0], 2e-4, 2500)
    E = np.array([free.energy(x) for x in path])
    assert abs(path[:, 2]).max() > 1.0  # it falls, far from upright
    assert np.ptp(path[:, 5]) > 0.5 * abs(x0[5])  # and the tilt changes its yaw rate
    assert np.ptp(E) < 1e-9 * abs(E).max()


def test_with_equal_torques_and_no_turn_it_is_the_two_wheeler() -> None:
    planar = WheeledRobot(**{k: v for k, v in ROBOT.parameters.items()
                             if k not in ("track_width", "body_roll_inertia", "body_yaw_inertia",
                                          "wheel_diameter_inertia")}, motors=2)
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (50, 4))
    tau = rng.uniform(-0.5, 0.5, 50)
    X6 = np.column_stack([X, rng.uniform(-3, 3, 50), np.zeros(50)])
    f = ROBOT.dynamics(X6, np.column_stack([tau / 2, tau / 2]))
    assert np.array_equal(f[:, :4], planar.dynamics(X, tau[:, None]))
    assert np.all(f[:, 4:] == 0.0)


def test_spinning_in_place_against_the_yaw_inertia_by_hand() -> None:
    p, b, r = ODD.parameters, ODD.half_track, ODD.wheel_radius
    # the body about its up axis, the wheels about a diameter and their mass at ±b, and
    # each wheel's spin and its rotor's (N times faster) as it rolls at ±bψ̇
    J = (p["body_yaw_inertia"] + p["wheel_diameter_inertia"] + p["wheel_mass"] * b * b
         + (p["wheel_inertia"] + 2 * p["rotor_inertia"] * p["gear_ratio"] ** 2) * b * b / r**2)
    free = DiffDriveRobot(**{**p, "rolling_friction": 0.0, "gear_friction": 0.0})
    f = free.dynamics([0, 0, 0, 0, 0, 0], [-0.1, 0.1])
    assert f[5] == pytest.approx(2 * 0.1 * b / r / J, rel=1e-12)  # torque 0.2 at ±b, force/r
    assert f[1] == 0.0 and f[3] == 0.0  # upright, it only turns
    path = rk4(free, [0, 0, 0, 0, 0, 0], [-0.1, 0.1], 1e-3, 1000)
    assert path[-1, 5] == pytest.approx(2 * 0.1 * b / r / J * 1.0, rel=1e-9)
    assert np.all(path[:, 2] == 0.0)


def test_a_steady_turn_needs_the_torques_of_each_wheels_friction() -> None:
    # upright, at v and ψ̇, each wheel turns at v_i / r relative to the body, v_i = v ∓ bψ̇,
    # and its motor gives what its gear friction takes, (f_c/2) v_i / r; the motors' reaction
    # on the body is then the friction's own, and nothing changes. (Rolling friction would
    # need a lean to hold the reaction: not a steady upright turn.)
    geared = DiffDriveRobot(**PARTS, gear_friction=1e-3)
    b, r = geared.half_track, geared.wheel_radius
    v, w = 0.6, 1.5
    torques = [1e-3 / 2 * vi / r for vi in (v - b * w, v + b * w)]
    f = geared.dynamics([3.0, v, 0.0, 0.0, 1.0, w], torques)
    np.testing.assert_allclose(f, [v, 0, 0, 0, w, 0], atol=1e-15)
    path = rk4(geared, [0.0, v, 0.0, 0.0, 0.0, w], torques, 1e-3, 2000)
    np.testing.assert_allclose(path[-1, [1, 2, 3, 5]], [v, 0, 0, w], atol=1e-12)
    pose = np.cumsum(geared.pose_rate(path[:-1]) * 1e-3, axis=0)
    radius = np.hypot(pose[:, 0], pose[:, 1] - v / w)
    assert np.ptp(radius) < 1e-3 and radius.mean() == pytest.approx(v / w, rel=1e-3)


def test_a_turn_past_the_lateral_limit_would_tip_it_over() -> None:
    p = ROBOT.parameters
    m, mw, r = p["body_mass"], p["wheel_mass"], p["wheel_radius"]
    h = (m * (r + p["com_height"]) + mw * r) / (m + mw)  # (0.126 + 0.0032) / 0.98 m
    limit = 9.81 * 0.08 / h
    assert ROBOT.lateral_limit() == pytest.approx(limit, rel=1e-12)
    assert h == pytest.approx(0.13184, abs=1e-5) and limit == pytest.approx(5.953, abs=1e-3)
    assert not ROBOT.tips_over(1.0, 0.99 * limit) and ROBOT.tips_over(1.0, 1.01 * limit)
    assert ROBOT.tips_over(-2.0, 0.51 * limit)


@pytest.mark.parametrize("robot", [ROBOT, ODD], ids=["hobby", "odd"])
def test_the_jacobians_are_the_finite_differences(robot: DiffDriveRobot) -> None:
    rng = np.random.default_rng(5)
    for _ in range(8):
        x = rng.uniform(-1, 1, 6) * [1, 1, 1.2, 3, 3, 4]
        u = rng.uniform(-0.3, 0.3, 2)
        A, B = robot.jacobian(x, u)
        h = 1e-6
        An = np.column_stack([(robot.dynamics(x + h * e, u) - robot.dynamics(x - h * e, u))
                              / (2 * h) for e in np.eye(6)])
        Bn = np.column_stack([(robot.dynamics(x, u + h * e) - robot.dynamics(x, u - h * e))
                              / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(A, An, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(B, Bn, rtol=1e-6, atol=1e-6)


def test_upright_yaw_decouples_and_in_a_turn_it_does_not() -> None:
    rest = ROBOT.linearize()
    assert np.all(rest.A[:4, 4:] == 0) and np.all(rest.A[4:, :4] == 0)
    np.testing.assert_array_equal(rest.A[:4, :4], ROBOT.planar.linearize().A)
    turning = ROBOT.linearize([0, 0.5, 0.05, 0, 0, 2.0], [0.01, 0.02])
    assert abs(turning.A[1, 5]) > 0 and abs(turning.A[3, 5]) > 0 and abs(turning.A[5, 2]) > 0


@pytest.mark.parametrize(("key", "value", "message"), [
    ("track_width", 0.0, "track_width = 0.0: expected a finite number > 0"),
    ("track_width", math.nan, "track_width = nan"),
    ("body_yaw_inertia", -1e-3, "body_yaw_inertia = -0.001: expected a finite number > 0"),
    ("wheel_diameter_inertia", math.inf, "wheel_diameter_inertia = inf"),
    ("com_height", -0.1, "com_height = -0.1"),
])
def test_bad_parameters_name_the_key(key: str, value: float, message: str) -> None:
    with pytest.raises(ParameterError, match=f"^{message}"):
        DiffDriveRobot(**{**PARTS, key: value})


# -- the turning robot in the simulator -------------------------------------------------------
class Zero:
    """No command."""

    def reset(self) -> None:
        pass

    def step(self, x_hat: Any, dt: float, bounds: Any) -> Any:
        return np.zeros((1, 2))


def test_the_simulator_integrates_it_as_the_model_says() -> None:
    from upright import simulate

    free = DiffDriveRobot(**{**ODD.parameters, "rolling_friction": 0.0, "gear_friction": 0.0})
    x0 = [0.0, 0.4, 0.3, -0.5, 0.0, 3.0]
    run = simulate(free, Zero(), x0=x0, duration=0.5, rate=100.0, substeps=20,
                   tilt_limit=None)
    # the same RK4 on the same grid, written on numpy arrays from the model's dynamics
    np.testing.assert_allclose(run.x, rk4(free, x0, [0.0, 0.0], 5e-4, 1000), rtol=0,
                               atol=1e-12)
    E = np.array([free.energy(x) for x in run.x])
    assert np.ptp(E) < 1e-8 * abs(E).max() and abs(run.x[:, 2]).max() > 0.8  # RK4 at 0.5 ms
    assert run.meta["states"] == list(free.state_names) and run.u.shape == (1001, 2)


def test_a_push_on_the_turning_robot_not_turning_is_a_push_on_the_two_wheeler() -> None:
    from upright import Push, WheeledRobot, simulate

    planar = WheeledRobot(**{k: v for k, v in ROBOT.parameters.items()
                             if k not in ("track_width", "body_roll_inertia", "body_yaw_inertia",
                                          "wheel_diameter_inertia")}, motors=2)

    class ZeroOne(Zero):
        def step(self, x_hat: Any, dt: float, bounds: Any) -> Any:
            return np.zeros((1, 1))

    push = (Push(time=0.1, impulse=0.3),)
    turning = simulate(ROBOT, Zero(), x0=[0, 0, 0.05, 0, 1.0, 0], duration=0.6,
                       disturbances=push, tilt_limit=None)
    flat = simulate(planar, ZeroOne(), x0=[0, 0, 0.05, 0], duration=0.6, disturbances=push,
                    tilt_limit=None, engine="python")
    np.testing.assert_array_equal(turning.x[:, :4], flat.x)
    assert np.all(turning.x[:, 4] == 1.0) and np.all(turning.x[:, 5] == 0.0)


def test_the_pose_goes_round_the_circle_of_a_steady_turn(tmp_path: Any) -> None:
    from upright import simulate

    geared = DiffDriveRobot(**PARTS, gear_friction=1e-3)
    b, r = geared.half_track, geared.wheel_radius
    v, w = 0.6, math.pi / 2  # once round in 4 s
    torques = np.array([[1e-3 / 2 * vi / r for vi in (v - b * w, v + b * w)]])

    class Hold(Zero):
        def step(self, x_hat: Any, dt: float, bounds: Any) -> Any:
            return torques

    for record in ("substeps", "ticks", "none"):
        run = simulate(geared, Hold(), x0=[0, v, 0, 0, 0, w], duration=4.0, rate=100.0,
                       substeps=10, record=record)
        R = v / w  # the centre at (0, R)
        np.testing.assert_allclose(np.hypot(run.pose[:, 0], run.pose[:, 1] - R), R,
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(run.pose[-1], [0.0, 0.0], atol=1e-7)  # back at the start
        assert run.pose.shape == (run.t.size, 2)
    quarter = simulate(geared, Hold(), x0=[0, v, 0, 0, 0, w], duration=1.0, rate=100.0,
                       substeps=10)
    np.testing.assert_allclose(quarter.pose[-1], [R, R], atol=1e-9)
    from upright.sim.results import SimResult

    back = SimResult.load(quarter.save(tmp_path / "turn.npz"))
    np.testing.assert_array_equal(back.pose, quarter.pose)
    fallen = simulate(geared, Zero(), x0=[0, v, 0.3, 0, 0, w], duration=3.0)  # no balance
    at = int(np.argmax(fallen.t >= fallen.fell_at))
    assert fallen.fell and np.all(fallen.pose[-1] == fallen.pose[at])  # frozen at the fall


# -- two motors on one battery ------------------------------------------------------------------
def _drive(friction: float = 0.0) -> Any:
    from upright.actuate.motors import Battery, DCMotor, MotorDrive

    motor = DCMotor(resistance=2.5, torque_constant=0.3, efficiency=0.8,
                    friction_torque=friction, rated_voltage=12.0)
    return MotorDrive(motor, Battery(voltage=12.6, internal_resistance=0.15,
                                     empty_voltage=9.9), wheel_radius=0.04, motors=2)


class Duty(Zero):
    def __init__(self, duties: Any) -> None:
        self.duties = np.array([duties], dtype=float)

    def step(self, x_hat: Any, dt: float, bounds: Any) -> Any:
        return self.duties


def test_the_two_motors_share_the_battery_as_the_circuit_says() -> None:
    from upright.actuate.motors import motor_torque, motor_torques

    q = _drive(friction=0.02).drive_params()
    n, R, K, eta, tc, _, _, Voc, Rb = q[:9]
    for dl, dr, wl, wr in [(0.3, -0.5, 2.0, -3.0), (0.9, 0.1, 10.0, 40.0), (-0.2, -0.7, 0, 5)]:
        # R i_j = d_j V − K ω_j for each wheel's motor, V = V_oc − R_b (n/2) Σ d_j i_j
        M = np.array([[R, 0, -dl], [0, R, -dr], [Rb * n / 2 * dl, Rb * n / 2 * dr, 1.0]])
        il, ir, _ = np.linalg.solve(M, [-K * wl, -K * wr, Voc])
        # against Coulomb friction: kinetic while it turns, static (up to tc) at rest
        want = [n / 2 * (eta * K * i - math.copysign(tc, w) if w
                         else math.copysign(max(abs(eta * K * i) - tc, 0.0), i))
                for i, w in ((il, wl), (ir, wr))]
        np.testing.assert_allclose(motor_torques(q, dl, dr, wl, wr), want, rtol=1e-12)
    # equal duties and speeds: each wheel has half of what the two-wheeler's law gives
    assert sum(motor_torques(q, 0.4, 0.4, 7.0, 7.0)) == pytest.approx(
        motor_torque(q, 0.4, 7.0), rel=1e-14)


def test_equal_duties_drive_it_as_the_two_wheeler_and_opposite_ones_spin_it() -> None:
    from upright import WheeledRobot, simulate

    planar = WheeledRobot(**{k: v for k, v in FREE.parameters.items()
                             if k not in ("track_width", "body_roll_inertia", "body_yaw_inertia",
                                          "wheel_diameter_inertia")}, motors=2)
    drive = _drive()
    turning = simulate(FREE, Duty([0.1, 0.1]), x0=[0, 0, 0.02, 0, 0, 0], duration=0.3,
                       actuator=drive, tilt_limit=None)
    flat = simulate(planar, Duty([0.1]), x0=[0, 0, 0.02, 0], duration=0.3, actuator=drive,
                    tilt_limit=None, engine="python")
    np.testing.assert_allclose(turning.x[:, :4], flat.x, rtol=1e-11, atol=1e-13)
    assert np.all(turning.x[:, 5] == 0.0) and abs(turning.x[-1, 1]) > 0.03  # it moved
    # ±d spins it in place until the back-EMF meets the voltage: no current, no torque, so
    # each wheel's speed relative to the body is d V_oc / K, i.e. ψ̇ = d V_oc r / (K b)
    d = 0.2
    spin = simulate(FREE, Duty([-d, d]), x0=[0, 0, 0, 0, 0, 0], duration=3.0, actuator=drive)
    q = drive.drive_params()
    assert spin.x[-1, 5] == pytest.approx(d * q[7] * FREE.wheel_radius / (q[2] * FREE.half_track),
                                          rel=1e-6)
    assert np.abs(spin.x[:, [1, 2]]).max() < 1e-12  # and only spins


# -- what its sensors read -----------------------------------------------------------------------
def test_the_imu_reads_what_its_point_feels_derived_again_in_sympy() -> None:
    import sympy as sp

    from upright.sense.turning import turning_readings

    t, g, h = sp.symbols("t g h")
    X, Y, psi, th = (sp.Function(n)(t) for n in ("X", "Y", "psi", "th"))
    e1 = sp.Matrix([sp.cos(psi), sp.sin(psi), 0])
    e3 = sp.Matrix([0, 0, 1])
    b1 = sp.cos(th) * e1 + sp.sin(th) * e3  # the body's forward axis (θ > 0 leans back)
    b3 = -sp.sin(th) * e1 + sp.cos(th) * e3  # and its up axis
    point = sp.Matrix([X, Y, 0]) + h * b3
    force = point.diff(t, 2) + g * e3  # the specific force: acceleration less gravity's
    # the body's angular velocity ψ̇ e3 − θ̇ e2, read about the axle (−e2) and up (b3)
    e2 = sp.Matrix([-sp.sin(psi), sp.cos(psi), 0])
    w = psi.diff(t) * e3 - th.diff(t) * e2
    readings = [force.dot(b1), force.dot(b3), w.dot(-e2), w.dot(b3)]
    rng = np.random.default_rng(4)
    for _ in range(6):
        v, vd, p, pd, pdd, a, ad, add = rng.uniform(-2, 2, 8)
        # rolling along the heading: Ẋ = v cos ψ, Ẏ = v sin ψ, and their derivatives
        values = {X.diff(t, 2): vd * math.cos(p) - v * math.sin(p) * pd,
                  Y.diff(t, 2): vd * math.sin(p) + v * math.cos(p) * pd,
                  X.diff(t): v * math.cos(p), Y.diff(t): v * math.sin(p),
                  psi.diff(t, 2): pdd, psi.diff(t): pd, th.diff(t, 2): add, th.diff(t): ad,
                  psi: p, th: a, g: 9.81, h: 0.12}
        want = [float(r.subs(values)) for r in readings]
        x = np.array([0.0, v, a, ad, p, pd])
        xdot = np.array([v, vd, ad, add, pd, pdd])
        np.testing.assert_allclose(turning_readings(x, xdot, 9.81, 0.12), want, rtol=1e-12,
                                   atol=1e-12)
