"""What a fixed battery belief does to the loop (``upright check``'s warnings): the duty's
gain across the battery's range against the sampled loop's margins, and the EKF told the
torques a believed voltage gives."""

from __future__ import annotations

import math

from upright.config.build import DesignConfig
from upright.robust.loops import sampled_loop

__all__ = ["BELIEF_MARGIN", "BELIEF_TORQUE", "belief_warnings"]

BELIEF_MARGIN = 1.25
"""How far (a factor, 2 dB) inside its gain margins the loop must stay across the battery's
range when the robot believes a fixed voltage: less, and ``check`` warns."""


def belief_warnings(config: DesignConfig) -> list[str]:
    """With motors and a fixed battery belief ([hardware] ``battery_monitor = "fixed"``): a
    warning when the battery's range, empty to full, takes the duty reaching the motors to
    within :data:`BELIEF_MARGIN` of the gain margins of the loop the robot runs (the config's
    estimator when it has sensors; the mapper scales by the believed voltage, so the duty's gain
    follows the true one); and, for the EKF, when the belief is far from the pack
    (:func:`_estimate_belief`), the turning robot too."""
    d = config.drive
    if d is None or d.monitor is None or d.monitor.kind != "fixed":
        return []
    found = _estimate_belief(config)
    if config.turning:
        return found
    return found + _margin_belief(config)


BELIEF_TORQUE = 0.05
"""How far (a fraction of the torque) the fixed battery belief may be from the pack's full
voltage before ``check`` says what it does to the EKF."""


def _estimate_belief(config: DesignConfig) -> list[str]:
    """The EKF told the torques a believed battery gives, the motors giving what the pack
    gives: its tilt and speed estimates drift while the robot drives (measured on the init
    turning robot, 13.5% off: 4.8° and 0.076 m/s at 0.4 m/s; the linear filters 0.03° and
    0.01°; with a measured battery all within 0.01°)."""
    from upright.config.tables import ConfigFile

    d = config.drive
    assert d is not None and d.monitor is not None
    tables = config.tables or ConfigFile()
    if tables.sensors is None or tables.estimator.kind != "ekf":
        return []
    full, believed = d.battery.open_circuit, d.monitor.voltage
    off = full / believed - 1.0
    if abs(off) <= BELIEF_TORQUE:
        return []
    return [f'hardware.battery_monitor = "fixed" (battery_voltage = {believed:g} V believed): '
            f"the configured pack gives {full:.3g} V, so the motors give {abs(100 * off):.1f}% "
            f"{'more' if off > 0 else 'less'} torque than the EKF is told, and its tilt and "
            "speed estimates drift from the "
            'truth as the robot drives, more the faster: measure the battery (battery_monitor '
            '= "ina219"), set battery_voltage to the pack\'s, or use estimator.kind = '
            '"steady_kalman"']


def _margin_belief(config: DesignConfig) -> list[str]:
    from upright.config.tables import ConfigFile
    from upright.robust.margins import margins

    d = config.drive
    assert d is not None and d.monitor is not None
    battery = d.battery
    V = battery.open_circuit
    empty = battery.voltage if battery.empty_voltage is None else battery.empty_voltage
    tables = config.tables or ConfigFile()
    kind = tables.estimator.kind if tables.sensors is not None else None
    m = margins(sampled_loop(config, kind))
    believed = d.monitor.voltage
    where = (f'hardware.battery_monitor = "fixed" (battery_voltage = {believed:g} V believed)')
    if not m.stable:
        return [f"{where}: the sampled loop is unstable at the configured battery ({V:.3g} V): "
                f'measure the battery (battery_monitor = "ina219") or set battery_voltage '
                "near the pack's"]
    down = empty / V / (m.gain_down or 0.0) if m.gain_down else math.inf
    up = (m.gain_up / (battery.voltage / V)) if m.gain_up is not None else math.inf
    if min(down, up) >= BELIEF_MARGIN:
        return []
    return [f"{where}: over the battery's range ({empty:.3g}–{battery.voltage:.3g} V) the duty "
            f"reaching the motors comes within {min(down, up):.2f}× of the loop's gain margins "
            f"({m.gain_down:.3g}–{_shown(m.gain_up)} at {V:.3g} V): a part-charged pack can "
            'make it fall; measure the battery (battery_monitor = "ina219") or redesign']


def _shown(value: float | None) -> str:
    return "∞" if value is None else f"{value:.3g}"
