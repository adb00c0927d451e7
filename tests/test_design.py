"""LQR, DLQR, pole placement and Bryson's rule against independent oracles: python-control,
the Riccati residual, the Lyapunov cost of the closed loop, and rollouts of the cost."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm, solve_continuous_lyapunov, solve_discrete_lyapunov

from upright import (
    DesignError,
    LinearModel,
    ParameterError,
    Robot,
    bryson,
    discretize,
    dlqr,
    gain_sweep,
    lqr,
    place,
    pole_sensitivity,
)

from .conftest import SEED_Q, SEED_R, robots

weights = st.tuples(
    st.lists(st.floats(0.01, 100.0), min_size=4, max_size=4),
    st.floats(0.01, 10.0),
)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(1.0, np.abs(b).max()))


@settings(max_examples=40, deadline=None)
@given(robot=robots(), w=weights)
def test_lqr_matches_python_control(robot: Robot, w: tuple[list[float], float]) -> None:
    q, r = w
    model = robot.linearize()
    design = lqr(model, q, r)
    K, S, E = control.lqr(model.A, model.B, np.diag(q), r)
    assert _rel(design.K, np.asarray(K)) < 1e-6
    assert _rel(design.P, np.asarray(S)) < 1e-6
    np.testing.assert_allclose(np.sort_complex(design.poles), np.sort_complex(E),
                               rtol=1e-5, atol=1e-6)
    assert np.all(design.poles.real < 0)


@settings(max_examples=40, deadline=None)
@given(robot=robots(), w=weights)
def test_lqr_cost_is_the_lyapunov_cost_and_the_riccati_residual_vanishes(
        robot: Robot, w: tuple[list[float], float]) -> None:
    q, r = w
    model = robot.linearize()
    d = lqr(model, q, r)
    A, B, Q, R, P, K = model.A, model.B, d.Q, d.R, d.P, d.K
    residual = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q
    assert np.abs(residual).max() <= 1e-7 * max(1.0, np.abs(P @ A).max())
    # cost of u = −Kx: X solves (A − BK)ᵀX + X(A − BK) + Q + KᵀRK = 0; optimal ⇒ X = P
    Acl = A - B @ K
    X = solve_continuous_lyapunov(Acl.T, -(Q + K.T @ R @ K))
    assert _rel(X, P) < 1e-6
    # any other gain costs more (optimality), from every direction
    worse = K * 1.05
    Y = solve_continuous_lyapunov((A - B @ worse).T, -(Q + worse.T @ R @ worse))
    if np.all(np.linalg.eigvals(A - B @ worse).real < 0):
        assert np.all(np.linalg.eigvalsh(Y - P) >= -1e-6 * np.abs(P).max())


def test_lqr_cost_from_a_rollout(seed_robot: Robot) -> None:
    """Integrate ẋ = (A − BK)x and J̇ = xᵀQx + uᵀRu: J(∞) equals x₀ᵀPx₀."""
    model = seed_robot.linearize()
    d = lqr(model, SEED_Q, SEED_R)
    Acl = model.A - model.B @ d.K
    x0 = np.array([0.05, -0.1, 0.1, 0.2])

    def rhs(_t: float, z: np.ndarray) -> np.ndarray:
        x = z[:4]
        u = -d.K @ x
        return np.concatenate([Acl @ x, [x @ d.Q @ x + u @ d.R @ u]])

    sol = solve_ivp(rhs, (0.0, 40.0), np.concatenate([x0, [0.0]]), rtol=1e-11, atol=1e-13)
    assert sol.y[-1, -1] == pytest.approx(d.cost(x0), rel=1e-7)
    assert d.cost(x0) == pytest.approx(float(x0 @ d.P @ x0))


@settings(max_examples=25, deadline=None)
@given(robot=robots(), w=weights, rate=st.sampled_from([100.0, 200.0, 500.0, 1000.0]))
def test_dlqr_matches_python_control(robot: Robot, w: tuple[list[float], float],
                                     rate: float) -> None:
    q, r = w
    model = robot.linearize()
    dt = 1.0 / rate
    if np.max(np.linalg.eigvals(model.A).real) * dt > 0.5:
        assume(False)  # the loop is too slow for this robot: not a design anyone would run
    design = dlqr(model, q, r, dt)
    sys_d = control.sample_system(control.ss(model.A, model.B, np.eye(4), 0), dt, method="zoh")
    np.testing.assert_allclose(design.model.A, sys_d.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(design.model.B, sys_d.B, rtol=1e-9, atol=1e-12)
    K, S, _ = control.dlqr(sys_d.A, sys_d.B, np.diag(q), r)
    assert _rel(design.K, np.asarray(K)) < 1e-6
    assert _rel(design.P, np.asarray(S)) < 1e-6
    assert np.all(np.abs(design.poles) < 1)
    assert design.dt == dt


def test_dlqr_cost_is_the_sum_over_samples(seed_robot: Robot) -> None:
    d = dlqr(seed_robot.linearize(), SEED_Q, SEED_R, 0.005)
    Ad, Bd = d.model.A, d.model.B
    x = x0 = np.array([0.0, 0.0, 0.1, 0.0])
    total = 0.0
    for _ in range(20000):
        u = -d.K @ x
        total += float(x @ d.Q @ x + u @ d.R @ u)
        x = Ad @ x + Bd @ u
    assert total == pytest.approx(d.cost(x0), rel=1e-9)
    X = solve_discrete_lyapunov((Ad - Bd @ d.K).T, d.Q + d.K.T @ d.R @ d.K)
    np.testing.assert_allclose(X, d.P, rtol=1e-8)
    # fast sampling approaches the continuous design
    fast = dlqr(seed_robot.linearize(), SEED_Q, SEED_R, 1e-4)
    cont = lqr(seed_robot.linearize(), SEED_Q, SEED_R)
    np.testing.assert_allclose(fast.K, cont.K, rtol=2e-3)
    np.testing.assert_allclose(np.sort_complex(fast.continuous_poles),
                               np.sort_complex(cont.poles), rtol=5e-3)


def test_discretize_is_the_exact_zoh(seed_robot: Robot) -> None:
    model = seed_robot.linearize()
    dt = 0.01
    d = discretize(model, dt)
    np.testing.assert_allclose(d.A, expm(model.A * dt), rtol=1e-12)
    # B_d = ∫₀^dt e^{As} ds B by quadrature
    s = np.linspace(0, dt, 2001)
    integrand = np.array([expm(model.A * si) @ model.B for si in s])[:, :, 0]
    Bd = np.trapezoid(integrand, s, axis=0)
    np.testing.assert_allclose(d.B[:, 0], Bd, rtol=1e-6)


@pytest.mark.parametrize("poles", [
    [-1.0, -2.0, -3.0, -4.0],
    [-2.0, -3.0, complex(-1.0, 1.5), complex(-1.0, -1.5)],
    [complex(-4, 2), complex(-4, -2), complex(-1, 0.5), complex(-1, -0.5)],
])
def test_place_achieves_the_requested_poles(seed_robot: Robot, poles: list[complex]) -> None:
    model = seed_robot.linearize()
    design = place(model, poles)
    achieved = np.sort_complex(np.linalg.eigvals(model.A - model.B @ design.K))
    np.testing.assert_allclose(achieved, np.sort_complex(np.array(poles)), rtol=1e-8, atol=1e-8)
    K_ctrl = control.place(model.A, model.B, poles)
    np.testing.assert_allclose(design.K, K_ctrl, rtol=1e-7)


def test_placing_the_lqr_poles_gives_the_lqr_gain(seed_robot: Robot) -> None:
    """Single input: the gain is unique for given poles, so it must be the LQR's."""
    model = seed_robot.linearize()
    optimal = lqr(model, SEED_Q, SEED_R)
    placed = place(model, optimal.poles)
    np.testing.assert_allclose(placed.K, optimal.K, rtol=1e-7)


