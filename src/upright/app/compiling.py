"""What a process says while numba compiles upright's kernels (a machine's first runs): a
line every :data:`EVERY` seconds naming the kernel and how long it has taken so far, so no
first run is a silent wait. Numba's own compile events say when a compile starts and ends;
a thread of this module prints while one lasts."""

from __future__ import annotations

import threading
import time
from typing import Any, TextIO

from upright.app.live import RedrawnLine

__all__ = ["COLD", "EVERY", "EVERY_PIPE", "CompileNotes", "kernel_words"]

EVERY = 1.0
"""Seconds between two redraws of the line on a terminal while a compile lasts."""
EVERY_PIPE = 5.0
"""Seconds between two lines elsewhere (a pipe, a log)."""

COLD = ("upright: compiling its kernels for this machine, once (numba keeps them on disk: "
        "later runs load them)")
"""The first line of a cold cache's first compile."""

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


class CompileNotes(RedrawnLine):
    """While inside: a line on ``stream`` every :data:`EVERY` s (:data:`EVERY_PIPE` on a
    pipe) of a compile in progress."""

    done = "\r\x1b[K"  # the note is gone once the compile is

    def __init__(self, stream: TextIO | None = None, every: float | None = None, *,
                 cold: bool = False) -> None:
        from numba.core import event

        super().__init__(stream, EVERY if every is None else every,
                         EVERY_PIPE if every is None else every, "upright-compiling")
        self.announce = cold  # a machine's first compile says what it is, once, with its line
        self.depth = 0
        self.started = 0.0
        self.name = ""
        self._lock = threading.Lock()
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
        super().__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        super().__exit__(*exc)
        self._event.unregister("numba:compile", self._listener)

    def line(self) -> str | None:
        with self._lock:
            busy, name, since = self.depth > 0, self.name, self.started
        if not busy:
            return None
        text = (f"upright: compiling {kernel_words(name)}, once "
                f"({time.monotonic() - since:.0f} s so far)")
        if self.announce:  # said only when a compile happens (a refused command says one line)
            self.announce = False
            text = f"{COLD}\n{text}"
        return text
