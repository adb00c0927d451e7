"""PID, cascade and state feedback: the control laws step by step, and the seed's lessons."""

from __future__ import annotations

import math

import numpy as np
import pytest

from upright import (
    PID,
    CascadePID,
    ConstantForce,
    ParameterError,
    Push,
    Robot,
    Saturation,
    StateFeedback,
    dlqr,
    lqr,
    simulate,
)
from upright.interfaces import Bounds
from upright.sim.metrics import metrics

from .conftest import SEED_Q, SEED_R

FREE = Bounds.unbounded(1)


def x(theta: float, rate: float = 0.0, pos: float = 0.0, vel: float = 0.0) -> np.ndarray:
    return np.array([[pos, vel, theta, rate]])


def test_pid_terms_and_derivative_filter() -> None:
    dt, T_f = 0.01, 0.02
    pid = PID(2.0, 0.0, 0.5, derivative_filter=T_f)
    assert pid.step(x(0.1), dt, FREE)[0, 0] == pytest.approx(-0.2)  # no kick on the first
    alpha = T_f / (T_f + dt)
    rate = (1 - alpha) * (0.12 - 0.1) / dt
    u = pid.step(x(0.12), dt, FREE)[0, 0]
    assert u == pytest.approx(-2.0 * 0.12 - 0.5 * rate)
    rate = alpha * rate + (1 - alpha) * 0.0
    assert pid.step(x(0.12), dt, FREE)[0, 0] == pytest.approx(-0.24 - 0.5 * rate)
    measured = PID(2.0, 0.0, 0.5, derivative="measured")
    assert measured.step(x(0.1, rate=3.0), dt, FREE)[0, 0] == pytest.approx(-0.2 - 1.5)


def test_derivative_on_measurement_has_no_setpoint_kick() -> None:
    pid = PID(2.0, 0.0, 0.5, derivative_filter=0.0)
    pid.step(x(0.0), 0.01, FREE)
    pid.setpoint = 0.1
    assert pid.step(x(0.0), 0.01, FREE)[0, 0] == pytest.approx(0.2)  # P only, no D spike


def test_clamping_stops_the_integrator_exactly_as_the_seed_says() -> None:
    pid = PID(1.0, 10.0, 0.0, output_limits=(-1.0, 1.0))
    dt = 0.1
    pid.step(x(-0.5), dt, FREE)  # e = 0.5, unsaturated: integrates
    assert pid.integral == pytest.approx(0.5)
    pid.step(x(-0.8), dt, FREE)  # v = 0.8 + 0.5 = 1.3 > 1 and e > 0: clamped
    assert pid.integral == pytest.approx(0.5)
    assert pid.last_terms["u"] == 1.0
    pid.step(x(0.1), dt, FREE)  # e < 0 while still... v = -0.1 + 0.5 < 1: integrates
    assert pid.integral == pytest.approx(0.5 - 0.1)
    unclamped = PID(1.0, 10.0, 0.0, output_limits=(-1.0, 1.0), anti_windup="none")
    for theta in (-0.5, -0.8):
        unclamped.step(x(theta), dt, FREE)
    assert unclamped.integral == pytest.approx(0.5 + 0.8)
    # the actuator's bounds count like the PID's own limits
    limited = PID(1.0, 10.0, 0.0)
    limited.step(x(-2.0), dt, Bounds(lower=np.array([-1.0]), upper=np.array([1.0])))
    assert limited.integral == 0.0


def test_back_calculation_tracks_the_saturation() -> None:
    pid = PID(1.0, 10.0, 0.0, output_limits=(-1.0, 1.0), anti_windup="back-calculation",
              tracking_time=0.05)
    pid.step(x(-2.0), 0.01, FREE)  # v = 2, u = 1
    assert pid.integral == pytest.approx(0.01 * (10 * 2.0 + (1.0 - 2.0) / 0.05))
    default = PID(4.0, 2.0, 1.0, anti_windup="back-calculation")
    assert default.tracking_time == pytest.approx(math.sqrt((4.0 / 2.0) * (1.0 / 4.0)))


def test_retune_and_reset_are_bumpless() -> None:
    pid = PID(3.0, 5.0, 0.4)
    for theta in (0.05, 0.06, 0.07):
        pid.step(x(theta), 0.01, FREE)

    def output_now() -> float:  # the law at the last measurement, with the current state
        return float(np.squeeze(pid.kp * pid._error + pid.integral - pid.kd * pid._rate))

    before = output_now()
    pid.retune(kp=6.0, kd=0.8)
    assert output_now() == pytest.approx(before, rel=1e-12)
    assert (pid.kp, pid.kd) == (6.0, 0.8)
    pid.reset(output=2.5)
    assert pid.step(x(0.3, rate=1.0), 0.01, FREE)[0, 0] == pytest.approx(2.5)
    pid.reset()
    assert pid.integral == 0.0


