"""The design record an export is generated from: every number the exported loop needs, taken
from the same objects the simulator and the runtime run (no second design)."""

from __future__ import annotations

import math
from typing import Any

from upright.actuate.pwm import PwmMapper
from upright.actuate.safety import Safety
from upright.config.build import DesignConfig
from upright.config.controllers import names as controller_names
from upright.config.estimators import names
from upright.control.controllers import PID, StateFeedback
from upright.errors import ConfigError
from upright.estimate.filters import TiltKalman
from upright.estimate.kalman import KalmanFilter, SteadyStateKalman

__all__ = ["ESTIMATORS", "design_record"]

ESTIMATORS = names(exported=True)


def design_record(config: DesignConfig, controller: str = "lqr",
                  estimator: str | None = None) -> dict[str, Any]:
    """The record of ``controller`` and ``estimator`` of this config, at its rate."""
    assert config.tables is not None and config.scenario is not None
    rate = config.rate
    dt = 1.0 / rate
    kind = estimator or config.tables.estimator.kind
    if estimator is None and kind == "ekf":
        kind = "kalman"  # the EKF's linearisation about upright: what a microcontroller runs
    if kind not in ESTIMATORS:
        raise ConfigError(f"estimator = {kind!r}: the export has {', '.join(ESTIMATORS)} "
                          f"(the EKF is not exported); choose one with --estimator")
    if config.turning:
        return _drive_record(config, controller, kind, rate)
    suite = config.sensors(default=True)
    assert suite is not None and suite.imu is not None
    enc = suite.encoder
    record: dict[str, Any] = {
        "format": "upright-design-1", "rate": rate, "dt": dt, "controller_name": controller,
        "robot": type(config.robot).__name__, "channels": list(suite.channels),
        "x0": [float(v) for v in config.scenario.x0],
        "encoder": None if enc is None else {"mount": enc.mount,
                                             "wheel_radius": enc.wheel_radius},
    }
    law = config.controller(controller)
    safety = law if isinstance(law, Safety) else None
    inner = safety.inner if safety is not None else law
    mapper = inner if isinstance(inner, PwmMapper) else None
    core = mapper.inner if mapper is not None else inner
    bounds = (config.actuator.bounds(1) if config.actuator is not None else None)
    record["bounds"] = ([float(bounds.lower[0]), float(bounds.upper[0])] if bounds is not None
                        else [-math.inf, math.inf])
    record["controller"] = _controller(controller, core)
    record["estimator"] = _estimator(kind, config.estimator(kind, suite, rate))
    record["pwm"] = None if mapper is None else {
        "motors": mapper.motors, "resistance": mapper.motor.resistance,
        "torque_constant": mapper.motor.torque_constant, "efficiency": mapper.motor.efficiency,
        "friction_torque": mapper.motor.friction_torque,
        "current_limit": float(mapper.motor.current_limit), "deadband": mapper.motor.deadband,
        "battery_voltage": mapper.voltage, "wheel_radius": mapper.wheel_radius,
        "friction_speed": mapper.friction_speed}
    record["safety"] = None if safety is None else {
        "tilt_cutoff": safety.tilt_cutoff, "hold_time": safety.hold_time,
        "rearm_tilt": safety.rearm_tilt, "rearm_time": safety.rearm_time,
        "low_battery": safety.low_battery}
    return record


def _controller(name: str, law: Any) -> dict[str, Any]:
    if isinstance(law, StateFeedback):
        return {"kind": "state_feedback", "name": name, "K": law.K[0].tolist(),
                "offset": float(law.offset[0]), "u_eq": float(law.u_eq[0])}
    if isinstance(law, PID):
        return {"kind": "pid", "name": name, "kp": law.kp, "ki": law.ki, "kd": law.kd,
                "setpoint": law.setpoint, "state_index": law.state_index,
                "rate_index": law.rate_index, "derivative": law.derivative,
                "filter_time": law.filter_time, "anti_windup": law.anti_windup,
                "tracking_time": law.tracking_time or 0.0,
                "output_limits": [float(v) for v in law.output_limits],
                "integral_limits": [float(v) for v in law.integral_limits]}
    *first, last = controller_names(exported=True)
    raise ConfigError(f"controller = {name!r}: the export has {', '.join(first)} and {last} "
                      "(a cascade runs two PIDs at two rates; export its loops separately)")


