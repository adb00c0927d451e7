"""The engines: ``engine="python"`` is the reference tick, ``"compiled"`` the compiled loops;
``"auto"`` takes the compiled one where it covers the run and says why not where it does not.
Every covered combination is equal to the reference bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from upright import (
    MPU6050,
    PID,
    CascadePID,
    ConstantForce,
    ExtendedKalmanFilter,
    ForceNoise,
    ParameterError,
    Push,
    Robot,
    RobotFilterModel,
    Saturation,
    SensorSuite,
    StateFeedback,
    WheelEncoder,
    lqr,
    noise_covariances,
    simulate,
)
from upright.config.estimators import KINDS

ROBOT = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
K = lqr(ROBOT.linearize(), [1, 1, 10, 1], 1).K
SUITE = SensorSuite(imu=MPU6050(height=0.1), encoder=WheelEncoder(1000, 1.0, 0.04))
Q, R = noise_covariances(SUITE, ROBOT, rate=200.0)
ARRAYS = ("t", "x", "u", "x_hat", "u_cmd", "u_held", "y")


def ekf(channels: tuple[str, ...] = SUITE.channels) -> ExtendedKalmanFilter:
    n = len(channels)
    return ExtendedKalmanFilter(RobotFilterModel(ROBOT, SUITE), Q, R[:n, :n], channels=channels)


CONTROLLERS = {
    "lqr": lambda: StateFeedback(K),
    "pid-clamping": lambda: PID(30.0, 20.0, 2.5, output_limits=(-3.0, 3.0)),
    "pid-back-calculation": lambda: PID(30.0, 40.0, 2.5, anti_windup="back-calculation",
                                        integral_limits=(-1.0, 1.0)),
    "pid-measured-rate": lambda: PID(30.0, 5.0, 2.5, derivative="measured",
                                     anti_windup="none", setpoint=0.01),
    "cascade": lambda: CascadePID.from_state_feedback(K, max_tilt=0.15),
    "cascade-slow-outer": lambda: CascadePID(PID(25.0, 10.0, 2.0), PID(0.1, 0.0, 0.2,
                                             state_index=1, rate_index=1), outer_every=4),
}


def run(engine: str, sensed: bool, record: str = "substeps", controller: str = "lqr"):  # type: ignore[no-untyped-def]
    kwargs = dict(x0=[0.05, 0, 0.1, 0], duration=3.0, actuator=Saturation(4.0), seed=5,
                  disturbances=[Push(time=1.0, impulse=0.3), ConstantForce(2.0, 2.5, 0.5)],
                  engine=engine, record=record, delay_ticks=1 if controller == "lqr" else 0)
    if sensed:
        kwargs.update(sensors=SUITE, estimator=ekf())
    return simulate(ROBOT, CONTROLLERS[controller](), **kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
@pytest.mark.parametrize("sensed", [False, True])
@pytest.mark.parametrize("record", ["substeps", "ticks"])
def test_compiled_equals_the_python_reference_bit_for_bit(sensed: bool, record: str,
                                                          controller: str) -> None:
    compiled = run("compiled", sensed, record, controller)
    python = run("python", sensed, record, controller)
    assert compiled.meta["engine"] == "compiled" and python.meta["engine"] == "python"
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(compiled, name), getattr(python, name), name)
    if sensed:
        for name in ("z", "P_diag", "nis", "x_true", "gyro_bias_true"):
            np.testing.assert_array_equal(compiled.diagnostics[name],
                                          python.diagnostics[name], name)


def test_auto_takes_the_compiled_engine_where_it_can_and_says_why_not() -> None:
    assert run("auto", True).meta["engine"] == "compiled"
    assert run("auto", False, controller="cascade").meta["engine"] == "compiled"

    class Mine(PID):
        """A user's block: the reference tick runs it."""

    mine = simulate(ROBOT, Mine(30.0, 20.0, 2.5), x0=[0, 0, 0.1, 0], duration=1.0)
    assert mine.meta["engine"] == "python"
    assert mine.meta["engine_reason"].startswith("the controller is a Mine, not StateFeedback, "
                                                 "PID or CascadePID")
    with pytest.raises(ParameterError, match=r"^engine = 'compiled': .*a Mine, not"):
        simulate(ROBOT, Mine(30.0), x0=[0, 0, 0.1, 0], duration=1.0, engine="compiled")
    with pytest.raises(ParameterError, match="^engine = 'fast'"):
        simulate(ROBOT, StateFeedback(K), x0=[0, 0, 0.1, 0], duration=1.0,
                 engine="fast")  # type: ignore[arg-type]


