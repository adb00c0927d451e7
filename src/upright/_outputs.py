"""All-or-nothing outputs: a command writes its files into a hidden folder beside the target,
and moves them into place only once every one of them is written. A command that fails or is
interrupted leaves the previous outputs as they were and no partial file.

The move is one ``os.replace`` per file (atomic on POSIX): a reader sees an old file or a new
one, never half of one. Under :func:`catching_interrupts` (the command line), a Ctrl-C is
remembered as well as raised: a stage is never moved into place once one has come, even if a
library swallowed the ``KeyboardInterrupt``, and one that comes while the files are being moved
waits until all of them are.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from upright.errors import ConfigError

__all__ = ["Stage", "acknowledge_interrupt", "catching_interrupts", "interrupted",
           "received_signal", "staged", "staged_file", "stopped_line"]

_received = threading.Event()
_deferred = threading.Event()  # set while files are moved: a Ctrl-C then waits for the end


_signal = [int(signal.SIGINT)]  # the last signal that ended a command
_handled = threading.Event()  # the signal's Python handler ran (the main thread has it)
SWALLOWED = 5.0  # s after a signal whose handler ran that the command may still take to end
_open: set[Path] = set()  # the stages and staged files in use: what an interrupt removes

GRACE = 1.0
"""Seconds a signal waits for the main thread before the watcher ends the command itself: a
signal's Python handler runs only between Python steps, and numba's compiler spends up to half
a minute in one call into LLVM (a SIGHUP to a cold `upright demo` ran on for over 60 s)."""


def _on_interrupt(number: int, frame: Any) -> None:
    _received.set()
    _handled.set()
    _signal[0] = int(number)
    if not _deferred.is_set():
        raise KeyboardInterrupt


def stopped_line(number: int) -> str:
    """The one line a command interrupted by signal ``number`` ends with."""
    if number == signal.SIGINT:
        return "upright: interrupted"
    return (f"upright: stopped by {signal.Signals(number).name}; nothing half-written was "
            "left")


def _compiling() -> bool:
    """Whether the main thread is inside numba's compiler (its Python or LLVM)."""
    frame = sys._current_frames().get(threading.main_thread().ident or -1)
    inside = (f"{os.sep}llvmlite{os.sep}", f"{os.sep}numba{os.sep}core{os.sep}")
    while frame is not None:
        if any(part in frame.f_code.co_filename for part in inside):
            return True
        frame = frame.f_back
    return False


def _watch(reader: Any, stop: threading.Event) -> None:
    """The signals as they come (the wakeup descriptor: written by the C handler at once,
    whatever the main thread is doing). One whose handler has not run in :data:`GRACE`, or
    whose KeyboardInterrupt was swallowed (the command still going :data:`SWALLOWED` s on),
    while the main thread is inside numba's compiler ends the command here: the open stages
    removed, the command's one line, exit 128 + the signal — what the main thread would have
    done. (The compiler spends up to half a minute in one call into LLVM, where no Python
    handler runs, and its typing code swallows a KeyboardInterrupt raised in it.)"""
    import time

    while not stop.is_set():
        try:
            data = reader.recv(64)
        except OSError:
            return
        if not data or stop.is_set():
            return
        for number in data:
            if number not in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                continue
            if signal.getsignal(number) is not _on_interrupt:
                continue  # a handler of the command's own (the runtime's): it decides
            _handled.clear()
            start = time.monotonic()
            while time.monotonic() < start + GRACE and not _handled.is_set():
                if stop.wait(0.02):
                    return
            if _handled.is_set():
                # the handler ran; if its KeyboardInterrupt was swallowed in a callback from
                # C (numba's), the command goes on: give it a few seconds to end
                while time.monotonic() < start + SWALLOWED:
                    if stop.wait(0.05):
                        return
            if not _compiling():
                continue
            while _deferred.is_set():  # files moving: they finish first (a few ms)
                time.sleep(0.01)
            for path in list(_open):
                if path.is_dir():
                    shutil.rmtree(path, ignore_errors=True)
                else:
                    path.unlink(missing_ok=True)
            with contextlib.suppress(OSError, ValueError):
                sys.stderr.write(stopped_line(number) + "\n")
                sys.stderr.flush()
            os._exit(128 + number)


