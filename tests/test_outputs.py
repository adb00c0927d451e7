"""Outputs are all-or-nothing: a command that fails or is interrupted — a bug, Ctrl-C, a real
SIGINT to a real process — leaves the previous outputs byte for byte and no partial file; an
export replaces its own earlier output whole."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from upright.app.cli import main


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` (hidden ones too), by relative path."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.rglob("*") if ".partial" in p.name
                  or (p.name.startswith(".") and p.suffix in (".png", ".gif", ".mp4")))


@pytest.mark.parametrize(("raised", "code"), [(KeyboardInterrupt(), 130),
                                              (RuntimeError("the plot broke"), 3)])
@pytest.mark.parametrize("command", ["simulate", "compare"])
def test_a_command_that_stops_midway_leaves_the_previous_outputs(
        command: str, raised: BaseException, code: int, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main([command, "--out", str(out)]) == 0
    before = snapshot(out)
    assert "metrics.json" in before
    import upright.app.viz as viz

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise raised

    monkeypatch.setattr(viz, "plot", broken)  # after the CSV and the npz are written
    capsys.readouterr()
    assert main([command, "--out", str(out)]) == code
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert snapshot(out) == before
    assert leftovers(tmp_path) == []


def _swallowed() -> None:
    with contextlib.suppress(KeyboardInterrupt):  # caught and dropped, as some libraries do
        signal.raise_signal(signal.SIGINT)


def _inside_c() -> None:
    # where numba's compiler calls back into Python (its code cache) a KeyboardInterrupt
    # cannot be raised: Python prints "Exception ignored ..." and a traceback (seen once in the
    # suite, a Ctrl-C to a demo compiling on a cold cache). Here the same through libc's qsort
    import ctypes

    compare = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p)

    def interrupted(a: Any, b: Any) -> int:
        signal.raise_signal(signal.SIGINT)
        return 0

    items = (ctypes.c_int * 2)(2, 1)
    ctypes.CDLL(None).qsort(items, 2, ctypes.sizeof(ctypes.c_int), compare(interrupted))


@pytest.mark.parametrize("interrupt", [_swallowed, _inside_c], ids=["swallowed", "inside-c"])
def test_a_ctrl_c_that_never_surfaces_still_ends_the_command_with_nothing_moved(
        interrupt: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    # a real SIGINT to this process while the plot is drawn, which never reaches the command
    # as a KeyboardInterrupt: it must still end with 130, in one line, and move nothing
    out = tmp_path / "out"
    assert main(["simulate", "--out", str(out)]) == 0
    before = snapshot(out)
    import upright.app.viz as viz

    drawn = viz.plot

    def interrupted_plot(*args: Any, **kwargs: Any) -> Any:
        interrupt()
        return drawn(*args, **kwargs)

    monkeypatch.setattr(viz, "plot", interrupted_plot)
    capsys.readouterr()
    previous = signal.getsignal(signal.SIGINT)
    assert main(["simulate", "--out", str(out)]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["upright: interrupted"]
    assert snapshot(out) == before and leftovers(tmp_path) == []
    assert signal.getsignal(signal.SIGINT) is previous  # the handler was put back
    monkeypatch.setattr(viz, "plot", drawn)
    assert main(["simulate", "--out", str(out)]) == 0  # and the next command is not haunted


def test_plot_and_animate_replace_their_file_whole_or_not_at_all(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--out", str(tmp_path)]) == 0
    run = str(tmp_path / "run.npz")
    figure = tmp_path / "figure.png"
    figure.write_bytes(b"the old figure")
    import matplotlib.figure

    def broken(self: Any, path: Any, **kwargs: Any) -> None:
        Path(path).write_bytes(b"half a PNG")
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(matplotlib.figure.Figure, "savefig", broken)
        assert main(["plot", run, "--out", str(figure)]) == 130
    assert figure.read_bytes() == b"the old figure" and leftovers(tmp_path) == []
    assert main(["plot", run, "--out", str(figure)]) == 0
    assert figure.read_bytes().startswith(b"\x89PNG")
    assert oct(figure.stat().st_mode & 0o777) != oct(0o600)  # not mkstemp's private mode


def test_an_export_replaces_its_own_earlier_export_whole(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    out = tmp_path / "firmware"
    out.mkdir()
    (out / "notes.txt").write_text("mine")  # not an export's: never touched
    assert main(["export", "--target", "c", "--out", str(out)]) == 0
    c_files = set(snapshot(out))
    assert {"upright_loop.h", "upright_loop.c"} <= c_files
    assert main(["export", "--target", "arduino", "--out", str(out)]) == 0
    arduino = set(snapshot(out))
    assert not (c_files - {"notes.txt", ".upright-export.json"}) & arduino
    assert "upright_robot/upright_robot.ino" in arduino and "notes.txt" in arduino
    assert main(["export", "--target", "json", "--out", str(out)]) == 0
    assert set(snapshot(out)) == {"design.json", ".upright-export.json", "notes.txt"}
    assert not (out / "upright_robot").exists()  # the folder it left empty, gone
    assert (out / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_real_ctrl_c_to_a_real_demo_leaves_the_folder_as_it_was(tmp_path: Path,
                                                                  number: int) -> None:
    """Ctrl-C, and (regression) SIGTERM and SIGHUP, which killed the process and left a hidden
    .partial folder with half the outputs."""
    out = tmp_path / "upright-demo"
    out.mkdir()
    (out / "report.html").write_text("the last report")
    (out / "run.csv").write_text("t,x\n0,0\n")
    before = snapshot(out)
    process = subprocess.Popen([sys.executable, "-m", "upright", "demo", "--out", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any(tmp_path.glob(".upright-demo.*")):
            time.sleep(0.01)  # the stage exists: the demo is writing its files
        time.sleep(0.5)
        assert process.poll() is None
        process.send_signal(number)
        _, err = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 128 + number, err.decode()
    last = err.decode().strip().splitlines()[-1]
    assert last == ("upright: interrupted" if number == signal.SIGINT else
                    f"upright: stopped by {signal.Signals(number).name}; nothing half-written "
                    "was left")
    assert "Traceback" not in err.decode()
    assert snapshot(out) == before
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("library", ["_multiarray_umath", "scipy", "numba"])
@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_upright_is_still_importing_is_one_line_not_a_traceback(
        library: str, number: int, tmp_path: Path) -> None:
    """Issue 24: a Ctrl-C in the first second (numpy, scipy, numba being imported, before
    main() installs its handler) printed Python's traceback, or numpy's "bad install" page
    when it landed in numpy's C import. The entry point (upright_cli) handles it from its first
    line: one line, exit 128 + the signal. The signal is sent the moment the library's shared
    object is mapped into the process, so it lands inside the imports on any machine."""
    process = subprocess.Popen([sys.executable, "-m", "upright_cli", "design"], cwd=tmp_path,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    maps = Path(f"/proc/{process.pid}/maps")
    deadline = time.monotonic() + 60
    while process.poll() is None and time.monotonic() < deadline:
        with contextlib.suppress(OSError):
            if library in maps.read_text():
                break
        time.sleep(0.001)
    assert process.poll() is None, "the command ended before the library was imported"
    process.send_signal(number)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 128 + number, err
    assert "Traceback" not in err and err.count("\n") == 1 and err.startswith("upright: ")
    assert list(tmp_path.iterdir()) == []


SPIN_C = """
#include <time.h>
void spin(double seconds) {  /* a C call that does not return to Python for `seconds` */
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    do clock_gettime(CLOCK_MONOTONIC, &b);
    while ((b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec) < seconds);
}
"""

IN_COMPILER = """
import ctypes, sys
from pathlib import Path

