"""The simulated microcontroller, from Python: ``harness.c`` compiled once against libsimavr
(kept beside the core archive, keyed by its text) and called through ctypes."""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

from upright.errors import ConfigError
from upright.pil.build import PACKAGES, ToolchainMissingError, _cache

__all__ = ["Mcu", "harness_library"]

SOURCE = Path(__file__).with_name("harness.c")
RUNNING = 1
"""simavr's cpu_Running (cpu_Limbo 0, cpu_Stopped 1 … as its enum orders them: read below)."""


def harness_library() -> Path:
    """The harness's shared library, compiled once (gcc, libsimavr)."""
    text = SOURCE.read_bytes()
    target = _cache() / f"harness-{hashlib.sha256(text).hexdigest()[:16]}.so"
    if target.is_file():
        return target
    if not Path("/usr/include/simavr/sim_avr.h").is_file():
        raise ToolchainMissingError(f"pil: simavr's headers not found (libsimavr-dev); it needs "
                               f"sudo apt install {PACKAGES}")
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as scratch:
        partial = Path(scratch) / "harness.so"
        done = subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", str(partial),
                               str(SOURCE), "-lsimavr"], capture_output=True,
                              text=True)
        if done.returncode != 0:
            raise ConfigError(f"pil: the simavr harness does not compile: "
                              f"{(done.stderr.strip().splitlines() or ['?'])[0]}")
        os.replace(partial, target)
    return target


_lib: ctypes.CDLL | None = None


def _library() -> ctypes.CDLL:
    global _lib
    if _lib is not None:
        return _lib
    lib = ctypes.CDLL(str(harness_library()))
    P, u8p = ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint8)
    lib.pil_open.restype = P
    lib.pil_open.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint32, ctypes.c_int,
                             ctypes.c_int]
    lib.pil_run.argtypes = [P, ctypes.c_uint64]
    lib.pil_cycle.restype = ctypes.c_uint64
    lib.pil_cycle.argtypes = [P]
    lib.pil_set_regs.argtypes = [P, ctypes.c_int, u8p, ctypes.c_int]
    lib.pil_reg.argtypes = [P, ctypes.c_int]
    lib.pil_writes.argtypes = [P, ctypes.POINTER(ctypes.c_uint16), ctypes.c_int]
    lib.pil_absent.argtypes = [P, ctypes.c_int]
    lib.pil_pin.argtypes = [P, ctypes.c_char, ctypes.c_int, ctypes.c_int]
    lib.pil_adc.argtypes = [P, ctypes.c_int, ctypes.c_int]
    lib.pil_uart_in.argtypes = [P, ctypes.c_uint8]
    lib.pil_data.argtypes = [P, ctypes.c_int]
    lib.pil_level.argtypes = [P, ctypes.c_char, ctypes.c_int]
    lib.pil_uart.restype = ctypes.c_size_t
    lib.pil_uart.argtypes = [P, u8p, ctypes.c_size_t]
    lib.pil_marks.argtypes = [P, u8p, ctypes.POINTER(ctypes.c_uint64), ctypes.c_int]
    lib.pil_reads.argtypes = [P, ctypes.POINTER(ctypes.c_uint64), u8p, ctypes.c_int]
    lib.pil_stack_low.argtypes = [P]
    lib.pil_ramend.argtypes = [P]
    lib.pil_close.argtypes = [P]
    _lib = lib
    return lib


class Mcu:
    """One simulated AVR running ``elf`` at ``frequency`` Hz with an MPU-6050 at
    ``imu_address`` on its TWI bus; the stack painted from ``paint_from`` up."""

    def __init__(self, elf: Path, mcu: str, frequency: int, imu_address: int = 0x68,
                 paint_from: int = 0) -> None:
        self._lib = _library()
        self._p = self._lib.pil_open(str(elf).encode(), mcu.encode(), frequency, imu_address,
                                     paint_from)
        if not self._p:
            raise ConfigError(f"pil: simavr could not load {elf} for the {mcu}")
        self.frequency = frequency
        self._buffer = (ctypes.c_uint8 * (1 << 16))()
        self._values = (ctypes.c_uint8 * 65536)()
        self._cycles = (ctypes.c_uint64 * 65536)()

    def run_until(self, cycle: int) -> int:
        """Run to ``cycle``; simavr's CPU state after it (cpu_Done 5 or cpu_Crashed 6 end)."""
        return int(self._lib.pil_run(self._p, cycle))

    @property
    def cycle(self) -> int:
        return int(self._lib.pil_cycle(self._p))

    def set_registers(self, start: int, data: bytes) -> None:
        buf = (ctypes.c_uint8 * len(data)).from_buffer_copy(data)
        self._lib.pil_set_regs(self._p, start, buf, len(data))

    def register(self, reg: int) -> int:
        return int(self._lib.pil_reg(self._p, reg))

    def register_writes(self) -> list[tuple[int, int]]:
        """The firmware's writes to the part's registers, in order: (register, value)."""
        out = (ctypes.c_uint16 * 256)()
        n = self._lib.pil_writes(self._p, out, 256)
        return [(w >> 8, w & 0xFF) for w in out[:n]]

    def imu_absent(self, absent: bool, *, wedged: bool = False) -> None:
        """The part stops (or starts again) answering on the bus; ``wedged``: it still
        answers its address, then holds the bus and sends no byte."""
        self._lib.pil_absent(self._p, (2 if wedged else 1) if absent else 0)

    def pin(self, port: str, bit: int, level: int) -> None:
        self._lib.pil_pin(self._p, port.encode(), bit, level)

    def adc(self, channel: int, volts: float) -> None:
        self._lib.pil_adc(self._p, channel, round(volts * 1000))

    def data(self, address: int) -> int:
        """A byte of the data space (an I/O register at its data address)."""
        return int(self._lib.pil_data(self._p, address))

    def level(self, port: str, bit: int) -> int:
        """An output pin's level (its PORT bit)."""
        return int(self._lib.pil_level(self._p, port.encode(), bit))

    def uart_in(self, data: bytes) -> None:
        """Bytes to the chip's serial port (its UART's input), as a host would send them."""
        for byte in data:
            self._lib.pil_uart_in(self._p, byte)

    def uart(self) -> bytes:
        n = self._lib.pil_uart(self._p, self._buffer, len(self._buffer))
        return bytes(self._buffer[:n])

    def marks(self) -> list[tuple[int, int]]:
        """The firmware's GPIOR0 marks since the last call: (value, cycle)."""
        n = self._lib.pil_marks(self._p, self._values, self._cycles, 65536)
        return list(zip(self._values[:n], self._cycles[:n], strict=True))

    def reads(self) -> list[tuple[int, bytes]]:
        """The firmware's burst reads of the part's sample registers since the last call:
        (cycle at the read's start, the 14 bytes it was served)."""
        cycles = (ctypes.c_uint64 * 16384)()
        data = (ctypes.c_uint8 * (16384 * 14))()
        n = self._lib.pil_reads(self._p, cycles, data, 16384)
        raw = bytes(data[:14 * n])
        return [(int(cycles[i]), raw[14 * i:14 * i + 14]) for i in range(n)]

    def stack_low(self) -> int:
        return int(self._lib.pil_stack_low(self._p))

    @property
    def ramend(self) -> int:
        return int(self._lib.pil_ramend(self._p))

    def close(self) -> None:
        if self._p:
            self._lib.pil_close(self._p)
            self._p = None

    def __enter__(self) -> Mcu:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
