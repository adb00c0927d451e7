"""Driving the turning robot through the runtime: a command script drives a square; UDP
datagrams through a real socket and keystrokes through a pseudo-terminal do the same; a
command timeout brings the robot to a stop, balancing."""

from __future__ import annotations

import math
import os
import pty
import socket
import termios
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from upright import ParameterError, Saturation, simulate
from upright.control.drive import DriveController
from upright.runtime import RealClock, Runtime, SimulatedBackend, VirtualClock, Watchdog
from upright.runtime.commands import (
    KeyboardCommands,
    ScriptCommands,
    UdpCommands,
    parse_command,
)

from .conftest import TURNING as ROBOT

RATE = 200.0


def runtime(reference: Any, duration: float, clock: Any = None) -> Any:
    backend = SimulatedBackend(ROBOT, None, x0=np.zeros(6), rate=RATE, duration=duration,
                               substeps=5, actuator=Saturation(0.5))
    loop = Runtime(backend, None, DriveController(ROBOT), rate=RATE,
                   clock=clock or VirtualClock(), reference=reference,
                   watchdog=Watchdog(max_late=1e4))
    run = loop.run(duration)
    return run, backend


def heading_error(psi: float) -> float:
    return abs(math.remainder(psi, 2 * math.pi))


def test_a_script_drives_a_square_and_comes_back_to_the_start() -> None:
    square = ScriptCommands.square(side=1.0, speed=0.3)
    duration = math.ceil((square.duration + 2.0) * RATE) / RATE
    run, backend = runtime(square, duration)
    assert run.status == "completed"
    x = backend.state
    X, Y = backend.pose[0]
    # the true pose: back within 5 cm and 3° of where it started, facing the same way
    assert math.hypot(X, Y) < 0.05 and heading_error(x[4]) < math.radians(3)
    assert abs(x[1]) < 0.01 and abs(x[2]) < 0.01  # stopped, upright
    # and it went round: the far corner is a metre out on each axis
    sim = simulate(ROBOT, DriveController(ROBOT), x0=np.zeros(6), duration=duration,
                   substeps=5, actuator=Saturation(0.5), reference=square, record="ticks")
    assert sim.pose[:, 0].max() > 0.95 and sim.pose[:, 1].max() > 0.95
    np.testing.assert_array_equal(sim.pose[-1], backend.pose[0])  # the runtime = simulate


class Sender:
    """Sends, at the run's (virtual) time t, the datagrams a schedule gives for t, through a
    real socket to the source, then asks the source: a phone app that keeps time with the
    run."""

    def __init__(self, source: Any, schedule: Callable[[float], bytes | None]) -> None:
        self.source, self.schedule = source, schedule
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def close(self) -> None:
        self.out.close()

    def __call__(self, t: float) -> Any:
        data = self.schedule(t)
        if data is not None:
            self.out.sendto(data, ("127.0.0.1", self.source.port))
        return self.source(t)


def test_udp_packets_drive_the_square_and_silence_stops_it_balancing() -> None:
    square = ScriptCommands.square(side=1.0, speed=0.3)
    udp = UdpCommands(0, timeout=0.5)
    sent_until = square.duration + 0.5

    def schedule(t: float) -> bytes | None:
        k = round(t * RATE)
        if t > sent_until or k % 10:  # a packet every 50 ms, then silence
            return b"not json" if k == 7 else None
        v, w = square(t)
        return f'{{"speed": {v}, "yaw_rate": {w}}}'.encode()

    duration = math.ceil((square.duration + 3.0) * RATE) / RATE
    sender = Sender(udp, schedule)
    try:
        run, backend = runtime(sender, duration)
    finally:
        sender.close()
        udp.close()
    x, (X, Y) = backend.state, backend.pose[0]
    assert run.status == "completed" and udp.rejected == 1 and udp.received > 400
    assert math.hypot(X, Y) < 0.05 and heading_error(x[4]) < math.radians(3)
    assert udp.timed_out and abs(x[1]) < 0.01 and abs(x[2]) < 0.01