def test_the_config_and_the_cli_pass_the_engine_through(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    import json

    from upright.app.cli import main
    from upright.config import load_config

    path = tmp_path / "robot.toml"
    assert main(["init", str(path)]) == 0
    config = load_config(path)
    assert config.run("lqr", engine="python").meta["engine"] == "python"
    assert config.run("lqr").meta["engine"] == "compiled"
    capsys.readouterr()
    assert main(["simulate", str(path), "--engine", "python", "--json", "--out",
                 str(tmp_path / "py")]) == 0
    assert json.loads(capsys.readouterr().out)["engine"] == "python"
    with pytest.raises(ParameterError, match="^engine = 'compiled'.*ForceNoise"):
        simulate(ROBOT, StateFeedback(K), x0=[0, 0, 0.1, 0], duration=1.0, engine="compiled",
                 actuator=ForceNoise(0.1, Saturation(5.0)))
    capsys.readouterr()
    with pytest.raises(SystemExit) as usage:
        main(["simulate", str(path), "--engine", "fast"])
    assert usage.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--engine" in err[0]


def test_a_batch_of_pid_robots_runs_compiled_and_equals_the_reference() -> None:
    from upright import simulate_batch

    X0 = np.array([[0, 0, 0.1, 0], [0.1, 0, -0.05, 0.2], [0, 0, 0.6, 0]])
    runs = {engine: simulate_batch(ROBOT, PID(30.0, 20.0, 2.5, output_limits=(-4.0, 4.0)),
                                   x0=X0, duration=2.0, engine=engine)
            for engine in ("compiled", "python")}
    assert runs["compiled"].meta["engine"] == "compiled"
    for name in ("x", "u", "x_hat", "u_cmd"):
        np.testing.assert_array_equal(getattr(runs["compiled"], name),
                                      getattr(runs["python"], name), name)
    assert list(runs["compiled"].fell) == list(runs["python"].fell)


HOBBY = {"wheeled_robot": {}, "battery": {"charge": 0.8},
    "lqr": {"Q": [1000.0, 1.0, 10.0, 1.0], "R": 100.0},
         "sensors": {"imu": {"height": 0.12},
                     "encoder": {"counts_per_rev": 48, "gear_ratio": 46.85,
                                 "wheel_radius": 0.04}},
         "estimator": {"force_sigma": 0.02}, "scenario": {"duration": 4.0}}


@pytest.mark.parametrize("controller", ["lqr", "pid", "cascade"])
@pytest.mark.parametrize("sensed", [True, False])
@pytest.mark.parametrize("push", [0.3, 1.2], ids=["recovers", "trips-and-falls"])
def test_the_hobby_robot_through_mapper_safety_and_motors_compiled_is_the_reference(
        controller: str, sensed: bool, push: float) -> None:
    """PWM mapper, safety layer, DC motors on the battery, the wheeled plant: the compiled
    engine gives the reference tick's bits, and the same safety trips with the same reasons
    (a 1.2 N·s push trips an 8° cut-off, and the robot falls with its motors off)."""
    from upright.config import parse_config

    table = {**HOBBY, "safety": {"tilt_cutoff_deg": 8.0, "hold_time": 0.01},
             "disturbance": [{"kind": "push", "time": 1.0, "impulse": push}]}
    config = parse_config(table)
    runs = {engine: config.run(controller, engine=engine, sensed=sensed)  # type: ignore[arg-type]
            for engine in ("compiled", "python")}
    assert runs["compiled"].meta["engine"] == "compiled"
    assert runs["compiled"].meta["input"] == "duty"
    for name in ARRAYS if sensed else ARRAYS[:-1]:
        np.testing.assert_array_equal(getattr(runs["compiled"], name),
                                      getattr(runs["python"], name), name)
    events = [e for e in runs["compiled"].meta.get("safety_events", [])]
    assert events == runs["python"].meta.get("safety_events", [])
    if push > 1.0:
        assert events and events[0]["kind"] == "trip" and "tilt" in events[0]["reason"]


@pytest.mark.parametrize("estimator", list(KINDS))  # the registry's every kind
@pytest.mark.parametrize("controller", ["lqr", "pid", "cascade"])
def test_every_estimator_the_config_offers_compiled_is_the_reference(estimator: str,
                                                                    controller: str) -> None:
    from upright.config import parse_config

    config = parse_config({"sensors": {"imu": {}, "encoder": {}},
                           "scenario": {"duration": 3.0}, "actuator": {"max_force": 5.0},
                           "disturbance": [{"kind": "push", "time": 1.0, "impulse": 0.2}]})
    runs = {engine: config.run(controller, estimator=estimator, engine=engine)  # type: ignore[arg-type]
            for engine in ("auto", "python")}
    assert runs["auto"].meta["engine"] == "compiled"
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(runs["auto"], name), getattr(runs["python"], name),
                                      name)
    assert sorted(runs["auto"].diagnostics) == sorted(runs["python"].diagnostics)


