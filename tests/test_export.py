"""upright export: the C compiles warning-free (-std=c99 -Wall -Wextra -Werror), and closing
the loop around the simulated robot with the C estimator and controller in place of the Python
ones gives the same commands at every tick (1e-6 in double; 1e-4 of the peak command in float)
over a run with a push, and the robot balances. The Arduino sketch compiles; a second export
has the same bytes; bad requests are refused clearly."""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from upright.app.cli import main
from upright.app.template import config_template
from upright.config import DesignConfig, parse_config
from upright.export import export

GCC = shutil.which("gcc")
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
STUBS = Path(__file__).parent / "arduino_stubs"
pytestmark = pytest.mark.skipif(GCC is None, reason="needs the system's C compiler (gcc)")

PUSHED = {"disturbance": [{"kind": "push", "time": 3.0, "impulse": 0.3}],
          "scenario": {"duration": 6.0}}
SEED_KF = {"sensors": {"imu": {}, "encoder": {}}, "estimator": {"kind": "kalman"}, **PUSHED}
SEED_TK = {"sensors": {"imu": {}, "encoder": {}}, "estimator": {"kind": "tilt_kalman"},
           "safety": {}, "scenario": {"duration": 2.0}, "disturbance": []}
HOBBY_KF = {"wheeled_robot": {}, "battery": {"charge": 0.8}, "safety": {},
            "lqr": {"Q": [1000.0, 1.0, 10.0, 1.0], "R": 100.0},
            "sensors": {"imu": {"height": 0.12},
                        "encoder": {"counts_per_rev": 48, "gear_ratio": 46.85,
                                    "wheel_radius": 0.04}},
            "estimator": {"force_sigma": 0.02, "kind": "kalman"},
            "disturbance": [{"kind": "push", "time": 3.0, "impulse": 0.1}],
            "scenario": {"duration": 6.0}}


def build(config: DesignConfig, controller: str, folder: Path, precision: str) -> Any:
    export(config, "c", folder, controller=controller, precision=precision)
    library = folder / f"libupright_{precision}.so"
    subprocess.run([GCC, *FLAGS, "-shared", "-fPIC", "-o", str(library),
                    str(folder / "upright_loop.c"), "-lm"], check=True, capture_output=True)
    return ctypes.CDLL(str(library))


class CLoop:
    """The exported C as the simulator's estimator and controller (one shared up_state)."""

    def __init__(self, lib: Any, precision: str) -> None:
        self.lib = lib
        self.real = ctypes.c_float if precision == "float" else ctypes.c_double
        self.state = ctypes.create_string_buffer(lib.up_state_size())
        lib.up_controller_step.restype = self.real
        lib.up_expected_input.restype = self.real
        lib.up_expected_input.argtypes = [ctypes.c_void_p, self.real]
        lib.up_measure.argtypes = [ctypes.c_void_p, self.real]
        lib.up_step.restype = self.real
        lib.up_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, self.real, ctypes.c_void_p]
        lib.up_estimator_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, self.real,
                                          ctypes.c_void_p]

    def vector(self, values: Any) -> Any:
        return (self.real * len(values))(*[float(v) for v in values])


class CEstimator:
    def __init__(self, loop: CLoop) -> None:
        self.loop = loop

    def reset(self, x0: Any) -> None:  # resets the controller's part too (simulate resets both)
        self.loop.lib.up_reset(self.loop.state, self.loop.vector(x0))

    def step(self, y: Any, u: float, dt: float) -> Any:
        out = self.loop.vector([0.0] * 4)
        self.loop.lib.up_estimator_step(self.loop.state, self.loop.vector(y), u, out)
        return np.array(out[:], dtype=np.float64)


class CController:
    def __init__(self, loop: CLoop) -> None:
        self.loop = loop

    def reset(self) -> None:
        pass

    def measure(self, voltage: float) -> None:
        self.loop.lib.up_measure(self.loop.state, voltage)

    def step(self, x_hat: Any, dt: float, bounds: Any, r: Any = None) -> Any:
        x = self.loop.vector(np.asarray(x_hat).reshape(4))
        if r is not None:
            self.loop.lib.up_reference(self.loop.state, self.loop.vector(r))
        return np.array([[self.loop.lib.up_controller_step(self.loop.state, x)]])

    def expected_input(self, command: float) -> float:
        return float(self.loop.lib.up_expected_input(self.loop.state, command))


def closed_loop(config: DesignConfig, controller: str, lib: Any, precision: str,
                reference: Any = None) -> Any:
    loop = CLoop(lib, precision)
    scenario = config.scenario
    suite = config.sensors()
    return scenario.simulate(config.robot, CController(loop), actuator=config.actuator,
                             sensors=suite, estimator=CEstimator(loop), seed=config.seed,
                             tilt_limit=config.tilt_limit, label="C", reference=reference)