def test_udp_in_real_time_from_another_thread_then_the_timeout() -> None:
    udp = UdpCommands(0, timeout=0.3)
    stop = threading.Event()

    def send() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
            t0 = time.monotonic()
            while not stop.is_set() and time.monotonic() - t0 < 0.6:
                out.sendto(b'{"speed": 0.2, "yaw_rate": 0.0}', ("127.0.0.1", udp.port))
                time.sleep(0.02)

    sender = threading.Thread(target=send)
    sender.start()
    try:
        run, _ = runtime(udp, 2.0, clock=RealClock())
    finally:
        stop.set()
        sender.join()
        udp.close()
    v = run.x_true[:, 1]
    assert run.status == "completed" and udp.received > 10
    assert v.max() > 0.1  # it drove while the packets came
    assert udp.timed_out and abs(v[-1]) < 0.05 and abs(run.x_true[-1, 2]) < 0.05


def test_keystrokes_through_a_pseudo_terminal_drive_it_and_stop_it() -> None:
    master, slave = pty.openpty()
    before = termios.tcgetattr(slave)
    keys = KeyboardCommands(slave, speed_step=0.1, yaw_step=0.5, timeout=1.5)
    assert termios.tcgetattr(slave)[3] & termios.ICANON == 0  # cbreak: keys as typed
    typed = {0.2: b"\x1b[A\x1b[A\x1b[A", 1.2: b"\x1b[D", 1.6: b"x", 2.0: b"\x1b[C",
             2.4: b" ", 2.6: b"\x1b[A"}  # 0.3 m/s, turn left, a stray key, straight, stop…

    def reference(t: float) -> Any:
        for at, data in typed.items():
            if round(at * RATE) == round(t * RATE):
                os.write(master, data)
        return keys(t)

    commands = []

    def logged(t: float) -> Any:
        commands.append(reference(t))
        return commands[-1]

    try:
        run, _ = runtime(logged, 6.0)
    finally:
        keys.close()
        restored = termios.tcgetattr(slave)
        os.close(master)
        os.close(slave)
    assert restored[3] == before[3]  # the terminal given back as it was
    at = {t: commands[round(t * RATE)] for t in (1.0, 1.4, 2.2, 2.5, 3.0, 4.0, 4.2)}
    assert at[1.0] == (0.3, 0.0) and at[1.4] == (0.3, 0.5) and at[2.2] == (0.3, 0.0)
    assert at[2.5] == (0.0, 0.0) and at[3.0] == at[4.0] == (0.1, 0.0)
    assert at[4.2] == (0.0, 0.0) and keys.timed_out  # 1.5 s after the last key
    assert keys.rejected == 1 and run.status == "completed"
    assert abs(run.x_true[-1, 2]) < 0.02  # balancing throughout


@pytest.mark.parametrize(("data", "parsed"), [
    (b'{"speed": 0.3, "yaw_rate": -1}', (0.3, -1.0)),
    (b'{"speed": 0.3}', None), (b'{"speed": NaN, "yaw_rate": 0}', None),
    (b'{"speed": "fast", "yaw_rate": 0}', None), (b"\xff\xfe", None), (b"[1, 2]", None),
    (b'{"speed": 1e999, "yaw_rate": 0}', None),
    # regressions: what escaped into the tick and ended the run, or passed as a command
    (b"[" * 4000, None),  # RecursionError
    (b'{"speed": 1' + b"0" * 400 + b', "yaw_rate": 0}', None),  # OverflowError as a float
    (b'{"speed": true, "yaw_rate": 0}', None), (b'{"speed": "0.3", "yaw_rate": 0}', None),
    (b'{"speed": 0.3, "yaw_rate": false}', None), (b'{"speed": null, "yaw_rate": 0}', None),
    (b'{"speed": 1, "yaw_rate": 0}', (1.0, 0.0)),
])
def test_a_datagram_is_a_command_or_nothing(data: bytes, parsed: Any) -> None:
    assert parse_command(data) == parsed


