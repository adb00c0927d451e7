"""The exported sketch built as the Arduino IDE builds it, with the system's AVR toolchain
(Debian: ``gcc-avr``, ``avr-libc``, ``arduino-core-avr``): the core's sources and ``Wire``
compiled with the flags of the core's ``platform.txt`` (``-Os``, ``-flto``, the board's
``-mmcu`` and ``F_CPU``), the sketch and upright's C beside them, linked into an ELF; its
flash and SRAM read from the ELF's sections against the board's (``boards.txt``). The core is
compiled once per board and kept (``~/.cache/upright/avr``)."""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from upright.config.boards import Board
from upright.errors import ConfigError

__all__ = ["CORE", "PACKAGES", "Firmware", "Pin", "ToolchainMissingError", "build_sketch",
           "pin_map", "toolchain"]

CORE = Path(os.environ.get("UPRIGHT_ARDUINO_AVR", "/usr/share/arduino/hardware/arduino/avr"))
"""The Arduino AVR core (Debian's arduino-core-avr puts it here)."""
PACKAGES = "gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev"
"""What ``upright pil`` needs from the system, as Debian names it."""
ARDUINO_VERSION = "10807"
"""-DARDUINO: the core's release (1.8.7)."""
C_FLAGS = ["-c", "-g", "-Os", "-w", "-std=gnu11", "-ffunction-sections", "-fdata-sections",
           "-flto", "-fno-fat-lto-objects"]
CPP_FLAGS = ["-c", "-g", "-Os", "-w", "-std=gnu++11", "-fpermissive", "-fno-exceptions",
             "-ffunction-sections", "-fdata-sections", "-fno-threadsafe-statics",
             "-Wno-error=narrowing", "-flto",
             # gcc-avr 5.4's float.h defines DECIMAL_DIG for C99 only; the core's WString.cpp
             # needs it in C++ (a later float.h #undefs it first: the same value either way)
             "-DDECIMAL_DIG=__DECIMAL_DIG__"]
S_FLAGS = ["-c", "-g", "-x", "assembler-with-cpp", "-flto"]
LINK_FLAGS = ["-w", "-Os", "-g", "-flto", "-fuse-linker-plugin", "-Wl,--gc-sections"]


class ToolchainMissingError(ConfigError):
    """The AVR toolchain, the Arduino core or simavr is not installed."""


def toolchain() -> dict[str, str]:
    """The tools' paths; :class:`ToolchainMissingError` naming the packages when one is absent."""
    tools = {name: shutil.which(name) for name in ("avr-gcc", "avr-g++", "avr-gcc-ar",
                                                   "avr-objdump", "avr-nm", "gcc")}
    missing = [name for name, path in tools.items() if path is None]
    if missing or not (CORE / "cores" / "arduino" / "main.cpp").is_file():
        what = ", ".join(missing) if missing else f"the Arduino AVR core ({CORE})"
        raise ToolchainMissingError(f"pil: {what} not found; it needs the AVR toolchain, the "
                               f"Arduino core and simavr: sudo apt install {PACKAGES}")
    return {name: str(path) for name, path in tools.items()}


@dataclass(frozen=True)
class Firmware:
    """A built sketch: its ELF, flash (.text + .data) and static SRAM (.data + .bss) in
    bytes, the board's limits, the address where the static data ends (the stack and the
    heap share what is above it), and every symbol's address."""

    elf: Path
    board: Board
    flash: int
    sram: int
    data_end: int
    symbols: dict[str, int]

    @property
    def fits(self) -> bool:
        """Flash and static SRAM within the board's."""
        return self.flash <= self.board.flash and self.sram <= self.board.sram


def _defines(board: Board) -> list[str]:
    return [f"-mmcu={board.mcu}", f"-DF_CPU={board.f_cpu}L", f"-DARDUINO={ARDUINO_VERSION}",
            f"-D{board.define}", "-DARDUINO_ARCH_AVR"]


def _includes(board: Board) -> list[str]:
    wire = CORE / "libraries" / "Wire" / "src"
    return ["-I", str(CORE / "cores" / "arduino"), "-I", str(CORE / "variants" / board.variant),
            "-I", str(wire), "-I", str(wire / "utility")]


def _compile(tools: dict[str, str], board: Board, source: Path, out: Path,
             extra: list[str] = ()) -> Path:  # type: ignore[assignment]  # an immutable default
    suffix = source.suffix
    if suffix == ".c":
        command = [tools["avr-gcc"], *C_FLAGS]
    elif suffix == ".S":
        command = [tools["avr-gcc"], *S_FLAGS]
    else:  # .cpp, and the sketch (.ino) as C++
        command = [tools["avr-g++"], *CPP_FLAGS, *(["-x", "c++"] if suffix == ".ino" else [])]
    command += [*_defines(board), *extra, *_includes(board), str(source), "-o", str(out)]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise ConfigError(f"pil: avr-gcc could not compile {source.name}: "
                          f"{(done.stderr.strip().splitlines() or ['?'])[0]}")
    return out


def _cache() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "upright" / "avr"