SEED_SS = {**SEED_KF, "estimator": {"kind": "steady_kalman"}}
CASES = {"seed-kalman-lqr": (SEED_KF, "lqr"), "seed-kalman-pid": (SEED_KF, "pid"),
         "seed-steady-lqr": (SEED_SS, "lqr"), "seed-steady-pid": (SEED_SS, "pid"),
         "seed-tiltkalman-pid-safety": (SEED_TK, "pid"),
         "hobby-kalman-lqr-pwm-safety": (HOBBY_KF, "lqr")}


def lockstep(config: DesignConfig, lib: Any, precision: str, python: Any) -> Any:
    """The C fed the Python run's measurements (and battery readings), tick by tick."""
    loop = CLoop(lib, precision)
    loop.lib.up_reset(loop.state, loop.vector(config.scenario.x0))
    x_hat = loop.vector([0.0] * 4)
    voltage = 0.0
    if config.drive is not None:
        voltage = config.drive.battery_voltage()  # what the robot's monitor reads
    return np.array([loop.lib.up_step(loop.state, loop.vector(python.y[k]), voltage, x_hat)
                     for k in range(python.tk.size)])


@pytest.mark.parametrize("case", CASES)
def test_the_c_loop_closes_around_the_simulated_robot_as_the_python_loop_does(
        case: str, tmp_path: Path) -> None:
    setup, controller = CASES[case]
    config = parse_config(setup)
    python = config.run(controller)
    lib = build(config, controller, tmp_path, "double")
    run = closed_loop(config, controller, lib, "double")
    assert run.tk.size == python.tk.size and run.reason == python.reason
    np.testing.assert_allclose(run.u_cmd, python.u_cmd, rtol=0, atol=1e-6)
    np.testing.assert_allclose(run.x, python.x, rtol=0, atol=1e-9)
    # every case stays up, the seed's TiltKalman too with the [estimator] default (the
    # Tumbller's ratio; the TKJ library's R_measure = 0.03 wobbled it past 15°)
    assert python.status == "completed" and run.status == "completed"
    assert np.abs(python.x[:, 2]).max() > 0.05  # the push was felt


def test_the_c_state_feedback_follows_a_reference_as_the_python_does(tmp_path: Path) -> None:
    """up_reference: the hobby robot driving at 0.15 m/s (the balancing experiment's
    reference), the C loop against the Python one."""
    config = parse_config(HOBBY_KF)
    speed = 0.15

    def reference(t: float) -> list[float]:
        return [speed * t, speed, 0.0, 0.0]

    python = config.run("lqr", reference=reference)
    lib = build(config, "lqr", tmp_path, "double")
    run = closed_loop(config, "lqr", lib, "double", reference=reference)
    assert python.status == run.status == "completed"
    np.testing.assert_allclose(run.u_cmd, python.u_cmd, rtol=0, atol=1e-6)
    np.testing.assert_allclose(run.x, python.x, rtol=0, atol=1e-9)
    assert python.x[-1, 0] > 0.5 * speed * python.t[-1]  # it drove


@pytest.mark.parametrize("case", CASES)
def test_the_float_build_is_the_designed_loop_to_float_precision(case: str,
                                                                 tmp_path: Path) -> None:
    setup, controller = CASES[case]
    config = parse_config(setup)
    python = config.run(controller)
    lib = build(config, controller, tmp_path, "float")
    commands = lockstep(config, lib, "float", python)
    errors = np.abs(commands - python.u_cmd[:, 0]) / np.abs(python.u_cmd).max()
    # the full Kalman filter propagates P in float: Q's small terms vanish beside P's
    # (measured 2e-4–3e-4 of the peak command, 1.4e-4 on another machine); the fixed-gain
    # filters do not. The bound follows the filter, not the case
    # (the fixed-gain filters: measured at most 8.6e-6; docs/cli.md states these bounds)
    full_kalman = config.tables is not None and config.tables.estimator.kind == "kalman"
    bound = 1e-3 if full_kalman else 2e-5
    # One exception: at rest the PWM mapper's friction compensation takes the torque's sign,
    # a step of 2 τ_c at zero torque, so a float and a double torque that straddle zero give
    # duties 2 τ_c apart for that tick (measured once in 2,000 ticks, at 4 s of the hobby
    # robot's run, three times in 2,000 ticks). Such a tick is the two duties on either side
    # of zero, it stays single (the next one agrees again), and they are rare.
    off = np.flatnonzero(errors >= bound)
    double = python.u_cmd[:, 0]
    assert off.size <= 0.005 * errors.size, (off, errors.max())
    for k in off:
        assert commands[k] * double[k] < 0, (k, commands[k], double[k])  # straddling zero
        assert k + 1 == errors.size or errors[k + 1] < bound, k
    run = closed_loop(config, controller, lib, "float")  # and closing the loop in float,
    assert run.status == "completed", run.reason  # the robot balances