from upright._outputs import catching_interrupts, staged

def compile_for_a_while(library):  # this file sits in numba/core/: numba's compiler, to the
    ctypes.CDLL(library).spin(ctypes.c_double(30.0))  # watcher; 30 s in one C call (LLVM's)

try:
    with catching_interrupts():
        with staged(Path(sys.argv[1])) as stage:
            (stage.path / "half.txt").write_text("half of an output")
            print("compiling", flush=True)
            compile_for_a_while(sys.argv[2])
except KeyboardInterrupt:
    print("upright: stopped by SIGTERM; nothing half-written was left", file=sys.stderr)
    sys.exit(143)
"""


def test_a_signal_inside_numbas_compiler_ends_the_command_within_seconds(tmp_path: Path
                                                                         ) -> None:
    """A SIGTERM or SIGHUP to a cold `upright demo` could take over a minute to act: numba's
    compiler spends up to half a minute in one call into LLVM, where no Python handler runs
    (and its typing code can swallow the KeyboardInterrupt raised in it): test_outputs' real
    demo timed out one time in three on a cold cache, py-spy showing it in LLVM's pass
    manager. A watcher thread reads the signal from the wakeup descriptor and, when the main
    thread is still in the compiler after a second, ends the command itself: the stage
    removed, the one line, 128 + the signal. Here the compiler's 30 s call is a C loop run
    from a frame in numba/core/, signalled 1 s in; without the watcher it ends in 29 s."""
    import shutil

    gcc = shutil.which("gcc") or shutil.which("cc")
    assert gcc is not None, "a C compiler (the export tests need one too)"
    (tmp_path / "spin.c").write_text(SPIN_C)
    library = tmp_path / "libspin.so"
    subprocess.run([gcc, "-O1", "-shared", "-fPIC", "-o", str(library), str(tmp_path / "spin.c")],
                   check=True, capture_output=True)
    script = tmp_path / "numba" / "core" / "compile_for_a_while.py"
    script.parent.mkdir(parents=True)
    script.write_text(IN_COMPILER)
    work = tmp_path / "work"
    work.mkdir()
    out = work / "out"
    process = subprocess.Popen([sys.executable, str(script), str(out), str(library)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert process.stdout is not None
        assert process.stdout.readline().strip() == b"compiling"
        time.sleep(1.0)
        sent = time.monotonic()
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
        took = time.monotonic() - sent
    finally:
        process.kill()
    assert process.returncode == 143, err.decode()
    assert err.decode().strip().splitlines()[-1] == ("upright: stopped by SIGTERM; nothing "
                                                     "half-written was left")
    assert "Traceback" not in err.decode()
    assert not out.exists() and leftovers(work) == []
    assert took < 5.0, took  # a second's grace, not the 29 s the call had left