def _estimator(kind: str, filt: Any) -> dict[str, Any]:
    if isinstance(filt, KalmanFilter):
        m = filt.model
        return {"kind": "kalman", "Ad": m.Ad.tolist(), "Bd": m.Bd[:, 0].tolist(),
                "C": m.C.tolist(), "D": m.D[:, 0].tolist(), "y0": m.y0.tolist(),
                "Q": filt.Q.tolist(), "R": filt.R.tolist(), "P0": filt.P0.tolist(),
                "gate_threshold": filt.threshold, "max_rejections": filt.max_rejections}
    if isinstance(filt, SteadyStateKalman):
        m = filt.model
        return {"kind": "steady_kalman", "Ad": m.Ad.tolist(), "Bd": m.Bd[:, 0].tolist(),
                "C": m.C.tolist(), "D": m.D[:, 0].tolist(), "y0": m.y0.tolist(),
                "K": filt.K.tolist()}
    assert isinstance(filt, TiltKalman)
    return {"kind": "tilt_kalman", "q_angle": filt.q_angle, "q_bias": filt.q_bias,
            "r_measure": filt.r_measure,
            "velocity_filter": filt.velocity_filter}



def _drive_record(config: DesignConfig, controller: str, kind: str, rate: float
                  ) -> dict[str, Any]:
    """The robot that turns: the 6-state loop (:mod:`upright.export.c_drive`)."""
    from upright.control.drive import RESERVE, DriveController
    from upright.estimate.odometry import MAX_REJECTIONS, Odometry

    if controller not in controller_names(turning=True, exported=True):
        raise ConfigError(f"controller = {controller!r}: the export of the robot that turns "
                          f"has {', '.join(controller_names(turning=True, exported=True))} "
                          "(its cascade runs three loops; export the LQR)")
    assert config.scenario is not None
    suite = config.sensors(default=True)
    assert suite is not None
    odometry = config.estimator(kind, suite, rate)
    assert isinstance(odometry, Odometry)
    law = config.controller(controller)
    safety = law if isinstance(law, Safety) else None
    mapper = safety.inner if safety is not None else law
    assert isinstance(mapper, PwmMapper) and isinstance(mapper.inner, DriveController)
    drive = mapper.inner
    shaper = drive.shaper
    m00, m01, m10, m11, A11, A31, A55, B51 = shaper.terms
    limits = shaper.limits
    return {
        "format": "upright-design-1", "rate": rate, "dt": 1.0 / rate,
        "controller_name": controller, "robot": type(config.robot).__name__,
        "channels": list(suite.channels), "x0": [float(v) for v in config.scenario.x0],
        "pitch": _estimator(kind, odometry.tilt),
        "encoder": {"mount": "motor", "wheel_radius": odometry.sensors.encoder.wheel_radius},
        "pitch_channels": list(odometry.sensors.planar.channels),
        "odometry": {"wheel_radius": odometry.sensors.encoder.wheel_radius,
                     "half_track": odometry.sensors.half_track,
                     "tau_heading": odometry.tau_heading, "tau_bias": odometry.tau_bias,
                     "heading_gate": odometry.heading_gate, "max_rejections": MAX_REJECTIONS},
        "drive": {"K": drive.K.tolist(), "leash": drive.leash,
                  "use_feed_forward": drive.use_feed_forward,
                  "max_speed": limits.max_speed, "max_accel": limits.max_accel,
                  "max_yaw_rate": limits.max_yaw_rate, "max_yaw_accel": limits.max_yaw_accel,
                  "max_lateral": shaper.max_lateral, "half_track": shaper.half_track,
                  "per_speed": shaper.per_speed,
                  "per_accel": shaper.per_accel, "share": 1.0 - RESERVE,
                  "M_inv": [[m00, m01], [m10, m11]],
                  "A11": A11, "A31": A31, "A55": A55, "B51": B51},
        "pwm": {"motors": mapper.motors, "resistance": mapper.motor.resistance,
                "torque_constant": mapper.motor.torque_constant,
                "efficiency": mapper.motor.efficiency,
                "friction_torque": mapper.motor.friction_torque,
                "current_limit": float(mapper.motor.current_limit),
                "deadband": mapper.motor.deadband, "battery_voltage": mapper.voltage,
                "wheel_radius": mapper.wheel_radius, "half_track": mapper.half_track,
                "friction_speed": mapper.friction_speed},
        "safety": None if safety is None else {
            "tilt_cutoff": safety.tilt_cutoff, "hold_time": safety.hold_time,
            "rearm_tilt": safety.rearm_tilt, "rearm_time": safety.rearm_time,
            "low_battery": safety.low_battery},
    }