def test_place_refuses_what_it_cannot_do(seed_robot: Robot) -> None:
    model = seed_robot.linearize()
    with pytest.raises(ParameterError, match="4 poles"):
        place(model, [-1.0, -2.0, -3.0])
    with pytest.raises(ParameterError, match="conjugate"):
        place(model, [-1.0, -2.0, complex(-1, 1), complex(-1, 2)])
    with pytest.raises(ParameterError, match="repeated"):
        place(model, [-2.0, -2.0, -3.0, -4.0])
    with pytest.raises(ParameterError, match="finite"):
        place(model, [-1.0, -2.0, -3.0, math.nan])
    blind = LinearModel(A=model.A, B=np.array([[1.0], [0.0], [0.0], [0.0]]))
    with pytest.raises(DesignError, match="rank 1 of 4"):
        place(blind, [-1.0, -2.0, -3.0, -4.0])


def test_pole_sensitivity_matches_finite_differences(seed_robot: Robot) -> None:
    model = seed_robot.linearize()
    d = lqr(model, SEED_Q, SEED_R)
    s = pole_sensitivity(model, d.K)
    h = 1e-6
    for i in range(4):
        up, down = d.K.copy(), d.K.copy()
        up[0, i] += h
        down[0, i] -= h
        p_up = gain_sweep(model, up, i, [1.0])[0]
        p_down = gain_sweep(model, down, i, [1.0])[0]
        np.testing.assert_allclose((p_up - p_down) / (2 * h), s.dpoles[:, 0, i],
                                   rtol=1e-4, atol=1e-5)
    # the seed's point: every gain moves more than one pole
    moved = np.abs(s.dpoles[:, 0, :]) > 1e-3
    assert np.all(moved.sum(axis=0) >= 2)


