"""The reference input r_k: the tick gives it to every controller (state feedback, PID, cascade,
through the PWM mapper and the safety layer), on every engine and in the runtime, and the
controllers regulate to it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.linalg import expm

from upright import (
    PID,
    CascadePID,
    ParameterError,
    Push,
    Saturation,
    StateFeedback,
    simulate,
    simulate_batch,
)
from upright.sim.results import SimResult

from .test_engines import ARRAYS, CONTROLLERS, HOBBY, ROBOT, SUITE, K, ekf


def step_to(position: float, at: float) -> Any:
    """A step of the base-position reference at t = ``at``."""
    return lambda t: [position if t >= at else 0.0, 0.0, 0.0, 0.0]


def test_state_feedback_regulates_the_nonlinear_robot_to_the_reference_state() -> None:
    """u = −K(x − r): the base is a free integrator (A r = 0 for r = (x_r, 0, 0, 0)), so the
    closed loop comes to rest at r; before the step nothing moves at all; and the robot is
    non-minimum phase: to go forward the base first backs up, to lean the body forward."""
    run = simulate(ROBOT, StateFeedback(K), x0=[0, 0, 0, 0], duration=20.0,
                   reference=step_to(0.5, 2.0))
    before = run.t < 2.0
    assert np.all(run.x[before] == 0.0)
    np.testing.assert_allclose(run.x[-1], [0.5, 0, 0, 0], atol=1e-6)  # slowest pole −0.84
    # the undershoot of the sampled-data linear loop x⁺ = A_d x + B_d u, u = −K(x − r)
    # (ZOH at 200 Hz, by the matrix exponential): the nonlinear robot backs up as far
    model = ROBOT.linearize()
    n = model.A.shape[0]
    M = expm(np.block([[model.A, model.B], [np.zeros((1, n + 1))]]) / 200.0)
    Ad, Bd = M[:n, :n], M[:n, n:]
    x, r, lowest = np.zeros(4), np.array([0.5, 0, 0, 0]), 0.0
    for _ in range(4000):
        x = Ad @ x - Bd @ (K @ (x - r))
        lowest = min(lowest, x[0])
    assert lowest < -2e-3
    assert run.tk[np.argmin(run.x_hat[:, 0])] > 2.0
    np.testing.assert_allclose(run.x_hat[:, 0].min(), lowest, rtol=0.02)
    assert run.r.shape == (run.tk.size, 4)
    np.testing.assert_array_equal(run.r[:, 0], np.where(run.tk >= 2.0, 0.5, 0.0))


def test_the_cascade_from_an_lqr_gain_tracks_as_the_lqr_does() -> None:
    """CascadePID.from_state_feedback(K) with r = (x_r, 0, 0, 0) is u = −K(x − r) while the
    lean limit is not reached: the same commands to rounding."""
    reference = step_to(0.1, 0.5)
    lqr_run = simulate(ROBOT, StateFeedback(K), x0=[0, 0, 0.05, 0], duration=6.0,
                       reference=reference)
    cascade = simulate(ROBOT, CascadePID.from_state_feedback(K, max_tilt=1.0),
                       x0=[0, 0, 0.05, 0], duration=6.0, reference=reference)
    np.testing.assert_allclose(cascade.u_cmd, lqr_run.u_cmd, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(cascade.x[-1, 0], 0.1, atol=1e-3)


def test_a_pid_reference_is_its_setpoint_bit_for_bit() -> None:
    """The PID's r_k[state_index] is its setpoint: r = (0, 0, 0.01, 0) on a PID with no
    setpoint is the PID with setpoint 0.01, and a cascade's r_k[2] leans the inner loop."""
    kwargs: dict[str, Any] = dict(x0=[0, 0, 0.1, 0], duration=2.0, actuator=Saturation(4.0))
    own = simulate(ROBOT, PID(30.0, 5.0, 2.5, setpoint=0.01), **kwargs)
    given = simulate(ROBOT, PID(30.0, 5.0, 2.5), reference=[0, 0, 0.01, 0], **kwargs)
    np.testing.assert_array_equal(own.u_cmd, given.u_cmd)
    np.testing.assert_array_equal(own.x, given.x)
    outer = dict(state_index=0, rate_index=1)
    leaned = simulate(ROBOT, CascadePID(PID(30.0, 5.0, 2.5), PID(0.1, 0.0, 0.2, **outer)),
                      reference=[0, 0, 0.01, 0], **kwargs)
    plain = simulate(ROBOT, CascadePID(PID(30.0, 5.0, 2.5, setpoint=0.01),
                                       PID(0.1, 0.0, 0.2, **outer)), **kwargs)
    np.testing.assert_array_equal(leaned.u_cmd, plain.u_cmd)