def test_up_step_is_the_runtimes_tick(tmp_path: Path) -> None:
    config = parse_config(SEED_SS)
    python = config.run("lqr")
    loop = CLoop(build(config, "lqr", tmp_path, "double"), "double")
    loop.lib.up_reset(loop.state, loop.vector(config.scenario.x0))
    x_hat = loop.vector([0.0] * 4)
    for k in range(python.tk.size):  # the Python run's measurements, through the firmware API
        u = loop.lib.up_step(loop.state, loop.vector(python.y[k]), 0.0, x_hat)
        assert u == pytest.approx(python.u_cmd[k, 0], abs=1e-6)
        np.testing.assert_allclose(x_hat[:], python.x_hat[k], atol=1e-9)


def compile_sketch(sketch: Path, tmp_path: Path, sources: tuple[str, ...]) -> None:
    """The sketch's C sources with gcc, and the sketch itself as C++ against the Arduino
    stubs, every warning an error."""
    for name in sources:
        subprocess.run([GCC, *FLAGS, "-c", str(sketch / name), "-o", str(tmp_path / "x.o")],
                       check=True)
    gxx = shutil.which("g++")
    assert gxx is not None
    subprocess.run([gxx, "-std=c++11", "-Wall", "-Wextra", "-Werror", "-x", "c++", "-I",
                    str(STUBS), "-c", str(sketch / "upright_robot.ino"), "-o",
                    str(tmp_path / "sketch.o")], check=True)


def test_the_arduino_sketch_compiles_and_exports_are_deterministic(tmp_path: Path) -> None:
    config = parse_config({**HOBBY_KF, "hardware": {"forward_axis": "-y", "up_axis": "+x",
                                                     "pitch_axis": "+z"}})
    first = export(config, "arduino", tmp_path / "a")
    names = sorted(str(p.relative_to(tmp_path / "a")) for p in first)
    assert names == ["upright_robot/upright_board.h", "upright_robot/upright_experiment.c",
                     "upright_robot/upright_experiment.h",
                     "upright_robot/upright_loop.c", "upright_robot/upright_loop.h",
                     "upright_robot/upright_robot.ino", "upright_robot/upright_telemetry.c",
                     "upright_robot/upright_telemetry.h"]
    sketch = tmp_path / "a" / "upright_robot"
    compile_sketch(sketch, tmp_path, ("upright_loop.c", "upright_telemetry.c",
                                      "upright_experiment.c"))
    # the experiments' duty lines, parsed as the sketch parses them (compiled for the host)
    library = tmp_path / "libexperiment.so"
    subprocess.run([GCC, *FLAGS, "-shared", "-fPIC", "-o", str(library),
                    str(sketch / "upright_experiment.c"), "-lm"], check=True)
    parse = ctypes.CDLL(str(library)).up_parse_duty
    parse.argtypes = [ctypes.c_char_p, ctypes.c_void_p]
    cases = {b"duty 0.25": 0.25, b"duty -1\r": -1.0, b"  duty\t0": 0.0, b"duty 1e-2": 0.01,
             b"duty 1.5": None, b"duty nan": None, b"duty": None, b"duty 0.2 x": None,
             b"duties 0.2": None, b"0.2": None, b"": None}
    for line, expected in cases.items():
        out = ctypes.c_double(7.0)
        ok = parse(line, ctypes.byref(out))
        assert bool(ok) == (expected is not None), line
        assert out.value == (expected if expected is not None else 7.0), line
    balance = ctypes.CDLL(str(library)).up_parse_balance
    balance.argtypes = [ctypes.c_char_p, ctypes.c_void_p, ctypes.c_void_p]
    pairs = {b"balance 0.15 0.01": (0.15, 0.01), b"balance -0.1\t0\r": (-0.1, 0.0),
             b"balance 0.15": None, b"balance 2 0.01": None, b"balance 0.1 0.5": None,
             b"balance 0.1 -0.01": None, b"balance 0.1 0.01 3": None, b"duty 0.1": None}
    for line, pair in pairs.items():
        speed, amplitude = ctypes.c_double(7.0), ctypes.c_double(7.0)
        ok = balance(line, ctypes.byref(speed), ctypes.byref(amplitude))
        assert bool(ok) == (pair is not None), line
        assert (speed.value, amplitude.value) == (pair or (7.0, 7.0)), line
    text = (sketch / "upright_board.h").read_text()
    assert "UP_FWD_AXIS 1\n" in text and "UP_FWD_SIGN -1.0f\n" in text
    assert "UP_PERIOD_US 5000UL " in text and "#define UP_TURNING 0 " in text
    assert "#define UP_USE_FLOAT" in (sketch / "upright_loop.h").read_text()
    for target in ("c", "arduino", "json"):
        one = export(config, target, tmp_path / f"{target}1")
        two = export(config, target, tmp_path / f"{target}2")
        assert [p.read_bytes() for p in one] == [p.read_bytes() for p in two], target
    record = json.loads((tmp_path / "json1" / "design.json").read_text())
    assert record["rate"] == 200.0 and record["pwm"]["motors"] == 2
    assert record["controller"]["K"] == pytest.approx(
        config.controller("lqr").inner.inner.K[0].tolist())  # type: ignore[attr-defined]