def test_gain_sweep_moves_all_poles(seed_robot: Robot) -> None:
    model = seed_robot.linearize()
    d = lqr(model, SEED_Q, SEED_R)
    sweep = gain_sweep(model, d.K, 2, [0.5, 1.0, 2.0])
    assert sweep.shape == (3, 4)
    np.testing.assert_allclose(sweep[1], d.poles, rtol=1e-9)
    assert np.all(np.abs(sweep[2] - sweep[1]) > 1e-3)
    with pytest.raises(ParameterError, match="^index = 4"):
        gain_sweep(model, d.K, 4, [1.0])


def test_bryson_rule() -> None:
    w = bryson([0.5, math.inf, 0.1, 2.0], 5.0)
    np.testing.assert_allclose(w.Q, np.diag([4.0, 0.0, 100.0, 0.25]))
    np.testing.assert_allclose(w.R, [[0.04]])
    with pytest.raises(ParameterError, match="^max_state"):
        bryson([0.5, 0.0, 0.1, 2.0], 5.0)
    with pytest.raises(ParameterError, match="^max_input"):
        bryson([0.5, 1.0, 0.1, 2.0], -1.0)


@pytest.mark.parametrize(("Q", "R", "match"), [
    ([[1, 2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], 1.0, "^Q = .*symmetric"),
    ([1, 1, -10, 1], 1.0, "^Q = .*semidefinite"),
    ([1, 1, 10], 1.0, r"^Q = .*got shape \(3,\)"),
    (np.eye(3), 1.0, r"^Q = .*got shape \(3, 3\)"),
    ([1, 1, math.inf, 1], 1.0, "^Q = .*finite"),
    ([1, 1, 10, 1], 0.0, "^R = 0.0: expected a positive definite"),
    ([1, 1, 10, 1], -1.0, "^R = -1.0"),
    ([1, 1, 10, 1], [[0.0]], "^R = "),
    ([1, 1, 10, 1], [[1.0, 0.0], [0.0, 1.0]], r"^R = .*got shape \(2, 2\)"),
    ([1, 1, 10, 1], math.nan, "^R = nan"),
])
def test_lqr_refuses_bad_weights(seed_robot: Robot, Q: object, R: object, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        lqr(seed_robot.linearize(), Q, R)  # type: ignore[arg-type]


def test_lqr_accepts_r_as_scalar_vector_or_matrix(seed_robot: Robot) -> None:
    model = seed_robot.linearize()
    Ks = [lqr(model, SEED_Q, R).K for R in (1.0, [1.0], [[1.0]], np.eye(1))]
    for K in Ks[1:]:
        np.testing.assert_array_equal(K, Ks[0])
    np.testing.assert_array_equal(lqr(model, np.diag(SEED_Q), 1.0).K, Ks[0])


def test_lqr_on_uncontrollable_models() -> None:
    # uncontrollable but stabilisable: the unreachable mode decays by itself
    A = np.array([[-1.0, 0.0], [0.0, 2.0]])
    B = np.array([[0.0], [1.0]])
    d = lqr(LinearModel(A=A, B=B), [1.0, 1.0], 1.0)
    assert np.all(d.poles.real < 0)
    assert np.isclose(d.poles, -1.0).any()
    # not stabilisable: the unreachable mode grows; reported with the rank
    A = np.array([[1.0, 0.0], [0.0, 2.0]])
    with pytest.raises(DesignError, match=r"not stabilisable.*λ = 1.*rank 1 of 2"):
        lqr(LinearModel(A=A, B=B), [1.0, 1.0], 1.0)


def test_lqr_refuses_an_undetectable_weight(seed_robot: Robot) -> None:
    # Q that does not look at the position: its integrator mode is invisible to the cost
    with pytest.raises(DesignError, match="not detectable"):
        lqr(seed_robot.linearize(), [0.0, 1.0, 10.0, 1.0], 1.0)


def test_lqr_and_dlqr_refuse_a_discrete_model(seed_robot: Robot) -> None:
    sampled = discretize(seed_robot.linearize(), 0.01)
    with pytest.raises(ParameterError, match=r"^model\.dt = 0\.01.*lqr"):
        lqr(sampled, SEED_Q, SEED_R)
    with pytest.raises(ParameterError, match=r"^model\.dt"):
        dlqr(sampled, SEED_Q, SEED_R, 0.01)
    with pytest.raises(ParameterError, match=r"^dt = 0"):
        dlqr(seed_robot.linearize(), SEED_Q, SEED_R, 0.0)


def test_single_input_placement_equals_scipys_and_falls_back_on_open_loop_poles() -> None:
    """The determinant-lemma gain is the unique single-input gain: scipy's place_poles gives
    the same one on random controllable systems; a wanted pole at an eigenvalue of A (the
    seed's double 0) cannot use it and goes to scipy, still placing every pole."""
    import scipy.signal

    from upright.control.design import _single_input_gain

    rng = np.random.default_rng(7)
    for _ in range(20):
        A = rng.normal(size=(4, 4))
        B = rng.normal(size=(4, 1))
        model = LinearModel(A=A, B=B)
        poles = np.array([-1.0, -2.5, -0.7 + 1.3j, -0.7 - 1.3j])
        ours = place(model, poles).K
        theirs = scipy.signal.place_poles(A, B, poles).gain_matrix
        assert np.allclose(ours, theirs, rtol=1e-7, atol=1e-9)
    seed = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15).linearize()
    wanted = np.array([0.0, -2.0, -3.0, -4.0])
    assert _single_input_gain(seed.A, seed.B, wanted.astype(np.complex128)) is None
    achieved = np.sort(np.linalg.eigvals(seed.A - seed.B @ place(seed, wanted).K).real)
    assert np.allclose(achieved, np.sort(wanted), atol=1e-6)


@pytest.mark.parametrize("weight", [1e9, 1e13])
def test_weights_many_decades_apart_are_detectable_and_design(weight: float) -> None:
    """Q = diag(1, 1, w, 1) weighs every mode; the detectability check scaled Q's rows by
    the largest weight's tolerance and refused w >= 1e13 as "no weight to the mode λ = 0".
    The design is scipy's CARE solution and its closed loop is stable."""
    from scipy.linalg import solve_continuous_are

    from upright import Robot, lqr

    model = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15).linearize()
    Q = np.diag([1.0, 1.0, weight, 1.0])
    design = lqr(model, Q, 1.0)
    P = solve_continuous_are(model.A, model.B, Q, np.eye(1))
    assert design.K == pytest.approx(model.B.T @ P, rel=1e-6)
    assert np.max(np.linalg.eigvals(model.A - model.B @ design.K).real) < 0
    with pytest.raises(DesignError, match="not detectable"):
        lqr(model, np.diag([0.0, 1.0, weight, 1.0]), 1.0)  # the cart's position unweighted
