"""The acceptance test of the core: every number of the seed's worked example.

Two levels: to the precision the seed prints, and at full precision (1e-9) against an
independent computation written out here from the seed's formulas and scipy's CARE solver.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from upright import Robot, analyze, lqr

from .conftest import SEED_Q, SEED_R


def seed_matrices() -> tuple[np.ndarray, np.ndarray, float]:
    """A, B and p typed in from the seed's equations 4–6 (no upright code)."""
    M = m = 0.5
    l, g = 0.15, 9.81
    I = m * l**2 / 3
    p = I * (M + m) + M * m * l**2
    A = np.array([[0, 1, 0, 0], [0, 0, m**2 * g * l**2 / p, 0],
                  [0, 0, 0, 1], [0, 0, m * g * l * (M + m) / p, 0]], dtype=float)
    B = np.array([[0], [(I + m * l**2) / p], [0], [m * l / p]], dtype=float)
    return A, B, p


def test_printed_precision(seed_robot: Robot) -> None:
    model = seed_robot.linearize()
    assert seed_robot.I == pytest.approx(0.00375, abs=1e-15)
    assert round(seed_robot.p, 6) == 0.009375
    assert round(model.A[1, 2], 3) == 5.886
    assert round(model.A[3, 2], 2) == 78.48
    assert model.B[:, 0].round(3).tolist() == [0.0, 1.6, 0.0, 8.0]
    analysis = analyze(model)
    assert [complex(round(v.real, 2), round(v.imag, 2)) for v in analysis.eigenvalues] == [
        -8.86, 0, 0, 8.86]
    assert not analysis.stable
    assert analysis.controllability.rank == 4 and analysis.controllability.controllable
    design = lqr(model, SEED_Q, SEED_R)
    assert design.K.round(2).tolist() == [[-1.00, -2.00, 24.60, 3.07]]
    poles = [complex(round(v.real, 2), round(v.imag, 2)) for v in design.poles]
    assert poles == [-13.63, -6.07, complex(-0.84, -0.50), complex(-0.84, 0.50)]


def test_full_precision_against_scipy(seed_robot: Robot) -> None:
    A, B, p = seed_matrices()
    P = solve_continuous_are(A, B, SEED_Q, SEED_R)
    K = np.linalg.solve(SEED_R, B.T @ P)
    model = seed_robot.linearize()
    design = lqr(model, SEED_Q, SEED_R)
    assert seed_robot.p == pytest.approx(p, rel=1e-12)
    np.testing.assert_allclose(model.A, A, rtol=1e-12, atol=0)
    np.testing.assert_allclose(model.B, B, rtol=1e-12, atol=0)
    np.testing.assert_allclose(design.P, P, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(design.K, K, rtol=1e-9, atol=1e-9)
    poles = np.sort_complex(np.linalg.eigvals(A - B @ K))
    np.testing.assert_allclose(np.sort_complex(design.poles), poles, rtol=1e-9, atol=1e-9)
    omega = np.sqrt(A[3, 2])  # the seed: θ̈ = ω²θ, ω² = m g l (M + m) / p
    unstable = analyze(model).unstable_modes
    assert len(unstable) == 1
    assert unstable[0].eigenvalue.real == pytest.approx(omega, rel=1e-12)
    assert unstable[0].time_constant == pytest.approx(1 / omega, rel=1e-12)


def test_step_six_reading(seed_robot: Robot) -> None:
    """The seed reads −0.84 ± 0.50i as decaying in about 1/0.84 ≈ 1.2 s at 0.5 rad/s."""
    design = lqr(seed_robot.linearize(), SEED_Q, SEED_R)
    from upright.control.analysis import modes

    slow = [mode for mode in modes(design.poles) if mode.frequency > 0]
    assert len(slow) == 2
    for mode in slow:
        assert mode.kind == "stable"
        assert round(mode.time_constant, 1) == 1.2
        assert round(mode.frequency, 1) == 0.5
        zeta = -mode.eigenvalue.real / abs(mode.eigenvalue)
        assert mode.damping == pytest.approx(zeta)
        assert 0.8 < zeta < 0.9  # well damped, as the seed says
