"""Driving while balancing: the command shaper, the feed-forward, the balance-first mixer and
the 6-state LQR, closed around the nonlinear turning robot (RK4, the command held over each
200 Hz period)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from upright import ParameterError, lqr
from upright.control.drive import (
    CommandShaper,
    DriveController,
    DriveLimits,
    feed_forward,
    mix,
)
from upright.interfaces import Bounds

from .conftest import TURNING as ROBOT
from .conftest import rk4

RATE, SUBSTEPS = 200.0, 5
TORQUE = Bounds(lower=np.full(2, -0.5), upper=np.full(2, 0.5))


def drive_here(controller: Any, command: Callable[[float], tuple[float, float]],
               seconds: float, bounds: Bounds = TORQUE) -> dict[str, Any]:
    """The closed loop written out on numpy: at t_k the controller sees the true state and the
    command, its torques are held over the period while RK4 integrates the model's dynamics.
    The oracle of :func:`drive` (test_simulate_runs_the_same_loop_as_this_file)."""
    dt, h = 1.0 / RATE, 1.0 / RATE / SUBSTEPS
    x = np.zeros(6)
    controller.reset()
    X, U, REF = [], [], []
    for k in range(round(seconds * RATE)):
        u = controller.step(x.copy(), dt, bounds, command(k * dt))
        X.append(x.copy())
        U.append(u)
        REF.append(controller.reference.copy())
        x = rk4(ROBOT, x, u, h, SUBSTEPS)[-1]
    t = np.arange(len(X)) * dt
    return {"t": t, "x": np.array(X), "u": np.array(U), "ref": np.array(REF)}


class Recording:
    """A drive controller, its reference kept at each tick."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.references = inner, []

    def reset(self) -> None:
        self.inner.reset()
        self.references = []

    def step(self, x_hat: Any, dt: float, bounds: Any, r: Any = None) -> Any:
        u = self.inner.step(x_hat, dt, bounds, r)
        self.references.append(self.inner.reference.copy())
        return u


def drive(controller: Any, command: Callable[[float], tuple[float, float]], seconds: float,
          bounds: Bounds = TORQUE) -> dict[str, Any]:
    """:func:`drive_here`'s loop through ``simulate`` (the compiled RK4: ten times faster)."""
    from upright import Saturation, simulate

    recording = Recording(controller)
    limit = float(bounds.upper[0])
    run = simulate(ROBOT, recording, x0=np.zeros(6), duration=seconds, rate=RATE,
                   substeps=SUBSTEPS, actuator=Saturation(limit), reference=command,
                   record="ticks", engine="python")
    return {"t": run.tk, "x": run.x[:-1], "u": run.u_cmd, "ref": np.array(recording.references)}


def test_the_default_design_suits_a_200_hz_loop() -> None:
    c = DriveController(ROBOT)
    model = ROBOT.linearize()
    poles = np.linalg.eigvals(model.A - model.B @ c.K)
    assert np.all(poles.real < -0.5)
    assert np.abs(poles).max() / RATE < 0.5  # |λ|·dt
    assert c.K.shape == (2, 6)
    # upright, the two wheels share balance and speed alike and turn in opposition
    np.testing.assert_allclose(c.K[0, :4], c.K[1, :4], rtol=1e-9)
    np.testing.assert_allclose(c.K[0, 4:], -c.K[1, 4:], rtol=1e-9)


def test_the_feed_forward_solves_the_model_for_the_reference() -> None:
    model = ROBOT.linearize()
    v, w, a, alpha = 0.4, 0.7, 0.8, -2.0
    theta, u = feed_forward(model, v, w, a, alpha)
    xdot = model.A @ np.array([0.0, v, theta, 0.0, 0.0, w]) + model.B @ u
    np.testing.assert_allclose(xdot, [v, a, 0.0, 0.0, w, alpha], atol=1e-12)
    assert theta < 0  # accelerating forwards: leaning forwards (towards +x)
    # and on the nonlinear robot, to first order in the acceleration
    small = 0.05
    theta_s, u_s = feed_forward(model, 0.0, 0.0, small, 0.0)
    f = ROBOT.dynamics([0.0, 0.0, theta_s, 0.0, 0.0, 0.0], u_s)
    assert f[1] == pytest.approx(small, rel=1e-3) and abs(f[3]) < 1e-3 * small * 10


