"""The sketch's board and wiring (issue 27): defaults valid on each board, the wiring checked
against what the board's pins can do (from the Arduino core's variants), the encoders decoded
on the edges the board can see and the count scaled to it, the battery divider."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from upright.config import parse_config
from upright.config.boards import BOARDS, wiring
from upright.errors import ParameterError
from upright.export import export, sketch_notes

CORE = Path("/usr/share/arduino/hardware/arduino/avr/variants")


def _hobby(**tables: object) -> dict:
    import tomllib

    from upright.app.template import config_template

    data = tomllib.loads(config_template("hobby"))
    data.pop("arduino", None)
    data.update(tables)
    return data


@pytest.mark.parametrize("name", sorted(BOARDS))
def test_each_boards_defaults_are_valid_on_it(name: str) -> None:
    pins = wiring(name)
    board = BOARDS[name]
    assert pins.left_encoder[0] in board.interrupts and pins.right_encoder[0] in board.interrupts
    assert pins.left_motor[2] in board.pwm and pins.right_motor[2] in board.pwm
    used = [*pins.left_encoder, *pins.right_encoder, *pins.left_motor, *pins.right_motor]
    assert len(set(used)) == len(used)
    assert not set(used) & {pin for pin, _ in board.reserved}
    assert pins.decoding == (4 if name == "mega" else 2)


@pytest.mark.skipif(not CORE.is_dir() or shutil.which("avr-gcc") is None,
                    reason="the Arduino AVR core or avr-gcc is absent (CI installs both)")
@pytest.mark.parametrize("name", sorted(BOARDS))
def test_the_pin_tables_agree_with_the_arduino_cores_variant(name: str, tmp_path: Path) -> None:
    """The interrupt and PWM pins as the core's pins_arduino.h maps them for the board's MCU
    (an independent source, through avr-gcc's preprocessor): digitalPinToInterrupt and
    digital_pin_to_timer_PGM."""
    board = BOARDS[name]
    source = tmp_path / "pins.cpp"
    source.write_text("#include <Arduino.h>\n" + "".join(
        f"int interrupt_{p} = digitalPinToInterrupt({p});\n" for p in range(board.pins)))
    core = CORE.parent / "cores" / "arduino"
    text = subprocess.run(["avr-g++", "-E", "-P", f"-mmcu={board.mcu}", "-DF_CPU=16000000L",
                           "-I", str(core), "-I", str(CORE / board.variant), str(source)],
                          check=True, capture_output=True, text=True).stdout
    expanded = subprocess.run(["avr-g++", "-E", "-P", f"-mmcu={board.mcu}",
                               "-DF_CPU=16000000L", "-DARDUINO_MAIN", "-I", str(core), "-I",
                               str(CORE / board.variant), "-x", "c++", "-"],
                              input="#include <Arduino.h>\n", check=True, capture_output=True,
                              text=True).stdout
    timers = re.search(r"digital_pin_to_timer_PGM\[\] = \{(.*?)\};", expanded, re.S)
    assert timers is not None
    entries = [e.strip() for e in timers.group(1).split(",") if e.strip()]
    assert tuple(i for i, e in enumerate(entries) if e != "0") == board.pwm  # NOT_ON_TIMER = 0
    values = [re.search(rf"int interrupt_{pin} = (.*);", text) for pin in range(board.pins)]
    program = tmp_path / "eval.c"  # the expanded macros, evaluated by the host's C compiler
    program.write_text("#include <stdio.h>\nint main(void) {\n" + "".join(
        f'    printf("%d\\n", (int)({m.group(1)}));\n' for m in values if m) + "}\n")
    subprocess.run(["gcc", "-o", str(tmp_path / "eval"), str(program)], check=True)
    out = subprocess.run([str(tmp_path / "eval")], check=True, capture_output=True,
                         text=True).stdout.split()
    assert len(out) == board.pins
    assert tuple(p for p, v in enumerate(out) if int(v) >= 0) == board.interrupts


@pytest.mark.parametrize(("table", "message"), [
    ({"left_encoder": [4, 2]}, r"arduino.left_encoder = \[4, 2\]: expected channel A on an "
                               r"interrupt pin of the Arduino Uno \(2, 3\)"),
    ({"left_motor": [7, 8, 13]}, r"arduino.left_motor = \[7, 8, 13\]: expected its pwm .* on "
                                 r"a PWM pin"),
    ({"right_motor": [11, 1, 10]}, r"pin 1 is the serial port's TX"),
    ({"right_motor": [11, 18, 10]}, r"pin A4 is I²C SDA"),
    ({"right_motor": [7, 12, 10]}, r"pin 7 is arduino.left_motor's"),
    ({"left_encoder": [2, 24]}, r"2 pin numbers 0–19 of the Arduino Uno"),
    ({"battery_pin": 6, "battery_divider": 3.0}, r"arduino.battery_pin = 6: expected an analog "
                                                 r"input 0–5"),
    ({"battery_divider": 0.5}, r"arduino.battery_divider = 0.5: expected \(R1 \+ R2\) / R2"),
    ({"battery_divider": 2.0}, r"brings the full battery \(12.6 V\) under the ADC's 5 V: at "
                               r"least 2.52"),
])
def test_check_refuses_a_wiring_the_board_cannot_do(table: dict, message: str) -> None:
    with pytest.raises(Exception, match=message):
        parse_config(_hobby(arduino={"board": "uno", **table}))


def test_an_unknown_board_names_the_choices() -> None:
    with pytest.raises(ParameterError, match=r"arduino.board = 'due': expected one of uno, "
                                             r"nano, mega"):
        wiring("due")


def _sketch(tmp_path: Path, data: dict, board: str | None = None) -> str:
    config = parse_config(data)
    export(config, "arduino", tmp_path / (board or "default"), estimator="steady_kalman",
           board=board)
    return (tmp_path / (board or "default") / "upright_robot" / "upright_board.h").read_text()


def _preprocessed(folder: Path) -> str:
    """The sketch as the compiler sees it, upright_board.h's #ifs taken (the host's g++
    against the Arduino stubs)."""
    gxx = shutil.which("g++")
    assert gxx is not None, "needs the system's C++ compiler (g++)"
    stubs = Path(__file__).parent / "arduino_stubs"
    return subprocess.run([gxx, "-E", "-P", "-x", "c++", "-I", str(stubs),
                           str(folder / "upright_robot" / "upright_robot.ino")], check=True,
                          capture_output=True, text=True).stdout


def test_the_sketch_uses_the_boards_pins_and_counts_the_edges_it_decodes(tmp_path: Path) -> None:
    data = _hobby()
    uno = _sketch(tmp_path, data, "uno")
    seen = _preprocessed(tmp_path / "uno")  # channel A's edges only: B has no interrupt
    assert "on_left, 1)" in seen and "on_left_b" not in seen  # CHANGE is 1
    assert "MOTOR_PINS[2][3] = {{7, 8, 9}, {11, 12, 10}}" in seen
    assert "UP_ENC_L_A 2\n#define UP_ENC_L_B 4\n#define UP_ENC_R_A 3\n#define UP_ENC_R_B 5" in uno
    assert "UP_MOTOR_L 7, 8, 9\n#define UP_MOTOR_R 11, 12, 10" in uno
    assert "#define UP_DECODING 2" in uno  # channel A's interrupts only
    counts = 48 * 46.85  # the encoder's every-edge count a wheel turn
    per = float(re.search(r"UP_RAD_PER_COUNT ([0-9.e-]+)f", uno).group(1))
    assert per == pytest.approx(2 * math.pi / (counts / 2), rel=1e-12)  # two edges a cycle
    mega = _sketch(tmp_path, data, "mega")
    assert "UP_ENC_L_A 2\n#define UP_ENC_L_B 3" in mega and "#define UP_DECODING 4" in mega
    assert "on_left_b, 1)" in _preprocessed(tmp_path / "mega")
    per = float(re.search(r"UP_RAD_PER_COUNT ([0-9.e-]+)f", mega).group(1))
    assert per == pytest.approx(2 * math.pi / counts, rel=1e-12)
    assert "UP_BATTERY_VOLTS_PER_COUNT 0.0f" in uno
    measured = _sketch(tmp_path / "b", _hobby(arduino={"battery_divider": 3.0,
                                                     "battery_pin": 1}))
    scale = float(re.search(r"UP_BATTERY_VOLTS_PER_COUNT ([0-9.e-]+)f", measured).group(1))
    assert scale == pytest.approx(5.0 * 3.0 / 1023) and "UP_BATTERY_PIN A1" in measured


def test_export_says_what_the_sketch_does_other_than_the_design() -> None:
    config = parse_config(_hobby())
    notes = sketch_notes(config, "uno")
    assert any("counts 2 edges a quadrature cycle" in n and "set decoding = 2" in n
               for n in notes)
    assert any("battery is not measured" in n and "12.6 V" in n for n in notes)
    data = _hobby(arduino={"battery_divider": 3.0})
    data["sensors"]["encoder"]["decoding"] = 2
    assert sketch_notes(parse_config(data), "uno") == []
    assert sketch_notes(parse_config(data), "mega") == []  # finer than designed: no harm


def test_the_simulated_encoder_steps_at_the_decoders_resolution() -> None:
    data = _hobby()
    four = parse_config(data).sensors(default=True).encoder
    data["sensors"]["encoder"]["decoding"] = 2
    two = parse_config(data).sensors(default=True).encoder
    assert two.radians_per_count == pytest.approx(2 * four.radians_per_count, rel=1e-15)
    assert four.radians_per_count == 2 * math.pi / (48 * 46.85)


def test_the_counts_a_wheel_turn_have_one_source() -> None:
    data = _hobby()
    data["hardware"]["wheel_counts_per_rev"] = 48 * 30.0  # another gearbox's, left behind
    found = parse_config(data).warnings()
    assert any("hardware.wheel_counts_per_rev = 1440 and sensors.encoder's counts_per_rev × "
               "gear_ratio = 2248.8" in w for w in found)
    data["hardware"].pop("wheel_counts_per_rev")
    assert not any("wheel_counts_per_rev" in w for w in parse_config(data).warnings())
