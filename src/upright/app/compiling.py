"""What a process says while numba compiles upright's kernels (a machine's first runs): a
line every :data:`EVERY` seconds naming the kernel and how long it has taken so far, so no
first run is a silent wait. Numba's own compile events say when a compile starts and ends;
a thread of this module prints while one lasts."""

from __future__ import annotations

import sys
import threading
import time
from typing import Any, TextIO

__all__ = ["EVERY", "EVERY_PIPE", "CompileNotes", "kernel_words"]

EVERY = 1.0
"""Seconds between two redraws of the line on a terminal while a compile lasts."""
EVERY_PIPE = 5.0
"""Seconds between two lines elsewhere (a pipe, a log)."""

WORDS = {"stack_run": "the full-stack loop", "_feedback": "the batch loop",
         "_feedback_parallel": "the parallel batch loop", "model_f": "the EKF's model",
         "model_F": "the EKF's Jacobian", "model_h": "the EKF's measurement model",
         "model_H": "the EKF's measurement Jacobian", "model_impulse": "the EKF's push model",
         "ekf_step": "the EKF", "kf_step": "the Kalman filter", "advance": "the physics",
         "control_tick": "the controllers"}


def kernel_words(name: str) -> str:
    """A kernel's name in words (its kind suffix, e.g. ``_cartpole_pass``, left out)."""
    for key in sorted(WORDS, key=len, reverse=True):
        if name == key or name.startswith(key + "_"):
            return WORDS[key]
    return name.strip("_").replace("_", " ")


class CompileNotes:
    """While inside: a line on ``stream`` every :data:`EVERY` s of a compile in progress."""

    def __init__(self, stream: TextIO | None = None, every: float | None = None) -> None:
        from numba.core import event

        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self.every = every if every is not None else (EVERY if self.tty else EVERY_PIPE)
        self.depth = 0
        self.started = 0.0
        self.name = ""
        self.lines = 0
        self._drawn = False
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="upright-compiling",
                                        daemon=True)
        notes = self

        class _Listener(event.Listener):
            def on_start(self, ev: Any) -> None:
                with notes._lock:
                    if notes.depth == 0:
                        notes.started = time.monotonic()
                        dispatcher = ev.data.get("dispatcher")
                        notes.name = getattr(getattr(dispatcher, "py_func", None),
                                             "__name__", "a kernel")
                    notes.depth += 1

            def on_end(self, ev: Any) -> None:
                with notes._lock:
                    notes.depth = max(0, notes.depth - 1)

        self._listener = _Listener()
        self._event: Any = event  # numba's event module (untyped)

    def __enter__(self) -> CompileNotes:
        self._event.register("numba:compile", self._listener)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._event.unregister("numba:compile", self._listener)
        if self.tty and self._drawn:
            self._write("\r\x1b[K")

    def _write(self, text: str) -> bool:
        from upright.app.live import write_quietly

        return write_quietly(self.stream, text)

    def _run(self) -> None:
        self._drawn = False
        while not self._stop.wait(self.every):
            with self._lock:
                busy, name, since = self.depth > 0, self.name, self.started
            if not busy:
                continue
            line = (f"upright: compiling {kernel_words(name)}, once "
                    f"({time.monotonic() - since:.0f} s so far)")
            if not self._write(f"\r\x1b[K{line}" if self.tty else f"{line}\n"):
                return
            self._drawn = True
            self.lines += 1
