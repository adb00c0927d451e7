"""The ``upright`` command's entry point, outside the package: a Ctrl-C (or SIGTERM, SIGHUP)
that comes while ``upright`` and numpy, scipy and numba are still being imported (a second or
more on a small board) ends the command with one line and exit 128 + the signal, as it does once
the command runs, never with Python's traceback (nor numpy's "bad install" page, which is what
a Ctrl-C inside numpy's C import becomes)."""

from __future__ import annotations

import signal
import sys

_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_received: list[int] = []


def _stop(number: int, frame: object) -> None:
    _received.append(number)
    raise KeyboardInterrupt(number)


def main() -> int:
    """Import the command line, then run it; a signal during the imports ends it in one line.
    The command installs its own handlers (:func:`upright._outputs.catching_interrupts`)."""
    for number in _SIGNALS:
        if signal.getsignal(number) is not signal.SIG_IGN:  # nohup's, a background job's
            signal.signal(number, _stop)
    try:
        from upright.app.cli import main as run
    except BaseException as error:
        if not _received:
            if isinstance(error, Exception):  # a broken install: one line, not a page
                text = " ".join(str(error).split())[:300]
                print(f"upright: cannot start: {type(error).__name__}: {text}", file=sys.stderr)
                return 3
            raise
        came = int(_received[0])
        print("upright: interrupted while starting; nothing was written"
              if came == signal.SIGINT else
              f"upright: stopped by {signal.Signals(came).name} while starting; "
              "nothing was written", file=sys.stderr)
        return 128 + came
    signal.signal(signal.SIGINT, signal.default_int_handler)
    return run()