def test_a_speed_step_is_followed_after_leaning_forward_and_rolling_back() -> None:
    run = drive(DriveController(ROBOT), lambda t: (0.5 if t >= 0.5 else 0.0, 0.0), 6.0)
    x, t = run["x"], run["t"]
    # the speed, upright again (the slowest closed-loop pole is −1.0 1/s: 5.5 s after the step
    # the error is 0.4%)
    assert abs(x[-1, 1] - 0.5) < 5e-3 and abs(x[-1, 2]) < 1e-3
    moving = np.argmax(x[:, 1] > 0.05)
    start = np.searchsorted(t, 0.5)
    assert x[start:moving, 2].min() < -0.01  # it leaned forward before it got going
    assert x[start:moving, 0].min() < -1e-4  # by rolling back first (non-minimum phase)
    assert np.abs(x[:, 2]).max() < 0.25
    # and it keeps the reference's position, within the leash
    assert abs(x[-1, 0] - run["ref"][-1, 0]) < 0.01


def test_the_feed_forward_makes_the_speed_follow_the_ramp() -> None:
    command = lambda t: (0.6 if 0.2 <= t < 3.0 else 0.0, 0.0)  # noqa: E731
    with_ff = drive(DriveController(ROBOT), command, 4.0)
    without = drive(DriveController(ROBOT, use_feed_forward=False), command, 4.0)

    def lag(run: dict[str, Any]) -> float:
        return float(np.sqrt(np.mean((run["x"][:, 1] - run["ref"][:, 1]) ** 2)))

    assert lag(with_ff) < 0.5 * lag(without)


def test_a_yaw_rate_is_followed_and_the_heading_with_it() -> None:
    run = drive(DriveController(ROBOT), lambda t: (0.3, 1.0), 6.0)
    x = run["x"]
    assert abs(x[-1, 5] - 1.0) < 1e-3 and abs(x[-1, 1] - 0.3) < 2e-3
    assert abs(math.remainder(x[-1, 4] - run["ref"][-1, 4], 2 * math.pi)) < 0.01
    assert np.abs(x[:, 2]).max() < 0.2