def test_bad_sources_name_the_argument() -> None:
    with pytest.raises(ParameterError, match=r"^rows = .*: expected times >= 0, increasing"):
        ScriptCommands([[1.0, 0.1, 0.0], [0.5, 0.0, 0.0]])
    with pytest.raises(ParameterError, match=r"^port = 70000: expected a UDP port"):
        UdpCommands(70000)
    with pytest.raises(ParameterError, match=r"^timeout = 0.0: expected"):
        UdpCommands(0, timeout=0.0)
    taken = UdpCommands(0)
    try:
        with pytest.raises(ParameterError, match=rf"^port = {taken.port}: expected a port this"):
            UdpCommands(taken.port)
    finally:
        taken.close()


class Logged:
    """The odometry, remembering its pose estimate at each tick."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.poses = inner, []
        self.channels = inner.channels

    def reset(self, x0: Any) -> None:
        self.inner.reset(x0)
        self.poses = []

    def step(self, y: Any, u: float, dt: float) -> Any:
        x_hat = self.inner.step(y, u, dt)
        self.poses.append(self.inner.pose.copy())
        return x_hat


@pytest.mark.parametrize(("seed", "motors"), [(7, False), (9, True)])
def test_through_its_sensors_the_square_closes_and_the_odometry_knows_where_it_is(
        seed: int, motors: bool) -> None:
    # the hobby robot's MPU-6050 and 48-count encoders, an EKF on the pitch (it learns the
    # gyro's bias), the heading from the wheels and the yaw gyro; with ``motors``, through the
    # PWM mapper to two 25D gearmotors on the 3S battery (their 0.09 N·m of Coulomb friction
    # makes the last turn overshoot 4° and settle in about 5 s)
    from upright.actuate.motors import MotorDrive
    from upright.actuate.pwm import PwmMapper, damped_model
    from upright.estimate.odometry import Odometry
    from upright.presets import HOBBY, TURNING_Q, TURNING_R
    from upright.sense.turning import TurningSensors

    sensors = TurningSensors(imu=HOBBY.imu, encoder=HOBBY.encoder, half_track=ROBOT.half_track)
    pitch = None
    if motors:  # the pitch filter models the motors' damping, as the design does
        from dataclasses import replace

        from upright import ExtendedKalmanFilter, RobotFilterModel, noise_covariances
        from upright.actuate.pwm import damping

        modelled = replace(ROBOT.planar, gear_friction=ROBOT.planar.gear_friction
                           + damping(HOBBY.motor, 2))
        Qn, Rn = noise_covariances(sensors.planar, modelled, RATE)
        pitch = ExtendedKalmanFilter(RobotFilterModel(modelled, sensors.planar), Qn, Rn,
                                     channels=sensors.planar.channels)
    odometry = Logged(Odometry(sensors, ROBOT, RATE, pitch=pitch))
    square = ScriptCommands.square(side=1.0, speed=0.3)
    duration = math.ceil((square.duration + (6.0 if motors else 2.0)) * RATE) / RATE
    controller: Any = DriveController(ROBOT)
    actuator: Any = Saturation(0.5)
    if motors:
        damped = damped_model(ROBOT, HOBBY.motor, 2)  # designed with the motors' damping
        controller = PwmMapper(DriveController(ROBOT, TURNING_Q, TURNING_R, model=damped),
                               HOBBY.motor, HOBBY.battery.open_circuit,
                               ROBOT.wheel_radius, motors=2, half_track=ROBOT.half_track)
        actuator = MotorDrive(HOBBY.motor, HOBBY.battery, ROBOT.wheel_radius, motors=2)
    run = simulate(ROBOT, controller, x0=np.zeros(6), duration=duration, substeps=5,
                   actuator=actuator, reference=square, record="ticks", sensors=sensors,
                   estimator=odometry, seed=seed)
    assert run.status == "completed" and run.y.shape[1] == 6
    X, Y = run.pose[-1]
    assert math.hypot(X, Y) < 0.05 and heading_error(run.x[-1, 4]) < math.radians(3)
    estimated = np.array(odometry.poses)  # at t_1 … t_N−1 (t_0 is x0's, not estimated)
    true = run.pose[1:len(estimated) + 1]  # the tick record: pose[k] is at t_k
    assert np.hypot(*(estimated - true).T).max() < 0.05
    assert np.abs(run.x_hat[:, 2] - run.x[:-1, 2]).max() < math.radians(0.5)


def test_the_runtime_with_the_sensors_is_the_simulator_to_the_bit() -> None:
    from upright.estimate.odometry import Odometry
    from upright.presets import HOBBY
    from upright.sense.turning import TurningSensors

    sensors = TurningSensors(imu=HOBBY.imu, encoder=HOBBY.encoder, half_track=ROBOT.half_track)
    command = ScriptCommands([[0.0, 0.0, 0.0], [0.2, 0.3, 0.0], [1.5, 0.3, 1.0], [3.0, 0.0, 0.0]])
    backend = SimulatedBackend(ROBOT, sensors, x0=np.zeros(6), rate=RATE, duration=4.0,
                               substeps=5, actuator=Saturation(0.5), seed=3)
    run = Runtime(backend, Odometry(sensors, ROBOT, RATE), DriveController(ROBOT), rate=RATE,
                  clock=VirtualClock(), reference=command).run(4.0)
    sim = simulate(ROBOT, DriveController(ROBOT), x0=np.zeros(6), duration=4.0, substeps=5,
                   actuator=Saturation(0.5), reference=command, sensors=sensors,
                   estimator=Odometry(sensors, ROBOT, RATE), seed=3, record="ticks")
    assert run.status == "completed"
    np.testing.assert_array_equal(run.y, sim.y)
    np.testing.assert_array_equal(run.x_hat, sim.x_hat)
    np.testing.assert_array_equal(run.u_cmd, sim.u_cmd)
    np.testing.assert_array_equal(backend.pose[0], sim.pose[-1])


@pytest.mark.parametrize("faults", [
    {"dropouts": {"gyro_z": [(3.0, 3.6)], "encoder_right": [(5.0, 5.3)]}},
    {"stuck": {"gyro_z": [(2.5, 3.0)]}, "outliers": {"encoder_left": [(4.0, 9.0)]}},
])
def test_the_odometry_drives_through_a_silent_or_stuck_channel(faults: Any) -> None:
    # a turn at 1 rad/s while the yaw gyro is silent (or stuck), a wheel's encoder silent (or
    # one wild sample of 9 rad): the heading comes from what is left, the run never stops
    from upright.estimate.odometry import Odometry
    from upright.presets import HOBBY
    from upright.sense.turning import TurningSensors

    sensors = TurningSensors(imu=HOBBY.imu, encoder=HOBBY.encoder,
                             half_track=ROBOT.half_track, **faults)
    command = ScriptCommands([[0.0, 0.0, 0.0], [0.5, 0.3, 0.0], [2.0, 0.3, 1.0],
                              [4.0, 0.3, 0.0], [6.0, 0.0, 0.0]])
    run = simulate(ROBOT, DriveController(ROBOT), x0=np.zeros(6), duration=7.0, substeps=5,
                   actuator=Saturation(0.5), reference=command, sensors=sensors,
                   estimator=Odometry(sensors, ROBOT, RATE), seed=5, record="ticks")
    assert run.status == "completed" and np.isfinite(run.x_hat).all()
    channels = sensors.channels
    for name, spans in faults.get("dropouts", {}).items():
        t0, t1 = spans[0]
        silent = (run.tk >= t0) & (run.tk < t1)
        assert np.isnan(run.y[silent, channels.index(name)]).all()  # the fault was there
    truth = run.diagnostics["x_true"]
    assert np.abs(run.x_hat[:, 4] - truth[:, 4]).max() < math.radians(3)
    assert abs(run.x[-1, 4] - 2.0) < 0.1  # turned 2 rad as told
    pose_hat = run.diagnostics["pose_hat"]
    assert np.hypot(*(pose_hat[-1] - run.pose[-1])) < 0.05


def test_a_fault_on_a_channel_the_turning_sensors_lack_is_refused() -> None:
    from upright.presets import HOBBY
    from upright.sense.turning import TurningSensors

    with pytest.raises(ParameterError, match="fault channel = 'encoder'"):
        TurningSensors(imu=HOBBY.imu, encoder=HOBBY.encoder, half_track=0.08,
                       dropouts={"encoder": [(1.0, 2.0)]})


def test_every_valid_datagram_is_counted_and_none_stops_the_source() -> None:
    """Three valid datagrams and two hostile ones before one tick: received counts the three
    (it counted ticks), rejected the two, the newest is the command."""
    import socket as sockets

    source = UdpCommands(0)
    try:
        sender = sockets.socket(sockets.AF_INET, sockets.SOCK_DGRAM)
        for data in (b'{"speed": 0.1, "yaw_rate": 0}', b"[" * 4000,
                     b'{"speed": 0.2, "yaw_rate": 0}', b'{"speed": 1' + b"0" * 400 + b"}",
                     b'{"speed": 0.3, "yaw_rate": 0.5}'):
            sender.sendto(data, ("127.0.0.1", source.port))
        sender.close()
        import time

        deadline = time.monotonic() + 2.0
        command = source(0.0)
        while source.received + source.rejected < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
            command = source(0.01)
        assert command == (0.3, 0.5)
        assert (source.received, source.rejected) == (3, 2)
    finally:
        source.close()


def test_teleop_gives_the_terminal_back_blocking_as_it_was() -> None:
    """Regression: --teleop left the terminal's file non-blocking after it exited (a shell then
    reads EAGAIN). On a pseudo-terminal: cbreak and non-blocking while it runs, both undone by
    close."""
    import os
    import pty
    import termios

    leader, follower = pty.openpty()
    try:
        before = termios.tcgetattr(follower)
        assert os.get_blocking(follower)
        keys = KeyboardCommands(follower)
        assert not os.get_blocking(follower)
        keys.close()
        assert os.get_blocking(follower)
        assert termios.tcgetattr(follower) == before
    finally:
        os.close(leader)
        os.close(follower)


def test_the_status_line_counts_the_dead_mans_handle_down() -> None:
    from upright.app.live import status_line

    keys = UdpCommands(0, timeout=2.0)
    try:
        x_hat = np.array([0.0, 0.25, math.radians(-1.5), 0.0, 0.0, 0.0])
        first = status_line(0.5, x_hat, 11.9, keys, "datagram")
        assert "waiting for the first datagram" in first and "command +0.00 m/s" in first
        keys._fresh(1.0, (0.3, -0.5))
        line = status_line(1.5, x_hat, 11.9, keys, "datagram")
        assert "command +0.30 m/s -0.50 rad/s" in line
        assert "speed +0.25 m/s" in line and "tilt -1.5°" in line and "battery 11.9 V" in line
        assert "stops in 1.5 s without a datagram" in line
        keys._fresh(3.5, None)  # 2.5 s after the last one: past the 2 s timeout
        late = status_line(3.5, x_hat, None, keys, "datagram")
        assert "no datagram for 2 s: stopped" in late and "command 0 (stopped)" in late
        assert "battery" not in late  # no reading, no number
    finally:
        keys.close()
