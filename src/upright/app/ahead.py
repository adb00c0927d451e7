"""A machine's first ``upright demo``: the full-stack kernel its Monte Carlo needs, compiled in a
second process while this one designs, simulates and animates.

numba compiles on one core, under a lock: a process cannot compile one kernel while it runs
another. The demo's single runs need no compiled full-stack loop (the Python engine gives the
same bits, in 0.2 s a run), but its 200-robot Monte Carlo and maps do, and compiling that loop
is the longest step of a cold start. So on a cold cache the demo starts ``python -m
upright.app.ahead demo ROBOT``. The EKF's step is the longest chain of compiles: the helper
compiles the step's parts while the demo compiles the model's functions, then (told
``models`` on its stdin) the step itself (and prints ``python``: the demo's own run on the
Python engine loads it), then the full-stack loop (and prints ``compiled``: the Monte Carlo
loads it). Both processes write numba's cache as any run does:
what the helper compiled is there for the next command too.

The helper runs only where there are two cores or more (on one it would only slow the demo
down) and is stopped when the demo ends, however it ends."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from typing import IO

__all__ = ["Ahead", "main"]

STAGES = ("python", "compiled")
"""What the helper says, in order: the Python engine's kernels are on disk; the full stack's."""


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class Ahead:
    """The helper process: started by :meth:`start`, waited for by :meth:`wait`."""

    def __init__(self, process: subprocess.Popen[str]) -> None:
        self.process = process
        self.said: list[str] = []

    @classmethod
    def start(cls, robot: str) -> Ahead | None:
        """The helper for the built-in ``robot``'s demo, or None where it would not help."""
        if cores() < 2:
            return None
        process = subprocess.Popen(
            [sys.executable, "-m", "upright.app.ahead", "demo", robot], text=True,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        return cls(process)

    def tell(self, what: str) -> None:
        """Tell the helper a step of this process is done (``models``: the EKF's model
        functions are on disk)."""
        try:
            assert self.process.stdin is not None
            self.process.stdin.write(what + "\n")
            self.process.stdin.flush()
        except (OSError, ValueError):  # the helper has ended: nothing to tell
            pass

    def wait(self, stage: str) -> bool:
        """Wait until the helper has said ``stage`` (or ended); whether it said it."""
        out: IO[str] | None = self.process.stdout
        while stage not in self.said and out is not None:
            line = out.readline()
            if not line:
                break
            self.said.append(line.strip())
        return stage in self.said

    def stop(self) -> None:
        """End the helper: waited for when it has said everything, else terminated."""
        if self.process.poll() is None and self.said != list(STAGES):
            self.process.terminate()
        try:
            self.process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:  # pragma: no cover - a helper that ignores TERM
            self.process.kill()
            self.process.wait()
        for stream in (self.process.stdin, self.process.stdout):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()


def main(argv: list[str]) -> int:
    """``python -m upright.app.ahead demo ROBOT``: compile what the demo of ``ROBOT`` runs."""
    if len(argv) != 2 or argv[0] != "demo" or argv[1] not in ("seed", "hobby"):
        print("usage: python -m upright.app.ahead demo seed|hobby", file=sys.stderr)
        return 2
    import numpy as np

    from upright.app.demo import demo_config
    from upright.estimate._ekf_kinds import compile_step_parts

    config = demo_config(argv[1])
    start = time.perf_counter()
    scenario = config.scenario
    assert scenario is not None
    suite = config.sensors(default=True)
    assert suite is not None  # the default sensors: an IMU and an encoder
    ekf = config.estimator("ekf", suite, scenario.rate)
    y, dt = np.zeros(len(ekf.channels)), 1.0 / scenario.rate
    compile_step_parts(ekf.step_arguments(y, 0.0, dt))  # while the demo compiles the model
    sys.stdin.readline()  # the demo's model functions are on disk (or the demo has ended)
    ekf.step(y, 0.0, dt)  # the step, its parts compiled here and the model loaded
    print(STAGES[0], flush=True)
    config.run("lqr", estimator="ekf", engine="compiled")
    print(STAGES[1], flush=True)
    print(f"compiled in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