def test_a_turn_that_would_tip_it_over_is_limited_not_obeyed() -> None:
    limits = DriveLimits(max_speed=1.5, max_yaw_rate=6.0)
    c = DriveController(ROBOT, limits=limits)
    allowed = 0.5 * ROBOT.lateral_limit()  # 2.98 m/s²
    assert ROBOT.tips_over(1.2, 6.0)  # 7.2 m/s² asked
    run = drive(c, lambda t: (1.2, 6.0 if t > 1.5 else 0.0), 5.0)
    lateral = np.abs(run["x"][:, 1] * run["x"][:, 5])
    # the reference never asks for more; the robot overshoots it in the transient (by 16%
    # measured), which is what the margin of half the tipping limit is for
    assert lateral.max() < 1.2 * allowed and abs(lateral[-1] - allowed) < 0.01 * allowed
    assert not any(ROBOT.tips_over(v, w) for v, w in run["x"][:, [1, 5]])
    ref = run["ref"]
    assert np.abs(ref[:, 1] * ref[:, 5]).max() <= allowed * (1 + 1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_the_mixer_gives_balance_first(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(200):
        u = rng.uniform(-1.5, 1.5, 2)
        out = mix(u, TORQUE)
        assert np.all(np.abs(out) <= 0.5 + 1e-15)
        mean, half = u.mean(), (u[1] - u[0]) / 2
        if abs(mean) <= 0.5:
            assert out.mean() == pytest.approx(mean, abs=1e-15)  # balance kept whole
        else:
            assert out[0] == out[1] == math.copysign(0.5, mean)  # no torque left to turn
        got = (out[1] - out[0]) / 2
        assert abs(got) <= abs(half) + 1e-15 and got * half >= 0  # the turn only shrinks
        if np.all(np.abs(u) <= 0.5):
            np.testing.assert_array_equal(out, u)  # within the limits: untouched
    np.testing.assert_array_equal(mix([3.0, -7.0], Bounds.unbounded(2)), [3.0, -7.0])


def test_a_command_beyond_the_motors_is_followed_as_fast_as_they_allow_not_into_a_fall(
        ) -> None:
    # ±0.02 N·m a wheel cannot give 1 m/s² (it takes 0.063 N·m in all): the reference's
    # acceleration is held to what 65% of the torque gives, the rest (RESERVE) kept for balance
    weak = Bounds(lower=np.full(2, -0.02), upper=np.full(2, 0.02))
    c = DriveController(ROBOT, leash=0.25)
    run = drive(c, lambda t: (1.0, 0.0), 4.0, bounds=weak)
    x, ref = run["x"], run["ref"]
    assert np.abs(x[:, 2]).max() < 0.1  # still up
    accel = np.diff(ref[:, 1]) * RATE
    assert 0.35 < accel.max() < 0.45  # 0.65 × 0.04 N·m / 0.063 N·m per m/s²: 0.41
    assert abs(x[-1, 1] - ref[-1, 1]) < 0.05  # and it keeps up with that
    assert (ref[:, 0] - x[:, 0]).max() < 0.25


def test_the_shaper_holds_its_limits() -> None:
    shaper = CommandShaper(ROBOT, DriveLimits(max_speed=0.8, max_accel=2.0, max_yaw_rate=2.0,
                                              max_yaw_accel=5.0))
    dt = 1.0 / RATE
    refs = np.array([shaper.step(5.0, -9.0, dt)[0] for _ in range(400)])
    # the outer wheel at the top speed, the arc kept once the commands are clipped: (0.8, −2)
    # scaled by 0.8 / (0.8 + b·2)
    rim = np.abs(refs[:, 1]) + ROBOT.half_track * np.abs(refs[:, 5])
    assert rim.max() == pytest.approx(0.8) and refs[:, 5].min() >= -2.0 - 1e-12
    assert refs[-1, 1] / refs[-1, 5] == pytest.approx(0.8 / -2.0)
    assert np.diff(refs[:, 1]).max() <= 2.0 * dt + 1e-12
    assert np.diff(refs[:, 5]).min() >= -5.0 * dt - 1e-12
    assert np.abs(refs[:, 1] * refs[:, 5]).max() <= 0.5 * ROBOT.lateral_limit() + 1e-12


@pytest.mark.parametrize(("make", "message"), [
    (lambda: DriveLimits(max_accel=0.0), "^max_accel = 0.0: expected a finite number > 0"),
    (lambda: DriveLimits(max_lateral=math.inf), "^max_lateral = inf"),
    (lambda: DriveController(ROBOT.planar), "^robot = 'WheeledRobot': expected a DiffDrive"),
    (lambda: DriveController(ROBOT).step(np.zeros(6), 0.005, TORQUE, [1.0]),
     r"^r = .*: expected"),
    (lambda: DriveController(ROBOT).step(np.zeros(6), 0.005, TORQUE, [math.nan, 0.0]),
     r"^r = .*: expected"),
])
def test_bad_drive_input_names_the_argument(make: Any, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        make()


def test_simulate_runs_the_same_loop_as_this_file() -> None:
    from upright import Saturation, simulate

    def command(t: float) -> tuple[float, float]:
        return (0.5 if t >= 0.3 else 0.0, 1.5 if t >= 1.0 else 0.0)

    here = drive_here(DriveController(ROBOT), command, 3.0)
    run = simulate(ROBOT, DriveController(ROBOT), x0=np.zeros(6), duration=3.0, rate=RATE,
                   substeps=SUBSTEPS, actuator=Saturation(0.5), reference=command,
                   record="ticks")
    assert run.status == "completed" and run.meta["engine"] == "python"
    np.testing.assert_allclose(run.x[:-1], here["x"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.u_cmd, here["u"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(run.r, [command(t) for t in run.tk])


def test_the_coupled_lqr_is_python_controls() -> None:
    import control

    c = DriveController(ROBOT)
    # about a turn while tilted, where yaw and pitch are coupled, as well as upright
    for model in (ROBOT.linearize(), ROBOT.linearize([0, 0.5, 0.05, 0, 0, 2.0], [0.01, 0.02])):
        Q, R = np.diag([1.0, 1.0, 10.0, 1.0, 1.0, 1.0]), np.diag([100.0, 100.0])
        K, S, _ = control.lqr(model.A, model.B, Q, R)
        ours = lqr(model, Q, R)
        np.testing.assert_allclose(ours.K, K, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(ours.P, S, rtol=1e-8, atol=1e-10)
        assert np.all(np.linalg.eigvals(model.A - model.B @ ours.K).real < 0)
    np.testing.assert_allclose(c.K, control.lqr(ROBOT.linearize().A, ROBOT.linearize().B,
                                                np.diag([1.0, 1, 10, 1, 1, 1]),
                                                np.diag([100.0, 100]))[0], rtol=1e-8)


# -- through the motors: PWM duties to two DC gearmotors on one battery -----------------------
class Watched:
    """The PWM mapper, remembering at each tick whether the torque asked was beyond the
    motors'."""

    def __init__(self, mapper: Any) -> None:
        self.mapper, self.saturated = mapper, []

    def reset(self) -> None:
        self.mapper.reset()
        self.saturated = []

    def step(self, x_hat: Any, dt: float, bounds: Any, r: Any = None) -> Any:
        duty = self.mapper.step(x_hat, dt, bounds, r)
        self.saturated.append(self.mapper.saturated)
        return duty


def through_motors(command: Callable[[float], tuple[float, float]], seconds: float,
                   limits: DriveLimits | None = None) -> tuple[Any, Watched]:
    from upright import simulate
    from upright.actuate.motors import MotorDrive
    from upright.actuate.pwm import PwmMapper, damped_model
    from upright.presets import HOBBY, TURNING_Q, TURNING_R

    drive = MotorDrive(HOBBY.motor, HOBBY.battery, ROBOT.wheel_radius, motors=2)
    damped = damped_model(ROBOT, HOBBY.motor, 2)  # designed with the motors' damping
    mapper = Watched(PwmMapper(DriveController(ROBOT, TURNING_Q, TURNING_R, limits=limits,
                                               model=damped), HOBBY.motor,
                               HOBBY.battery.open_circuit, ROBOT.wheel_radius, motors=2,
                               half_track=ROBOT.half_track))
    run = simulate(ROBOT, mapper, x0=np.zeros(6), duration=seconds, rate=RATE, substeps=5,
                   actuator=drive, reference=command, record="ticks")
    return run, mapper


def test_through_the_motors_a_speed_step_is_followed_within_5_percent() -> None:
    run, mapper = through_motors(lambda t: (0.5 if t >= 0.5 else 0.0, 0.0), 10.0)
    v = run.x[:, 1]
    assert run.status == "completed" and np.abs(run.x[:, 2]).max() < 0.25
    # the last second within 5% (measured 3.7% short: the battery sags under the current the
    # motors' damping draws at speed, which the mapper's open-circuit belief does not see)
    assert abs(v[-1] - 0.5) < 0.025 and np.abs(v[-200:] - 0.5).max() < 0.025
    assert not any(mapper.saturated)


def test_through_the_motors_a_90_degree_a_second_turn_keeps_its_balance() -> None:
    run, mapper = through_motors(lambda t: (0.3, math.pi / 2 if t >= 2.0 else 0.0), 6.0)
    assert run.status == "completed" and np.abs(run.x[:, 2]).max() < 0.25
    assert abs(run.x[-1, 5] - math.pi / 2) < 0.01 and abs(run.x[-1, 1] - 0.3) < 0.01
    assert not any(mapper.saturated)  # the balance never wanted more than the motors had
    assert np.abs(run.u_cmd).max() < 0.9  # duties


def test_through_the_motors_a_speed_they_cannot_give_is_limited_and_it_stays_up() -> None:
    from upright.presets import HOBBY

    # the 25D motors turn the 40 mm wheels at 0.92 m/s free (220 rpm at 12 V); the limits keep
    # 35% of their torque for balance: 0.63 m/s at 12.6 V. 3 m/s is asked.
    limits = DriveLimits.for_motors(HOBBY.motor, HOBBY.battery.open_circuit, 0.04)
    assert limits.max_speed == pytest.approx(0.631, abs=1e-3)
    run, mapper = through_motors(lambda t: (3.0, 0.0), 8.0, limits)
    v = run.x[:, 1]
    assert run.status == "completed" and np.abs(run.x[:, 2]).max() < 0.3
    # it overshoots on the way (to 0.90 m/s measured: it lags while the lean builds, then
    # catches up with the reference's position), still short of the free speed
    # designed on the duty, the shaper's feed-forward counts the back-EMF at speed; it keeps
    # the limits' own 35% for balance, so the reference reaches their top speed (with half
    # kept, as before, it stopped at 0.48 m/s)
    assert abs(v[-1] - limits.max_speed) < 0.01 and v.max() < 0.92
    assert not any(mapper.saturated)


# -- the hobby firmware's loops ----------------------------------------------------------------
def test_the_cascade_with_the_lqrs_gains_drives_as_the_lqr() -> None:
    from upright.control.drive import DriveCascade

    def command(t: float) -> tuple[float, float]:
        return (0.4 if t >= 0.3 else 0.0, 1.0 if t >= 2.0 else 0.0)

    lqr_run = drive(DriveController(ROBOT), command, 5.0)
    cascade = DriveCascade.from_lqr(DriveController(ROBOT))
    run = drive(cascade, command, 5.0)
    # the speed and yaw PIs' integrals are the position and heading errors by the rectangle
    # rule, the LQR's by the trapezoid: the commands agree to 0.011% of their range measured
    span = np.ptp(lqr_run["u"])
    assert np.abs(run["u"] - lqr_run["u"]).max() < 1e-3 * span
    np.testing.assert_allclose(run["x"][-1, [1, 5]], [0.4, 1.0], atol=5e-3)
    assert np.abs(run["x"][:, 2]).max() < 0.25


def test_the_cascade_follows_speed_and_turn_steps_with_its_own_gains() -> None:
    from upright import PID, CascadePID
    from upright.control.drive import DriveCascade

    # hand-tuned as a hobbyist would: PD on the tilt, PI on the speed, PI on the yaw rate
    balance = CascadePID(PID(3.0, 0.0, 0.25, derivative="measured"),
                         PID(0.5, 0.25, 0.0, state_index=1, integral_limits=(-0.1, 0.1)),
                         max_tilt=0.3)
    steering = PID(0.02, 0.02, 0.0, state_index=5)
    c = DriveCascade(balance, steering, ROBOT)
    run = drive(c, lambda t: (0.3 if t >= 0.5 else 0.0, 1.5 if t >= 3.0 else 0.0), 8.0)
    x = run["x"]
    assert np.abs(x[:, 2]).max() < 0.3
    assert abs(x[-1, 1] - 0.3) < 0.3 * 0.02 and abs(x[-1, 5] - 1.5) < 1.5 * 0.02


# -- what a person sees --------------------------------------------------------------------------
def test_the_commanded_path_is_the_arcs_of_the_commands() -> None:
    from upright.app.viz import commanded_path

    dt = 0.005
    v, w = 0.4, 0.8
    circle = commanded_path(np.tile([v, w], (2000, 1)), dt)
    R = v / w
    np.testing.assert_allclose(np.hypot(circle[:, 0], circle[:, 1] - R), R, atol=1e-12)
    line = commanded_path(np.tile([0.5, 0.0], (200, 1)), dt)
    np.testing.assert_allclose(line[-1], [0.5, 0.0], atol=1e-12)
    # a quarter turn on the spot, then a metre: it goes up the Y axis
    turn_then_go = np.vstack([np.tile([0.0, math.pi / 2], (200, 1)),
                              np.tile([1.0, 0.0], (200, 1))])
    np.testing.assert_allclose(commanded_path(turn_then_go, dt)[-1], [0.0, 1.0], atol=1e-12)


def test_a_turning_run_is_plotted_from_above(tmp_path: Any,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from upright import Saturation, simulate
    from upright.app.cli import main
    from upright.runtime.commands import ScriptCommands

    square = ScriptCommands.square(side=0.5, speed=0.3, start=0.2, pause=0.2)
    run = simulate(ROBOT, DriveController(ROBOT), x0=np.zeros(6), duration=12.0, substeps=5,
                   actuator=Saturation(0.5), reference=square, record="ticks")
    saved = run.save(tmp_path / "square.npz")
    assert main(["plot", str(saved), "--out", str(tmp_path / "square.png")]) == 0
    png = (tmp_path / "square.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    assert (width, height) == (1320, 770)  # the top-view layout, not the time plots
    assert "wrote" in capsys.readouterr().out
