"""Reading eigenvalues and controllability."""

from __future__ import annotations

import math

import numpy as np
import pytest

from upright import LinearModel, ParameterError, Robot, analyze, controllability_matrix, discretize
from upright.control.analysis import modes, sort_eigenvalues


def test_mode_reading_of_known_eigenvalues() -> None:
    found = modes([-2.0, 3.0, 0.0, complex(-1.0, 2.0), complex(0.0, 5.0)])
    stable, unstable, integrator, oscillatory, undamped = found
    assert (stable.kind, stable.time_constant, stable.damping) == ("stable", 0.5, 1.0)
    assert (unstable.kind, unstable.time_constant, unstable.damping) == ("unstable", 1 / 3, -1.0)
    assert integrator.kind == "marginal" and math.isinf(integrator.time_constant)
    assert integrator.damping is None
    assert oscillatory.frequency == 2.0
    assert oscillatory.natural_frequency == pytest.approx(math.sqrt(5))
    assert oscillatory.damping == pytest.approx(1 / math.sqrt(5))
    assert undamped.kind == "marginal" and undamped.damping == 0.0
    assert "grows" in unstable.describe() and "decays" in stable.describe()


def test_sorting_is_by_real_then_imaginary_part() -> None:
    values = sort_eigenvalues([1 + 1j, -1 + 2j, -1 - 2j, 0, -3])
    assert values.tolist() == [-3, -1 - 2j, -1 + 2j, 0, 1 + 1j]


def test_controllability_matrix_is_b_ab_a2b_a3b(seed_robot: Robot) -> None:
    model = seed_robot.linearize()
    A, B = model.A, model.B
    expected = np.hstack([B, A @ B, A @ A @ B, A @ A @ A @ B])
    np.testing.assert_allclose(controllability_matrix(A, B), expected, rtol=1e-14)
    reach = analyze(model).controllability
    assert reach.condition_number == pytest.approx(np.linalg.cond(expected), rel=1e-9)


def test_a_b_that_cannot_reach_a_state_is_reported_with_its_rank() -> None:
    # the third state is decoupled from the input
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 2.0]])
    B = np.array([[0.0], [1.0], [0.0]])
    analysis = analyze(LinearModel(A=A, B=B))
    assert analysis.controllability.rank == 2
    assert not analysis.controllability.controllable
    assert math.isinf(analysis.controllability.condition_number)
    assert "unstable" in analysis.why()


def test_stable_system_reading() -> None:
    analysis = analyze(LinearModel(A=[[-1.0, 0.0], [0.0, -4.0]], B=[[1.0], [1.0]]))
    assert analysis.stable
    assert "1 s" in analysis.why()


def test_friction_makes_the_drift_mode_decay(seed_robot: Robot) -> None:
    rough = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15, base_friction=0.5)
    kinds = sorted(mode.kind for mode in analyze(rough.linearize()).modes)
    # one integrator (position) stays; the velocity mode now decays
    assert kinds.count("marginal") == 1 and kinds.count("unstable") == 1
    assert len(analyze(seed_robot.linearize()).unstable_modes) == 1


def test_analyze_refuses_a_discrete_model(seed_robot: Robot) -> None:
    with pytest.raises(ParameterError, match=r"^model\.dt = 0\.01"):
        analyze(discretize(seed_robot.linearize(), 0.01))


def test_observability_is_python_controls_and_names_what_a_tilt_sensor_cannot_see() -> None:
    """The observability matrix is python-control's ``obsv``; its rank agrees with the PBH
    test (rank [A − λI; C] = n at every eigenvalue λ); a tilt sensor alone cannot see the
    base (x, ẋ: the linearised tilt does not depend on them), the base's position with the
    tilt makes the state observable, and the base's speed with the tilt does not (x itself
    is then never seen)."""
    import control as ct

    from upright import Robot
    from upright.control.analysis import observability, observability_matrix
    from upright.errors import ParameterError

    model = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15).linearize()
    for C in ([[0, 0, 1, 0]], [[1, 0, 0, 0], [0, 0, 1, 0]], [[0, 1, 0, 0], [0, 0, 1, 0]],
              [[0, 0, 0, 1]]):
        Cm = np.asarray(C, dtype=float)
        got = observability(model, Cm)
        np.testing.assert_allclose(got.matrix, ct.obsv(model.A, Cm), rtol=1e-12, atol=1e-12)
        n = model.A.shape[0]
        pbh = all(np.linalg.matrix_rank(np.vstack([model.A - lam * np.eye(n), Cm])) == n
                  for lam in np.linalg.eigvals(model.A))
        assert got.observable == pbh
        assert got.unobservable.shape == (n, n - got.rank)
        np.testing.assert_allclose(got.matrix @ got.unobservable, 0.0, atol=1e-9)
    tilt = observability(model, [[0, 0, 1, 0]])
    assert tilt.rank == 2 and not tilt.observable
    hidden = np.abs(tilt.unobservable)  # the two directions: x and ẋ
    np.testing.assert_allclose(hidden[[0, 1]].sum(axis=0), 1.0, atol=1e-12)
    assert observability(model, [[1, 0, 0, 0], [0, 0, 1, 0]]).observable
    assert not observability(model, [[0, 1, 0, 0], [0, 0, 1, 0]]).observable
    with pytest.raises(ParameterError, match="C"):
        observability_matrix(model.A, [[1, 0, 0]])