@pytest.mark.parametrize("plant", ["seed-saturated", "hobby-motors"])
def test_a_plain_state_feedback_batch_keeping_no_record_is_the_reference(plant: str) -> None:
    """record="none" under bare state feedback takes the batch's short loop (the state in
    locals, no table read): the same end states, falls and fall times as the reference tick,
    through a delay, substeps, saturation or the motors' back-EMF, robots that recover and
    robots that fall."""
    from upright import simulate_batch
    from upright.config import parse_config

    X0 = np.zeros((4, 4))
    X0[:, 2] = [0.05, 0.3, 0.8, -0.4]
    X0[:, 1] = [0.0, 0.2, 0.0, -0.3]
    if plant == "seed-saturated":
        robot, actuator, gain = ROBOT, Saturation(4.0), K
    else:
        config = parse_config(HOBBY)
        robot, actuator = config.robot, config.actuator
        gain = config.controller("lqr").inner.K  # type: ignore[attr-defined]
    runs = {(engine, record): simulate_batch(robot, StateFeedback(gain), x0=X0, actuator=actuator,
                                             duration=2.0, rate=200.0, substeps=2,
                                             delay_ticks=1, record=record, engine=engine)
            for engine, record in (("compiled", "none"), ("python", "none"),
                                   ("compiled", "ticks"))}
    plain = runs["compiled", "none"]
    assert plain.meta["engine"] == "compiled"
    assert plain.fell.any() and not plain.fell.all()  # both paths out of the loop are taken
    for other in (runs["python", "none"], runs["compiled", "ticks"]):
        np.testing.assert_array_equal(plain.x[:, -1], other.x[:, -1])
        np.testing.assert_array_equal(plain.fell_at, other.fell_at)
        assert list(plain.status) == list(other.status)


@pytest.mark.parametrize("on_disk", [True, False])
def test_simulate_on_auto_runs_python_until_the_full_stack_loop_is_on_disk(
        on_disk: bool, tmp_path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A machine's first `upright simulate` is mostly the full-stack loop's compile: on auto
    the command runs the Python engine (the same bits) until that loop is on disk, and -v
    says why."""
    import json

    import upright.sim._stack as stack
    from upright.app.cli import main

    path = tmp_path / "robot.toml"
    assert main(["init", str(path)]) == 0
    monkeypatch.setattr(stack, "stack_cached", lambda *args: on_disk)
    capsys.readouterr()
    assert main(["simulate", str(path), "--json", "-v", "--out", str(tmp_path / "a")]) == 0
    out, err = capsys.readouterr()
    got = json.loads(out)
    assert got["engine"] == ("compiled" if on_disk else "python")
    assert ("not on this machine's disk yet" in err) is not on_disk
    monkeypatch.undo()
    assert main(["simulate", str(path), "--json", "--engine", "compiled", "--out",
                 str(tmp_path / "c")]) == 0
    assert json.loads(capsys.readouterr().out)["metrics"] == got["metrics"]


def test_simulate_on_auto_without_an_actuator_runs(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """The fuzzer's find: [actuator] max_force = 0 (no limit: no actuator) with sensors made
    the first-run check ask a missing actuator for its drive law (exit 3)."""
    from upright.app.cli import main

    path = tmp_path / "robot.toml"
    path.write_text("[actuator]\nmax_force = 0\n[scenario]\nduration = 1.0\n"
                    "[sensors.imu]\n[sensors.encoder]\n[[disturbance]]\nkind = \"push\"\n"
                    "time = 0.5\nimpulse = 0.2\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 0, \
        capsys.readouterr().err
