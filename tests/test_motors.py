"""DC motor presets against their datasheets: free speed and stall torque by simulation."""

from __future__ import annotations

import math

import pytest
from scipy.integrate import solve_ivp

from upright.actuate.motors import (
    KG_CM,
    POLOLU_25D_HP_12V_47,
    POLOLU_MICRO_HPCB_6V_75,
    Battery,
    DCMotor,
)
from upright.errors import ParameterError

DATASHEETS = [
    (POLOLU_25D_HP_12V_47, 12.0, 220.0, 15.0),
    (POLOLU_MICRO_HPCB_6V_75, 6.0, 450.0, 1.0),
]


@pytest.mark.parametrize(("motor", "volts", "rpm", "kg_cm"), DATASHEETS)
def test_free_speed_and_stall_torque_match_the_datasheet(motor: DCMotor, volts: float,
                                                         rpm: float, kg_cm: float) -> None:
    # spin up an unloaded output (a small flywheel) from rest at full duty until it settles
    J = 1e-5

    def rhs(_t: float, w: list[float]) -> list[float]:
        return [motor.torque(1.0, w[0], volts) / J]

    settled = solve_ivp(rhs, (0.0, 2.0), [0.0], rtol=1e-10, atol=1e-12).y[0, -1]
    assert settled * 60 / (2 * math.pi) == pytest.approx(rpm, rel=0.02)
    assert motor.free_speed(volts) == pytest.approx(settled, rel=1e-6)
    assert motor.stall_torque(volts) == pytest.approx(kg_cm * KG_CM, rel=0.02)
    assert 0.3 < motor.efficiency <= 1.0


def test_the_torque_falls_with_speed_and_the_deadband_and_limit_act() -> None:
    m = POLOLU_25D_HP_12V_47
    assert m.torque(1.0, 10.0, 12.0) < m.torque(1.0, 5.0, 12.0) < m.torque(1.0, 0.0, 12.0)
    assert m.torque(-1.0, 0.0, 12.0) == pytest.approx(-m.torque(1.0, 0.0, 12.0))
    assert m.torque(0.05, 0.0, 12.0) == 0.0  # below friction: it holds
    limited = DCMotor(m.resistance, m.torque_constant, m.efficiency, m.friction_torque, 12.0,
                      current_limit=1.0, deadband=0.1)
    assert limited.torque(0.09, 0.0, 12.0) == 0.0
    assert limited.torque(1.0, 0.0, 12.0) == pytest.approx(
        m.efficiency * m.torque_constant * 1.0 - m.friction_torque)


def test_battery_sags_with_current_and_charge() -> None:
    b = Battery(voltage=8.4, internal_resistance=0.2, empty_voltage=6.6, charge=0.8)
    assert b.open_circuit == pytest.approx(6.6 + 0.8 * 1.8)
    assert b.terminal(5.0) == pytest.approx(b.open_circuit - 1.0)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"resistance": 0.0}, "^resistance"), ({"torque_constant": -1.0}, "^torque_constant"),
    ({"efficiency": 1.5}, "^efficiency"), ({"efficiency": 0.0}, "^efficiency"),
    ({"rated_voltage": math.nan}, "^rated_voltage"), ({"deadband": 1.0}, "^deadband"),
])
def test_bad_motor_parameters(kwargs: dict, match: str) -> None:  # type: ignore[type-arg]
    args = {"resistance": 2.4, "torque_constant": 0.49, "efficiency": 0.64,
            "friction_torque": 0.09, "rated_voltage": 12.0, **kwargs}
    with pytest.raises(ParameterError, match=match):
        DCMotor(**args)


def test_a_non_finite_duty_is_refused() -> None:
    with pytest.raises(ParameterError, match="^duty = nan"):
        POLOLU_25D_HP_12V_47.torque(math.nan, 0.0, 12.0)
    with pytest.raises(ParameterError, match="^charge"):
        Battery(voltage=7.4, charge=0.0)