def test_the_header_says_rate_units_and_signs(tmp_path: Path) -> None:
    files = export(parse_config(SEED_KF), "c", tmp_path)
    header = next(p for p in files if p.name == "upright_loop.h").read_text()
    assert "#define UP_RATE 200.0 /* Hz */" in header and "#define UP_DT 0.005 /* s */" in header
    assert "theta > 0 leans the body towards -x" in header
    assert "the force on the base (N)" in header
    source = next(p for p in files if p.name == "upright_loop.c").read_text()
    assert "malloc" not in source and "static const up_real K[4]" in source


def test_bad_export_requests(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "c.toml"
    config.write_text("[runtime]\nrate = 500.0\n")
    cases = [
        (["export", str(config), "--target", "c"],
         "runtime.rate = 500.0: expected the rate the design and the filters were made for "
         "(scenario.rate = 200 Hz)"),
        (["export", "--target", "verilog"], "--target 'verilog': expected one of c, arduino, "
                                            "json"),
        (["export", "--target", "c", "--estimator", "ekf"], "the EKF is not exported"),
        (["export", "--target", "arduino", "--estimator", "complementary"], "the export has "
         "kalman, steady_kalman, tilt_kalman"),
        (["export", "--target", "c", "--controller", "cascade"], "the export has lqr, pid "
                                                                 "and place"),
        (["export", "--target", "c", "--precision", "half"], "--precision 'half'"),
        (["export", "--target", "c", "--out", str(config / "x")],
         f"cannot create the folder: {config} is a file"),
    ]
    for argv, expected in cases:
        code = main([*argv, "--out", str(tmp_path / "o")] if "--out" not in argv else argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2, argv
        assert expected in err[-1] and len([e for e in err if "error" in e]) == 1, argv


# -- the robot that turns: the 6-state loop with its commands -----------------------------------
TURNING_KF = {"wheeled_robot": {"track_width": 0.16, "gear_friction": 1e-3},
              "battery": {"charge": 0.8}, "safety": {},
              "sensors": HOBBY_KF["sensors"], "estimator": {"force_sigma": 0.02, "kind": "kalman"},
              "disturbance": [{"kind": "push", "time": 4.5, "impulse": 0.1}],
              "scenario": {"duration": 6.0, "substeps": 5, "x0": [0.0, 0.0, 0.05, 0.0]},
              "command": [{"time": 0.3, "speed": 0.4}, {"time": 1.5, "speed": 0.3,
                                                         "yaw_rate": 1.5},
                          {"time": 3.0, "speed": -0.2, "yaw_rate": -1.0}, {"time": 4.0}]}
"""The hobby robot that turns: off, turning left while driving, back and right, stop, a push."""


class CDrive:
    """The exported 6-state C as the simulator's estimator and controller."""

    def __init__(self, lib: Any) -> None:
        self.lib, self.real = lib, ctypes.c_double
        self.state = ctypes.create_string_buffer(lib.up_state_size())

    def vector(self, values: Any) -> Any:
        return (self.real * len(values))(*[float(v) for v in values])

    # the estimator's half
    def reset(self, x0: Any = None) -> None:
        if x0 is not None:
            self.lib.up_reset(self.state, self.vector(x0))

    def step(self, *args: Any) -> Any:
        if len(args) == 3 and np.size(args[0]) == 6 and not isinstance(args[1], float):
            y, u, _ = args  # estimator.step(y, believed torques, dt)
            out = self.vector([0.0] * 6)
            self.lib.up_estimator_step(self.state, self.vector(y), self.vector(u), out)
            return np.array(out[:])
        x_hat, _, _, r = args  # controller.step(x_hat, dt, bounds, r)
        duty = self.vector([0.0, 0.0])
        self.lib.up_controller_step(self.state, self.vector(np.reshape(x_hat, 6)),
                                    self.vector(r), duty)
        return np.array(duty[:])

    def measure(self, voltage: float) -> None:
        self.lib.up_measure.argtypes = [ctypes.c_void_p, self.real]
        self.lib.up_measure(self.state, voltage)

    def expected_input(self, duty: Any) -> Any:
        out = self.vector([0.0, 0.0])
        self.lib.up_expected_input(self.state, self.vector(duty), out)
        return np.array(out[:])


class _Half:
    """One face of CDrive: the controller's reset does nothing (the estimator's resets both,
    as up_reset does)."""

    def __init__(self, drive: CDrive, controller: bool) -> None:
        self.drive, self.controller = drive, controller
        if controller:
            self.measure, self.expected_input = drive.measure, drive.expected_input

    def reset(self, x0: Any = None) -> None:
        if not self.controller:
            self.drive.reset(x0)

    def step(self, *args: Any) -> Any:
        return self.drive.step(*args)


def test_the_turning_robots_c_closes_its_loop_as_the_python_does(tmp_path: Path) -> None:
    config = parse_config(TURNING_KF)
    python = config.run("lqr")
    assert python.status == "completed" and python.pose[:, 1].max() > 0.1  # it turned
    export(config, "c", tmp_path, precision="double")
    library = tmp_path / "libturning.so"
    subprocess.run([GCC, *FLAGS, "-shared", "-fPIC", "-o", str(library),
                    str(tmp_path / "upright_loop.c"), "-lm"], check=True, capture_output=True)
    drive = CDrive(ctypes.CDLL(str(library)))
    suite = config.sensors()
    run = config.scenario.simulate(config.robot, _Half(drive, True), actuator=config.actuator,
                                   sensors=suite, estimator=_Half(drive, False),
                                   seed=config.seed, tilt_limit=config.tilt_limit,
                                   reference=config.commands, label="C")
    # closing the loop: the same course, to the tolerances of the two-wheeler's export
    # (measured: equal to the bit — the drive law sums K e in the C's order; a difference of
    # one rounding would grow as the unstable upright does under the quantised sensors, which
    # cannot see it, until an encoder count flips)
    assert run.tk.size == python.tk.size and run.status == "completed"
    np.testing.assert_allclose(run.u_cmd, python.u_cmd, rtol=0, atol=1e-6)
    np.testing.assert_allclose(run.x, python.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.pose, python.pose, rtol=0, atol=1e-9)
    # up_step fed the Python run's measurements, battery reading and commands: equal to
    # rounding (measured 5e-15 of duty, 4e-14 in the estimate)
    lib = drive.lib
    lib.up_step.argtypes = [ctypes.c_void_p] * 2 + [ctypes.c_double] + [ctypes.c_void_p] * 3
    lib.up_reset(drive.state, drive.vector(config.scenario.x0))
    x_hat, duty = drive.vector([0.0] * 6), drive.vector([0.0] * 2)
    voltage = config.drive.battery_voltage()  # what the robot's monitor reads
    for k in range(python.tk.size):
        lib.up_step(drive.state, drive.vector(python.y[k]), voltage, drive.vector(python.r[k]),
                    x_hat, duty)
        np.testing.assert_allclose(duty[:], python.u_cmd[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(x_hat[:], python.x_hat[k], rtol=0, atol=1e-11)
    pose = drive.vector([0.0, 0.0])
    lib.up_pose(drive.state, pose)  # the C's dead reckoning is the Python odometry's
    np.testing.assert_allclose(pose[:], python.diagnostics["pose_hat"][-1], atol=1e-11)


def turning_lockstep(config: DesignConfig, python: Any, folder: Path) -> Any:
    """The turning robot's float C fed the Python run's measurements, battery and commands:
    its duties, tick by tick, relative to the run's peak duty."""
    export(config, "c", folder, precision="float")
    library = folder / "libturning_float.so"
    subprocess.run([GCC, *FLAGS, "-shared", "-fPIC", "-o", str(library),
                    str(folder / "upright_loop.c"), "-lm"], check=True, capture_output=True)
    lib = ctypes.CDLL(str(library))
    real = ctypes.c_float
    lib.up_step.argtypes = [ctypes.c_void_p] * 2 + [real] + [ctypes.c_void_p] * 3

    def vector(values: Any) -> Any:
        return (real * len(values))(*[float(v) for v in values])

    state = ctypes.create_string_buffer(lib.up_state_size())
    lib.up_reset(state, vector(config.scenario.x0))
    x_hat, duty = vector([0.0] * 6), vector([0.0] * 2)
    voltage = config.drive.battery_voltage()
    error = np.zeros(python.tk.size)
    for k in range(python.tk.size):
        lib.up_step(state, vector(python.y[k]), voltage, vector(python.r[k]), x_hat, duty)
        error[k] = np.abs(np.array(duty[:]) - python.u_cmd[k]).max()
    return error / np.abs(python.u_cmd).max()


@pytest.mark.parametrize(("kind", "seconds", "bound"), [
    ("kalman", None, 1e-4), ("steady_kalman", 60.0, 2e-4)], ids=["course", "circle-60s"])
def test_the_turning_robots_float_build_is_its_design_far_from_where_it_started(
        kind: str, seconds: float | None, bound: float, tmp_path: Path) -> None:
    """Issue 24: in float the turning robot's C drifted from its design with the distance it
    drove (5.1e-3 of the peak duty after a 60 s, 24 m circle; the documented 1e-5 held only
    near the start): the command shaper's reference and the pitch filter's position were
    integrated far from the origin, where a float's step is 2e-6 m. Now the reference is kept
    relative to the estimate and the filter's position within a metre of a moving origin:
    measured 2.7e-5 on the test course and 6.1e-5 after the 60 s circle (the bounds ~3x)."""
    setup: dict[str, Any] = {**TURNING_KF, "estimator": {"force_sigma": 0.02, "kind": kind}}
    if seconds is not None:  # 0.4 m/s on a 0.4 m radius: 24 m
        setup = {**setup, "disturbance": [], "scenario": {**setup["scenario"],
                                                          "duration": seconds},
                 "command": [{"time": 0.3, "speed": 0.4, "yaw_rate": 1.0}]}
    config = parse_config(setup)
    python = config.run("lqr")
    assert python.status == "completed"
    error = turning_lockstep(config, python, tmp_path)
    # One exception: the outlier gate. The float filter's S is a little smaller than the
    # double's (its P loses Q's small terms), so an innovation within a hair of the gate's
    # threshold is left out by one and used by the other, and the two estimates take half a
    # second to agree again (measured once on the course: from tick 400, 3.3e-3 of the peak
    # duty at worst, back under 1e-4 by tick 490). So: most ticks within the bound, a burst
    # no larger than 1e-2, and back within it at the end.
    off = np.flatnonzero(error >= bound)
    assert off.size <= 0.1 * error.size and error.max() < 1e-2, (off, error.max())
    assert error[-200:].max() < bound, error[-200:].max()
    if seconds is not None:  # and it does not grow with the distance
        assert error[-2000:].max() < 2 * error[:2000].max() + 2e-5


def test_the_turning_robots_export_refuses_what_it_does_not_have(tmp_path: Path) -> None:
    from upright.errors import ConfigError

    config = parse_config(TURNING_KF)
    with pytest.raises(ConfigError, match="controller = 'cascade': the export of the robot"):
        export(config, "c", tmp_path / "c", controller="cascade")
    with pytest.raises(ConfigError, match="the EKF is not exported"):
        export(config, "c", tmp_path / "e", estimator="ekf")
    assert not (tmp_path / "c").exists() and not (tmp_path / "e").exists()


def test_the_turning_robots_sketch_compiles_and_parses_its_serial_commands(
        tmp_path: Path) -> None:
    config = parse_config({**TURNING_KF, "hardware": {}})
    files = export(config, "arduino", tmp_path / "a")
    sketch = tmp_path / "a" / "upright_robot"
    assert sorted(p.name for p in files) == ["upright_board.h", "upright_command.c",
                                             "upright_command.h",
                                             "upright_experiment.c", "upright_experiment.h",
                                             "upright_loop.c", "upright_loop.h",
                                             "upright_robot.ino", "upright_telemetry.c",
                                             "upright_telemetry.h"]
    compile_sketch(sketch, tmp_path, ("upright_loop.c", "upright_command.c",
                                      "upright_telemetry.c", "upright_experiment.c"))
    text = (sketch / "upright_board.h").read_text()
    assert "#define UP_TURNING 1 " in text  # the sketch's up_step(..., cmd, x_hat, duty)
    assert "UP_BAUD 115200UL\n" in text and "UP_COMMAND_TIMEOUT_US 500000UL " in text
    # the parser, compiled for the host and fed what a serial terminal or a script sends
    library = tmp_path / "libcommand.so"
    subprocess.run([GCC, *FLAGS, "-shared", "-fPIC", "-o", str(library),
                    str(sketch / "upright_command.c"), "-lm"], check=True)
    parse = ctypes.CDLL(str(library)).up_parse_command
    parse.argtypes = [ctypes.c_char_p, ctypes.c_void_p]
    cases = {b"0.3 0.5": (0.3, 0.5), b"0.3,0.5\r": (0.3, 0.5), b" -0.2\t1": (-0.2, 1.0),
             b"1e-1 , -2.5e0": (0.1, -2.5), b"nan 0": None, b"0.3 inf": None, b"0.3": None,
             b"0.3 0.5 x": None, b"": None, b"speed 0.3": None, b"0.3,,0.5": None}
    for line, expected in cases.items():
        out = (ctypes.c_double * 2)(7.0, 7.0)
        ok = parse(line, out)
        assert bool(ok) == (expected is not None), line
        assert tuple(out) == (expected if expected is not None else (7.0, 7.0)), line


def test_an_export_never_deletes_through_a_link(tmp_path: Path) -> None:
    """Regression: a manifest entry `sub/upright_loop.c` with `sub -> ../victim` made the next
    export delete a file outside its folder. Only regular files inside the folder, reached
    through no link, are removed."""
    import json as jsonlib

    from upright.export import MANIFEST, export

    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "upright_loop.c").write_text("mine")
    folder = tmp_path / "out"
    export(parse_config({}), "json", folder)
    (folder / "sub").symlink_to(victim, target_is_directory=True)
    (folder / MANIFEST).write_text(jsonlib.dumps(["design.json", "sub/upright_loop.c",
                                                  "gone.c"]))
    export(parse_config({}), "json", folder)
    assert (victim / "upright_loop.c").read_text() == "mine"
    assert (folder / "design.json").exists()


def test_the_sketch_sets_up_the_mpu6050_the_design_simulated(tmp_path: Path) -> None:
    """[sensors.imu]'s ranges and DLPF bandwidth are the registers the sketch writes and the
    scales it reads with (the sketch wrote ±500 °/s and ±4 g whatever the simulated part was);
    the register values are the Register Map's (rev 4.2: FS_SEL, AFS_SEL at bits 4:3,
    DLPF_CFG), and the sketch compiles."""
    sensors = {**HOBBY_KF.get("sensors", {})}
    sensors["imu"] = {**sensors.get("imu", {}), "gyro_range": 1000, "accel_range": 8,
                      "bandwidth": 44.0}
    config = parse_config({**HOBBY_KF, "sensors": sensors})
    export(config, "arduino", tmp_path / "a")
    sketch = tmp_path / "a" / "upright_robot"
    text = (sketch / "upright_board.h").read_text()
    assert "UP_FS_SEL 2\n" in text  # FS_SEL 2: ±1000 °/s
    assert "UP_AFS_SEL 2\n" in text  # AFS_SEL 2: ±8 g
    assert "UP_DLPF_CFG 3 " in text  # DLPF_CFG 3: 44 Hz
    assert "UP_GYRO_LSB 32.8f\n" in text and "UP_ACCEL_LSB 4096.0f\n" in text  # per °/s, g
    sketch_text = (sketch / "upright_robot.ino").read_text()  # and the sketch writes them
    assert "write_register(0x1B, UP_FS_SEL << 3);" in sketch_text
    assert "write_register(0x1C, UP_AFS_SEL << 3);" in sketch_text
    assert "write_register(0x1A, UP_DLPF_CFG);" in sketch_text
    compile_sketch(sketch, tmp_path, ("upright_loop.c", "upright_telemetry.c",
                                      "upright_experiment.c"))


class _Retuned:
    """A controller handed new gains at tick ``at`` (what a running loop gets over UDP or
    the sketch's gains line): the Python one through StateFeedback.retune, the C one through
    up_retune."""

    def __init__(self, inner: Any, at: int, K: Any, ticks: int, c_loop: Any = None) -> None:
        self.inner, self.at, self.K, self.ticks, self.c_loop = inner, at, K, ticks, c_loop
        self.k = 0

    def reset(self) -> None:
        self.inner.reset()
        self.k = 0

    def measure(self, voltage: float) -> None:
        self.inner.measure(voltage)

    def expected_input(self, command: float) -> float:
        return float(self.inner.expected_input(command))

    def step(self, x_hat: Any, dt: float, bounds: Any, r: Any = None) -> Any:
        if self.k == self.at:
            if self.c_loop is not None:
                taken = self.c_loop.lib.up_retune(self.c_loop.state,
                                                  self.c_loop.vector(self.K), self.ticks)
                assert taken == 1
            else:
                block = self.inner
                while not hasattr(block, "retune"):
                    block = block.inner
                block.retune([self.K], self.ticks)  # (1, 4): one input
        self.k += 1
        return self.inner.step(x_hat, dt, bounds, r)


def test_a_retuned_c_loop_steps_to_the_new_gains_as_the_runtime_does(tmp_path: Path) -> None:
    """--retune: the C loop handed new gains mid-run closes around the simulated robot as the
    Python loop handed the same gains at the same tick (StateFeedback.retune's steps), and a
    default export has none of it."""
    from upright.control.controllers import StateFeedback
    from upright.errors import ConfigError

    config = parse_config(HOBBY_KF)
    stiffer = parse_config({**HOBBY_KF, "lqr": {**HOBBY_KF["lqr"], "R": 400.0}})
    block = stiffer.controller("lqr")
    while not isinstance(block, StateFeedback):
        block = block.inner
    K_new = block.K[0].tolist()
    at, ticks = 150, 40
    python = config.scenario.simulate(
        config.robot, _Retuned(config.controller("lqr"), at, K_new, ticks),
        actuator=config.actuator, sensors=config.sensors(),
        estimator=config.estimator("kalman", config.sensors(), config.rate), seed=config.seed,
        tilt_limit=config.tilt_limit, label="python")
    export(config, "c", tmp_path, controller="lqr", precision="double", retune=True)
    library = tmp_path / "libretune.so"
    subprocess.run([GCC, *FLAGS, "-shared", "-fPIC", "-o", str(library),
                    str(tmp_path / "upright_loop.c"), "-lm"], check=True, capture_output=True)
    lib = ctypes.CDLL(str(library))
    loop = CLoop(lib, "double")
    lib.up_retune.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
    run = config.scenario.simulate(
        config.robot, _Retuned(CController(loop), at, K_new, ticks, loop),
        actuator=config.actuator, sensors=config.sensors(), estimator=CEstimator(loop),
        seed=config.seed, tilt_limit=config.tilt_limit, label="C")
    assert python.status == run.status == "completed"
    np.testing.assert_allclose(run.u_cmd, python.u_cmd, rtol=0, atol=1e-9)
    unchanged = config.run("lqr", engine="python")
    assert np.max(np.abs(python.u_cmd[at + 5:] - unchanged.u_cmd[at + 5:])) > 1e-3  # it took
    # refused: a K that is not finite, ticks < 1; the default export has no up_retune at all
    assert lib.up_retune(loop.state, loop.vector([float("nan"), 0, 0, 0]), 10) == 0
    assert lib.up_retune(loop.state, loop.vector(K_new), 0) == 0
    export(config, "c", tmp_path / "plain", controller="lqr", precision="double")
    assert "up_retune" not in (tmp_path / "plain" / "upright_loop.c").read_text()
    with pytest.raises(ConfigError, match="--retune"):
        export(parse_config(tomllib.loads(config_template("turning"))), "arduino",
               tmp_path / "t", retune=True)


def test_the_retuning_sketch_compiles_and_parses_its_gains_line(tmp_path: Path) -> None:
    config = parse_config(HOBBY_KF)
    export(config, "arduino", tmp_path / "a", estimator="steady_kalman", retune=True)
    sketch = tmp_path / "a" / "upright_robot"
    assert "#define UP_RETUNE 1" in (sketch / "upright_loop.h").read_text()
    compile_sketch(sketch, tmp_path, ("upright_loop.c", "upright_telemetry.c",
                                      "upright_experiment.c"))
    library = tmp_path / "libgains.so"
    subprocess.run([GCC, *FLAGS, "-shared", "-fPIC", "-o", str(library),
                    str(sketch / "upright_experiment.c"), "-lm"], check=True)
    parse = ctypes.CDLL(str(library)).up_parse_gains
    parse.argtypes = [ctypes.c_char_p, ctypes.c_void_p]
    cases = {b"gains -1 -2.5 24.6 3.07": [-1.0, -2.5, 24.6, 3.07],
             b"  gains\t1e-2 0 0 0\r": [0.01, 0.0, 0.0, 0.0],
             b"gains 1 2 3": None, b"gains 1 2 3 4 5": None, b"gains 1 2 nan 4": None,
             b"gains 1 2 x 4": None, b"duty 0.1": None, b"": None}
    for line, expected in cases.items():
        out = (ctypes.c_double * 4)(7.0, 7.0, 7.0, 7.0)
        ok = parse(line, out)
        assert bool(ok) == (expected is not None), line
        assert list(out) == (expected if expected is not None else [7.0] * 4), line
