"""The ``upright`` command: a thin layer over library calls.

Exit codes: 0 success, 1 the run failed (``--require-balance``), 2 bad input (one line on
stderr, no traceback; ``check`` lists every problem, one per line). Quiet by default: the
result and the files written; ``-v`` adds what was loaded, each step's time, the safety
events and the estimator's counters.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import traceback
from collections.abc import Iterator, Sequence
from typing import Any

from upright._outputs import (
    catching_interrupts,
    interrupted,
    received_signal,
    stopped_line,
)
from upright.app.commands.animate import _animate
from upright.app.commands.check import _check
from upright.app.commands.common import _Log
from upright.app.commands.compare import _compare
from upright.app.commands.demo import _demo
from upright.app.commands.design import _design
from upright.app.commands.export import _export
from upright.app.commands.init import _init
from upright.app.commands.pil import _pil
from upright.app.commands.plot import _plot
from upright.app.commands.run import _run
from upright.app.commands.simulate import _simulate
from upright.app.commands.studio import _studio
from upright.app.parser import EXIT_INTERNAL, EXIT_OK, EXIT_USAGE, build_parser
from upright.errors import UprightError


def _record(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.record import record

    return record(args, log.detail)


def _robust(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.robust import robust

    return robust(args, log.detail)


def _identify(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.identify import identify

    return identify(args, log.detail)


QUICK_COMMANDS = ("init", "check", "plot", "animate", "export")
"""Commands that run no compiled kernel."""


@contextlib.contextmanager
def _compile_notes(on: bool) -> Iterator[None]:
    """A line every second or so while numba compiles (no silent wait): on a machine's first
    run, and whenever a command first runs a kind of robot or controller."""
    if not on:
        yield
        return
    from upright.app.compiling import CompileNotes

    with CompileNotes(cold=not kernels_compiled()):
        yield


def kernels_compiled() -> bool:
    """Whether this machine has compiled upright's physics already (numba's cache holds the
    two-wheeler's or the cart-pole's, one of which every simulation and every EKF uses);
    True when that cannot be told."""
    try:
        from upright.plants import integrate

        kernels: tuple[Any, ...] = (integrate._cartpole_pass, integrate._wheeled_pass)
        # either: a process compiles only the kinds it runs (a seed-only machine has never
        # compiled the two-wheeler's physics, and is not new)
        return any(os.path.exists(kernel._cache._cache_file._index_path) for kernel in kernels)
    except Exception:  # numba's cache layout is its own: no note rather than a wrong one
        return True


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    commands = {"design": _design, "simulate": _simulate, "compare": _compare, "demo": _demo,
                "animate": _animate, "init": _init, "check": _check, "run": _run,
                "plot": _plot, "export": _export, "identify": _identify, "pil": _pil,
                "record": _record, "robust": _robust, "studio": _studio}
    verbose = 0
    try:
        args = build_parser().parse_args(argv)  # a Ctrl-C here too is one line
        verbose = args.verbose
        with catching_interrupts():
            compiles = args.command not in QUICK_COMMANDS
            quiet = bool(getattr(args, "json", False))  # --json: stderr as quiet as the spinners
            with _compile_notes(compiles and not quiet):  # any compile said
                code = commands[args.command](args, _Log(args.verbose))
        if interrupted():  # a library swallowed the KeyboardInterrupt: the command still ends
            raise KeyboardInterrupt
        return code
    except UprightError as error:
        print(f"upright: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # the reader (e.g. `head`) closed the pipe: not our failure
        sys.stderr.close()
        return EXIT_OK
    except KeyboardInterrupt as stop:
        number = (stop.args[0] if stop.args and isinstance(stop.args[0], int)
                  else received_signal())
        with contextlib.suppress(OSError):  # after SIGHUP the terminal may be gone
            print(stopped_line(number), file=sys.stderr)
        return 128 + number
    except Exception as error:  # a bug: one line, the traceback with -v
        if interrupted():  # a library broken by the interrupt it swallowed (numba's compiler
            # mid-compile: "no compiled object yet"): the interrupt is what ended the command
            number = received_signal()
            with contextlib.suppress(OSError):
                print(stopped_line(number), file=sys.stderr)
            return 128 + number
        if verbose:
            traceback.print_exc()
        text = " ".join(str(error).split())[:300]
        print(f"upright: internal error: {type(error).__name__}: {text} (this is a bug in "
              "upright; please report it, with -v for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