@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
@pytest.mark.parametrize("sensed", [False, True])
def test_compiled_with_a_reference_equals_the_python_reference_tick(controller: str,
                                                                   sensed: bool) -> None:
    runs = {}
    for engine in ("compiled", "python"):
        kwargs: dict[str, Any] = dict(x0=[0.05, 0, 0.1, 0], duration=3.0, seed=5,
                                      actuator=Saturation(4.0), engine=engine,
                                      disturbances=[Push(time=1.0, impulse=0.3)],
                                      reference=lambda t: [0.2 * (t > 0.5), 0.0,
                                                           0.01 * np.sin(t), 0.0])
        if sensed:
            kwargs.update(sensors=SUITE, estimator=ekf())
        runs[engine] = simulate(ROBOT, CONTROLLERS[controller](), **kwargs)
    assert runs["compiled"].meta["engine"] == "compiled"
    for name in (*ARRAYS, "r"):
        np.testing.assert_array_equal(getattr(runs["compiled"], name),
                                      getattr(runs["python"], name), name)
    without = simulate(ROBOT, CONTROLLERS[controller](), x0=[0.05, 0, 0.1, 0], duration=3.0,
                       seed=5, actuator=Saturation(4.0),
                       disturbances=[Push(time=1.0, impulse=0.3)])
    assert not np.array_equal(without.u_cmd, runs["python"].u_cmd)  # the reference acted


@pytest.mark.parametrize("controller", ["lqr", "pid", "cascade"])
def test_through_mapper_safety_and_motors_and_in_the_runtime_the_reference_is_the_same(
        controller: str, tmp_path: Path) -> None:
    """The hobby robot (PWM mapper, safety, DC motors, EKF): compiled = Python = the runtime
    on a virtual clock, with a reference that moves the base 0.2 m forward."""
    from upright.app.runtime_setup import simulated_runtime
    from upright.config import parse_config

    config = parse_config({**HOBBY, "safety": {}, "disturbance": []})
    reference = step_to(0.2, 1.0)
    runs = {engine: config.run(controller, engine=engine, reference=reference)  # type: ignore[arg-type]
            for engine in ("compiled", "python")}
    assert runs["compiled"].meta["engine"] == "compiled"
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(runs["compiled"], name),
                                      getattr(runs["python"], name), name)
    runtime = simulated_runtime(config, controller, virtual=True, reference=reference)
    live = runtime.run(config.scenario.duration)
    np.testing.assert_array_equal(live.u_cmd, runs["python"].u_cmd)
    np.testing.assert_array_equal(live.x_hat, runs["python"].x_hat)
    if controller == "lqr":  # the position loop closes on the reference
        assert abs(runs["python"].x[-1, 0] - 0.2) < 0.05


def test_a_batch_has_one_reference_for_every_robot() -> None:
    x0 = np.array([[0, 0, 0.05, 0], [0.1, 0, -0.05, 0]])
    batch = simulate_batch(ROBOT, StateFeedback(K), x0=x0, duration=4.0,
                           reference=[0.3, 0, 0, 0])
    for i in range(2):
        one = simulate(ROBOT, StateFeedback(K), x0=x0[i], duration=4.0, record="ticks",
                       reference=[0.3, 0, 0, 0])
        np.testing.assert_array_equal(batch.robot(i).u_cmd, one.u_cmd)
    np.testing.assert_array_equal(batch.r, np.tile([0.3, 0, 0, 0], (800, 1)))


def test_the_reference_is_saved_with_the_run(tmp_path: Path) -> None:
    run = simulate(ROBOT, StateFeedback(K), x0=[0, 0, 0, 0], duration=1.0,
                   reference=step_to(0.1, 0.5))
    back = SimResult.load(run.save(tmp_path / "run.npz"))
    np.testing.assert_array_equal(back.r, run.r)
    plain = simulate(ROBOT, StateFeedback(K), x0=[0, 0, 0.1, 0], duration=1.0)
    assert plain.r.shape == (0, 4)
    assert SimResult.load(plain.save(tmp_path / "plain.npz")).r.shape == (0, 4)


class ThreeArguments:
    """A user's controller written before references: runs without one, refused with one."""

    def reset(self) -> None:
        pass

    def step(self, x_hat: Any, dt: float, bounds: Any) -> Any:
        return -x_hat @ K.T


@pytest.mark.parametrize(("reference", "message"), [
    ([0, 0, 0], r"^reference = \[0, 0, 0\]: expected 4 numbers"),
    ([0, 0, float("nan"), 0], "^reference = .*: expected finite numbers"),
    (np.zeros((10, 4)), r"^reference = 'an array of shape \(10, 4\)': .*the run has 200 ticks"),
    (lambda t: [0, 0, 0], r"^reference\(0\) = \[0, 0, 0\]: expected 4 finite"),
    (lambda t: [0, 0, 0, np.inf if t > 0.5 else 0],
     r"^reference\(0.505\) = \[0, 0, 0, inf\]: expected 4 finite"),
    (lambda t: "forward", r"^reference\(0\) = 'forward': expected 4 numbers"),
    ("forward", "^reference = 'forward': expected 4 numbers"),
])
def test_a_bad_reference_is_a_clear_error(reference: Any, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        simulate(ROBOT, StateFeedback(K), x0=[0, 0, 0, 0], duration=1.0, reference=reference)


def test_a_controller_that_cannot_take_a_reference_is_told_so_before_the_run() -> None:
    mine = simulate(ROBOT, ThreeArguments(), x0=[0, 0, 0.1, 0], duration=1.0)
    assert mine.status == "completed" and mine.meta["engine"] == "python"
    with pytest.raises(ParameterError, match=r"^controller = 'ThreeArguments': expected a "
                                             r"controller whose step takes the reference r"):
        simulate(ROBOT, ThreeArguments(), x0=[0, 0, 0.1, 0], duration=1.0,
                 reference=[0.1, 0, 0, 0])