@contextmanager
def catching_interrupts() -> Iterator[None]:
    """Within the block (main thread only), SIGINT — and SIGTERM and SIGHUP, which would
    otherwise kill the process before its staged outputs are cleaned up — raise
    ``KeyboardInterrupt`` and are remembered (:func:`interrupted`, :func:`received_signal`);
    the previous handlers are put back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received.clear()
    _signal[0] = int(signal.SIGINT)
    numbers = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    previous = {number: signal.signal(number, _on_interrupt) for number in numbers}
    hook = sys.unraisablehook
    stop = threading.Event()  # set when the block ends: the watcher and re-deliveries stand down

    def quiet(unraisable: Any) -> None:
        # a Ctrl-C that lands in a callback from C (numba's compiler caching its code) cannot
        # be raised there: Python prints it as "Exception ignored" with a traceback. It is
        # remembered above and ends the command (the watcher ends it if the compiler goes
        # on in LLVM; main() if the compiler fails for it); the user sees one line.
        if not isinstance(unraisable.exc_value, KeyboardInterrupt):
            hook(unraisable)


    sys.unraisablehook = quiet
    import socket

    reader, writer = socket.socketpair()
    writer.setblocking(False)
    try:
        old_fd = signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    except ValueError:  # not the main thread of the main interpreter after all
        old_fd = None
    watcher = threading.Thread(target=_watch, args=(reader, stop), name="upright-signals",
                               daemon=True)
    if old_fd is not None:
        watcher.start()
    try:
        yield
    finally:
        stop.set()
        if old_fd is not None:
            signal.set_wakeup_fd(old_fd)
            with contextlib.suppress(OSError):
                writer.send(b"\0")  # wakes the watcher, which sees stop
            watcher.join(timeout=1.0)
        reader.close()
        writer.close()
        for number, handler in previous.items():
            signal.signal(number, handler)
        sys.unraisablehook = hook


def interrupted() -> bool:
    """Whether a Ctrl-C (or SIGTERM, SIGHUP) came within :func:`catching_interrupts`."""
    return _received.is_set()


def acknowledge_interrupt() -> int:
    """A command that handled the interrupt itself (``record`` writes what it read): files
    move again, and the command's exit code is its own. Returns the signal's number."""
    _received.clear()
    return _signal[0]


def received_signal() -> int:
    """The signal that interrupted the command (SIGINT when none did)."""
    return _signal[0]


@contextmanager
def _moving() -> Iterator[None]:
    if _received.is_set():
        raise KeyboardInterrupt  # it came, and something swallowed it: nothing is moved
    _deferred.set()
    try:
        yield
    finally:
        _deferred.clear()
    if _received.is_set():
        raise KeyboardInterrupt  # it came while the files moved: they are all in place


class Stage:
    """Where a command writes (``path``, a hidden folder beside ``target``) and where its
    files go when it is done (:meth:`final`)."""

    def __init__(self, path: Path, target: Path) -> None:
        self.path, self.target = path, target

    def final(self, written: Path) -> Path:
        """The path a file written in the stage has once moved into place."""
        return self.target / Path(written).relative_to(self.path)

    def commit(self) -> list[Path]:
        """Move every staged file into place (sub-folders kept); the files, as moved."""
        moved = []
        sources = sorted(p for p in self.path.rglob("*") if p.is_file())
        for source in sources:  # every place checked before any file moves: all or nothing
            destination = self.final(source)
            for place in (destination, *destination.parents):
                if place == self.target:  # the folder itself (a link to one is fine)
                    break
                if place.is_symlink() or (place.exists() and (
                        place.is_dir() if place == destination else not place.is_dir())):
                    what = ("a folder" if place.is_dir() and not place.is_symlink() else
                            "a link" if place.is_symlink() else "a file")
                    raise ConfigError(f"{destination}: {place} is {what}, in the way of the "
                                      "file this writes; move it away")
        with _moving():
            self.target.mkdir(parents=True, exist_ok=True)
            for source in sources:
                destination = self.final(source)
                destination.parent.mkdir(parents=True, exist_ok=True)
                os.replace(source, destination)
                moved.append(destination)
            shutil.rmtree(self.path, ignore_errors=True)
        return moved


@contextmanager
def staged(out: str | Path, option: str = "--out") -> Iterator[Stage]:
    """A stage for the folder ``out``: moved into place when the block ends normally, deleted
    when it raises (or is interrupted)."""
    target = Path(out)
    parent = target.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        if target.exists() and not target.is_dir():
            raise ConfigError(f"{option} {out}: is a file, not a folder")
        stage = Stage(Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial",
                                            dir=parent)), target)
        _open.add(stage.path)
    except OSError as error:
        blocker = next((p for p in target.resolve().parents if p.exists()), None)
        why = (f"{blocker} is a file" if blocker is not None and not blocker.is_dir()
               else error.strerror or str(error))
        raise ConfigError(f"{option} {out}: cannot create the folder: {why}") from None
    try:
        yield stage
        stage.commit()
    except OSError as error:
        shutil.rmtree(stage.path, ignore_errors=True)
        raise ConfigError(f"{option} {out}: cannot write: {error.strerror or error}") from None
    except BaseException:
        shutil.rmtree(stage.path, ignore_errors=True)
        raise
    finally:
        _open.discard(stage.path)


@contextmanager
def staged_file(path: str | Path, option: str = "--out") -> Iterator[Path]:
    """A temporary file beside ``path`` (same suffix, so writers that read it still can),
    moved onto ``path`` when the block ends normally and deleted when it raises."""
    target = Path(path)
    try:
        handle, name = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=target.suffix,
                                        dir=target.resolve().parent)
        os.close(handle)
    except OSError as error:
        raise ConfigError(f"{option} {path}: cannot write: {error.strerror or error}") from None
    temporary = Path(name)
    _open.add(temporary)
    mask = os.umask(0)
    os.umask(mask)
    temporary.chmod(0o666 & ~mask)  # mkstemp's 0600 would be the output's mode
    try:
        yield temporary
        with _moving():
            os.replace(temporary, target)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise ConfigError(f"{option} {path}: cannot write: {error.strerror or error}") from None
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    finally:
        _open.discard(temporary)


def figure_file(option: str, path: str | Path) -> Path:
    """``path`` as a figure file matplotlib can write (its suffix one of its formats), else a
    :class:`~upright.errors.ConfigError` naming ``option``: checked before the work."""
    from matplotlib.backend_bases import FigureCanvasBase

    path = Path(path)
    kinds = FigureCanvasBase.get_supported_filetypes()
    if path.suffix.lower().lstrip(".") not in kinds:
        raise ConfigError(f"{option} {path}: expected a figure file ending in "
                          f"{', '.join('.' + k for k in sorted(kinds))}")
    return path
