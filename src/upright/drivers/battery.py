"""The battery's voltage: a fixed value, or a TI INA219 current/power monitor on I²C."""

from __future__ import annotations

from typing import Any

from upright._checks import positive
from upright.runtime.hal import SensorTimeoutError

__all__ = ["INA219", "FixedBattery"]

BUS_VOLTAGE = 0x02  # bits 15:3, 4 mV per LSB (INA219 datasheet, register 02h)


class FixedBattery:
    """No monitor: the voltage the PWM mapper should assume."""

    def __init__(self, voltage: float) -> None:
        self._voltage = positive("battery_voltage", voltage, "V")

    def voltage(self) -> float:
        """Volts."""
        return self._voltage


class INA219:
    """The bus voltage of an INA219 at ``address`` (the battery side of its shunt)."""

    def __init__(self, bus: Any, address: int = 0x40) -> None:
        self.bus, self.address = bus, address

    def voltage(self) -> float:
        """Volts."""
        try:
            high, low = self.bus.read_i2c_block_data(self.address, BUS_VOLTAGE, 2)
        except OSError as error:
            raise SensorTimeoutError(f"INA219 read failed: {error}") from None
        return float(((high << 8 | low) >> 3) * 0.004)