def test_pid_works_on_a_batch() -> None:
    pid = PID(3.0, 5.0, 0.4, output_limits=(-1, 1))
    X = np.array([[0, 0, 0.1, 0], [0, 0, -0.5, 0], [0, 0, 0.0, 2.0]], dtype=float)
    u = pid.step(X, 0.01, FREE)
    assert u.shape == (3, 1)
    for i in range(3):
        single = PID(3.0, 5.0, 0.4, output_limits=(-1, 1))
        assert single.step(X[i:i + 1], 0.01, FREE)[0, 0] == u[i, 0]


def test_cascade_equals_state_feedback_while_unsaturated(seed_robot: Robot) -> None:
    K = lqr(seed_robot.linearize(), SEED_Q, SEED_R).K
    cascade = CascadePID.from_state_feedback(K, max_tilt=1.0)
    kw = {"x0": [0.1, 0, 0.1, 0], "duration": 3.0, "disturbances": [Push(1.0, 0.3)]}
    a = simulate(seed_robot, cascade, **kw)
    b = simulate(seed_robot, StateFeedback(K), **kw)
    np.testing.assert_allclose(a.u_cmd, b.u_cmd, atol=1e-12)


def test_cascade_holds_the_base_where_the_tilt_pid_lets_it_drift(seed_robot: Robot) -> None:
    K = lqr(seed_robot.linearize(), SEED_Q, SEED_R).K
    push = [Push(time=1.0, impulse=0.5)]
    cascade = simulate(seed_robot, CascadePID.from_state_feedback(K), x0=[0, 0, 0, 0],
                       duration=10.0, disturbances=push)
    tilt_only = simulate(seed_robot, PID(float(K[0, 2]), 0.0, float(K[0, 3]),
                                         derivative="measured"),
                         x0=[0, 0, 0, 0], duration=10.0, disturbances=push)
    assert not cascade.fell and not tilt_only.fell
    settled = cascade.t >= 8.0
    assert np.abs(cascade.x[settled, 0]).max() < 0.1
    assert np.abs(tilt_only.x[settled, 0]).min() > 0.1
    assert abs(tilt_only.x[-1, 1]) > 0.1  # still rolling away


def test_seed_pid_lessons(seed_robot: Robot) -> None:
    P_only = simulate(seed_robot, PID(30.0), x0=[0, 0, 0.1, 0], duration=5.0)
    late = np.abs(P_only.x[P_only.t > 3.0, 2])
    assert P_only.fell or late.max() > 0.05  # P alone: a sustained (growing) swing
    PD = simulate(seed_robot, PID(30.0, 0.0, 2.5), x0=[0, 0, 0.1, 0], duration=5.0)
    assert not PD.fell and np.abs(PD.x[PD.t > 3.0, 2]).max() < 1e-3


def test_windup_clamping_recovers_where_plain_integration_fails(seed_robot: Robot) -> None:
    push = [ConstantForce(start=0.5, end=0.7, force=4.0)]
    runs = {aw: metrics(simulate(seed_robot, PID(30.0, 200.0, 2.5, anti_windup=aw,
                                                 derivative="measured"),
                                 x0=[0, 0, 0, 0], duration=6.0, disturbances=push,
                                 actuator=Saturation(5.0)))
            for aw in ("clamping", "none")}
    assert not runs["clamping"].fell and runs["clamping"].settling_time is not None
    assert runs["clamping"].saturated_fraction > 0
    assert runs["none"].fell or runs["none"].overshoot >= 2 * runs["clamping"].overshoot


def test_state_feedback_from_a_discrete_design_refuses_another_rate(seed_robot: Robot) -> None:
    d = dlqr(seed_robot.linearize(), SEED_Q, SEED_R, 0.005)
    ctrl = StateFeedback.from_design(d)
    ok = simulate(seed_robot, ctrl, x0=[0, 0, 0.1, 0], duration=2.0, rate=200.0)
    assert not ok.fell
    with pytest.raises(ParameterError, match="^dt = 0.01"):
        simulate(seed_robot, ctrl, x0=[0, 0, 0.1, 0], duration=2.0, rate=100.0)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"kp": -1.0}, "^kp"), ({"ki": math.nan}, "^ki"), ({"derivative": "raw"}, "^derivative"),
    ({"anti_windup": "magic"}, "^anti_windup"), ({"output_limits": (1.0, -1.0)}, "^output_limits"),
    ({"derivative_filter": -0.1}, "^derivative_filter"), ({"state_index": -1}, "^state_index"),
])
def test_pid_bad_input(kwargs: dict, match: str) -> None:  # type: ignore[type-arg]
    args = {"kp": 1.0, **kwargs}
    with pytest.raises(ParameterError, match=match):
        PID(**args)
