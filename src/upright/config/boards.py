"""The Arduino boards the sketch is exported for: each one's microcontroller, clock, memory
and what its pins can do (from the Arduino AVR core's ``boards.txt`` and its variants'
``pins_arduino.h``), the sketch's default wiring on it, and the check of an ``[arduino]``
table's wiring against it: encoder channel A on an interrupt pin, a motor's PWM on a PWM pin,
no pin twice, none of the serial port's or the I²C bus's.

The encoders are decoded on the edges the board can see: with both channels on interrupt
pins (the Mega's defaults), every edge (4 a quadrature cycle, the ``counts_per_rev``
convention); with only channel A on one (the Uno's and the Nano's two, INT0 and INT1, one
an encoder), A's rising and falling edges (2 a cycle), and the sketch's count per wheel turn
is scaled to it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from upright.errors import ParameterError

if TYPE_CHECKING:
    from upright.config.runtime import ArduinoTable

__all__ = ["BOARDS", "Board", "Wiring", "arduino_wiring", "board", "wiring"]


@dataclass(frozen=True)
class Board:
    """One Arduino board: ``mcu`` as avr-gcc's ``-mmcu`` names it, ``f_cpu`` (Hz),
    ``flash`` and ``sram`` (bytes the sketch may use: ``upload.maximum_size`` and
    ``maximum_data_size``), ``variant`` (the core's pin map), digital pins ``0 … pins-1``,
    ``analog`` inputs (A0 is pin ``a0``), and which pins have an external interrupt or PWM."""

    name: str
    title: str
    mcu: str
    f_cpu: int
    flash: int
    sram: int
    variant: str
    define: str
    pins: int
    a0: int
    analog: int
    interrupts: tuple[int, ...]
    pwm: tuple[int, ...]
    reserved: tuple[tuple[int, str], ...]
    defaults: tuple[tuple[int, int], tuple[int, int], tuple[int, int, int],
                    tuple[int, int, int]]
    adc_reference: float = 5.0

    def pin_name(self, pin: int) -> str:
        """``7``, or ``A2`` for an analog pin used as a digital one."""
        return f"A{pin - self.a0}" if self.a0 <= pin < self.a0 + self.analog else str(pin)


_UNO_RESERVED = ((0, "the serial port's RX (the telemetry)"),
                 (1, "the serial port's TX (the telemetry)"),
                 (18, "I²C SDA (A4: the MPU-6050)"), (19, "I²C SCL (A5: the MPU-6050)"))
_UNO_DEFAULTS = ((2, 4), (3, 5), (7, 8, 9), (11, 12, 10))

BOARDS: dict[str, Board] = {
    "uno": Board("uno", "Arduino Uno", "atmega328p", 16_000_000, 32256, 2048, "standard",
                 "ARDUINO_AVR_UNO", 20, 14, 6, (2, 3), (3, 5, 6, 9, 10, 11), _UNO_RESERVED,
                 _UNO_DEFAULTS),
    "nano": Board("nano", "Arduino Nano (ATmega328P)", "atmega328p", 16_000_000, 30720,
                  2048, "eightanaloginputs", "ARDUINO_AVR_NANO", 20, 14, 8, (2, 3),
                  (3, 5, 6, 9, 10, 11), _UNO_RESERVED, _UNO_DEFAULTS),
    "mega": Board("mega", "Arduino Mega 2560", "atmega2560", 16_000_000, 253952, 8192, "mega",
                  "ARDUINO_AVR_MEGA2560", 70, 54, 16, (2, 3, 18, 19, 20, 21),
                  (2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 44, 45, 46),
                  ((0, "the serial port's RX (the telemetry)"),
                   (1, "the serial port's TX (the telemetry)"),
                   (20, "I²C SDA (the MPU-6050)"), (21, "I²C SCL (the MPU-6050)")),
                  ((2, 3), (18, 19), (22, 23, 9), (24, 25, 10))),
}
"""The boards ``export --target arduino`` and ``pil`` know."""


def board(name: str, key: str = "arduino.board") -> Board:
    """The board called ``name``; a :class:`ParameterError` naming ``key`` otherwise."""
    if name not in BOARDS:
        raise ParameterError(key, name, f"one of {', '.join(BOARDS)}")
    return BOARDS[name]


@dataclass(frozen=True)
class Wiring:
    """The sketch's pins on ``board``: each encoder's (A, B), each motor's (forward,
    backward, pwm), the battery divider's analog input and its ratio (0: not measured), and
    ``decoding``: the edges a quadrature cycle the sketch counts (both encoders alike)."""

    board: Board
    left_encoder: tuple[int, int]
    right_encoder: tuple[int, int]
    left_motor: tuple[int, int, int]
    right_motor: tuple[int, int, int]
    battery_pin: int
    battery_divider: float
    decoding: int


def wiring(name: str, *, left_encoder: list[int] | None = None,
           right_encoder: list[int] | None = None, left_motor: list[int] | None = None,
           right_motor: list[int] | None = None, battery_pin: int = 0,
           battery_divider: float = 0.0, battery_full: float | None = None) -> Wiring:
    """The wiring on board ``name`` (its defaults where a list is None), checked against the
    board; errors name the ``[arduino]`` key. ``battery_full``: the battery's full voltage,
    which the divider must bring under the ADC's reference."""
    chosen = board(name)
    default = chosen.defaults
    given = {"left_encoder": left_encoder, "right_encoder": right_encoder,
             "left_motor": left_motor, "right_motor": right_motor}
    pins: dict[str, tuple[int, ...]] = {}
    for (key, value), fallback in zip(given.items(), default, strict=True):
        count = len(fallback)
        if value is None:
            value = list(fallback)
        if (len(value) != count or any(isinstance(p, bool) or not isinstance(p, int)
                                       for p in value)
                or any(not 0 <= p < chosen.pins for p in value)):
            what = "[A, B]" if count == 2 else "[forward, backward, pwm]"
            raise ParameterError(f"arduino.{key}", value, f"{what}: {count} pin numbers "
                                 f"0–{chosen.pins - 1} of the {chosen.title} (A0 is "
                                 f"{chosen.a0})")
        pins[key] = tuple(value)
    taken = dict(chosen.reserved)
    for key, values in pins.items():
        for pin in values:
            if pin in taken:
                raise ParameterError(f"arduino.{key}", list(values),
                                     f"pins nothing else uses (pin {chosen.pin_name(pin)} is "
                                     f"{taken[pin]})")
            taken[pin] = f"arduino.{key}'s"
    for keys, index, able, what, otherwise in (
            (("left_encoder", "right_encoder"), 0, chosen.interrupts,
             "channel A on an interrupt pin", "the encoder would never count"),
            (("left_motor", "right_motor"), 2, chosen.pwm, "its pwm (the third) on a PWM pin",
             "analogWrite drives the motor only fully on or off")):
        for key in keys:
            pin = pins[key][index]
            if pin not in able:
                raise ParameterError(f"arduino.{key}", list(pins[key]), f"{what} of the "
                                     f"{chosen.title} ({', '.join(map(str, able))}): on pin "
                                     f"{pin} {otherwise}")
    if isinstance(battery_pin, bool) or not 0 <= battery_pin < chosen.analog:
        raise ParameterError("arduino.battery_pin", battery_pin, f"an analog input 0–"
                             f"{chosen.analog - 1} (A0–A{chosen.analog - 1}) of the "
                             f"{chosen.title}")
    if chosen.a0 + battery_pin in taken and battery_divider > 0:
        raise ParameterError("arduino.battery_pin", battery_pin, f"an analog input nothing "
                             f"else uses (A{battery_pin} is "
                             f"{taken[chosen.a0 + battery_pin]})")
    if not battery_divider == 0.0 and not 1.0 <= battery_divider <= 100.0:
        raise ParameterError("arduino.battery_divider", battery_divider,
                             "(R1 + R2) / R2 of the divider in [1, 100], or 0 (not measured)")
    if battery_divider > 0 and battery_full is not None and \
            battery_full > battery_divider * chosen.adc_reference:
        raise ParameterError("arduino.battery_divider", battery_divider,
                             f"a ratio that brings the full battery ({battery_full:g} V) under "
                             f"the ADC's {chosen.adc_reference:g} V: at least "
                             f"{battery_full / chosen.adc_reference:.3g}")
    both = all(p in chosen.interrupts for key in ("left_encoder", "right_encoder")
               for p in pins[key])
    return Wiring(chosen, pins["left_encoder"], pins["right_encoder"],  # type: ignore[arg-type]  # pairs, checked
                  pins["left_motor"], pins["right_motor"],  # type: ignore[arg-type]  # triples, checked
                  battery_pin, float(battery_divider), 4 if both else 2)


def arduino_wiring(table: ArduinoTable | None, battery_full: float | None = None, *,
                   board_name: str | None = None) -> Wiring:
    """The ``[arduino]`` table's wiring (the Uno's defaults without one), on ``board_name``
    if given (``--board``: its default pins where the table names none)."""
    from upright.config.runtime import ArduinoTable

    t = table or ArduinoTable()
    return wiring(board_name or t.board, left_encoder=t.left_encoder,
                  right_encoder=t.right_encoder, left_motor=t.left_motor,
                  right_motor=t.right_motor, battery_pin=t.battery_pin,
                  battery_divider=t.battery_divider, battery_full=battery_full)