def _core_archive(tools: dict[str, str], board: Board) -> Path:
    """The core and Wire compiled for ``board``, once (keyed by the core's files and the
    compiler's version)."""
    sources = sorted([*(CORE / "cores" / "arduino").glob("*.c"),
                      *(CORE / "cores" / "arduino").glob("*.cpp"),
                      *(CORE / "cores" / "arduino").glob("*.S"),
                      *(CORE / "libraries" / "Wire" / "src").glob("*.cpp"),
                      *(CORE / "libraries" / "Wire" / "src" / "utility").glob("*.c")])
    version = subprocess.run([tools["avr-gcc"], "--version"], capture_output=True,
                             text=True).stdout
    key = hashlib.sha256("\n".join([version, board.name, *(f"{s}:{s.stat().st_size}:"
                                                            f"{s.stat().st_mtime_ns}"
                                                            for s in sources)]).encode())
    archive = _cache() / f"core-{board.name}-{key.hexdigest()[:16]}.a"
    if archive.is_file():
        return archive
    archive.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=archive.parent) as scratch:
        objects = [str(_compile(tools, board, s, Path(scratch) / f"{s.name}.o"))
                   for s in sources]
        partial = Path(scratch) / "core.a"
        subprocess.run([tools["avr-gcc-ar"], "rcs", str(partial), *objects], check=True,
                       capture_output=True)
        os.replace(partial, archive)  # atomic: two builds at once keep one whole archive
    return archive


def _sections(tools: dict[str, str], elf: Path) -> dict[str, int]:
    out = subprocess.run([tools["avr-objdump"], "-h", str(elf)], capture_output=True,
                         text=True, check=True).stdout
    sizes: dict[str, int] = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[0].isdigit():
            sizes[parts[1]] = int(parts[2], 16)
    return sizes


def _symbols(tools: dict[str, str], elf: Path) -> dict[str, int]:
    """The ELF's symbols and their addresses (data addresses: the offset in SRAM)."""
    out = subprocess.run([tools["avr-nm"], str(elf)], capture_output=True, text=True,
                         check=True).stdout
    found = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3:
            found[parts[2]] = int(parts[0], 16) & 0xFFFF  # data addresses are 0x800000 + it
    return found


@dataclass(frozen=True)
class Pin:
    """An Arduino pin as the core maps it: its port letter, bit and PWM timer (None)."""

    port: str
    bit: int
    timer: str | None


TIMERS = {1: "0A", 2: "0B", 3: "1A", 4: "1B", 5: "1C", 6: "2", 7: "2A", 8: "2B", 9: "3A",
          10: "3B", 11: "3C", 12: "4A", 13: "4B", 14: "4C", 15: "4D", 16: "5A", 17: "5B",
          18: "5C"}
"""Arduino.h's timer numbers (NOT_ON_TIMER 0)."""


def pin_map(board: Board) -> dict[int, Pin]:
    """Every digital pin of ``board`` from the core's own tables (pins_arduino.h, expanded
    by avr-g++ for the board's MCU): port, bit, timer."""
    tools = toolchain()
    text = subprocess.run([tools["avr-g++"], "-E", "-P", *_defines(board), "-DARDUINO_MAIN",
                           *_includes(board), "-x", "c++", "-"], input="#include <Arduino.h>\n",
                          capture_output=True, text=True, check=True).stdout

    def table(name: str) -> list[str]:
        found = re.search(rf"{name}\[\] = \{{(.*?)\}};", text, re.S)
        if found is None:
            raise ConfigError(f"pil: the core's {name} not found for the {board.title}")
        return [e.strip() for e in found.group(1).split(",") if e.strip()]

    ports, masks, timers = (table("digital_pin_to_port_PGM"),
                            table("digital_pin_to_bit_mask_PGM"),
                            table("digital_pin_to_timer_PGM"))
    pins = {}
    for pin, (port, mask, timer) in enumerate(zip(ports, masks, timers, strict=True)):
        bit = re.search(r"\((\d+)\)\s*\)?$", mask)
        if bit is None or not port.isdigit() or not timer.isdigit():
            continue
        pins[pin] = Pin(chr(ord("A") + int(port) - 1), int(bit.group(1)),
                        TIMERS.get(int(timer)))
    return pins


def build_sketch(sketch: Path, board: Board, out: Path, *, pil: bool = False) -> Firmware:
    """The sketch folder ``sketch`` (``upright_robot.ino`` and its C) built for ``board``
    into ``out``; ``pil`` compiles in the loop's cycle markers (``-DUP_PIL``)."""
    tools = toolchain()
    core = _core_archive(tools, board)
    out.mkdir(parents=True, exist_ok=True)
    extra = ["-DUP_PIL"] if pil else []
    objects = [str(_compile(tools, board, source, out / f"{source.name}.o", extra))
               for source in sorted(sketch.iterdir())
               if source.suffix in (".c", ".ino")]
    elf = out / "upright_robot.elf"
    done = subprocess.run([tools["avr-gcc"], *LINK_FLAGS, f"-mmcu={board.mcu}", "-o", str(elf),
                           *objects, str(core), "-lm"], capture_output=True, text=True)
    if done.returncode != 0:
        raise ConfigError(f"pil: the sketch does not link for the {board.title}: "
                          f"{(done.stderr.strip().splitlines() or ['?'])[-1]}")
    sizes = _sections(tools, elf)
    data, bss = sizes.get(".data", 0), sizes.get(".bss", 0)
    symbols = _symbols(tools, elf)
    end = symbols.get("_end") or symbols.get("__bss_end") or 0
    return Firmware(elf, board, sizes.get(".text", 0) + data, data + bss, end, symbols)
