"""Start-up: ``import upright`` leaves the heavy packages for later, and the compiled kernels
are cached on disk, so a second process compiles nothing (the times are benchmarks/)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
from scipy.stats import chi2

from upright.estimate.kalman import chi2_1_quantile

HEAVY = ("numba", "scipy.signal", "scipy.stats", "matplotlib", "pydantic", "rich",
         "upright.drivers", "upright.runtime", "upright.config", "gymnasium", "upright.gym")


def _fresh(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    return done.stdout


def test_import_upright_leaves_the_heavy_packages_for_their_first_use() -> None:
    loaded = json.loads(_fresh(
        "import json, sys, upright\n"
        f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"))
    assert loaded == []
    after = json.loads(_fresh(
        "import json, sys, upright\nupright.load_config\n"
        "print(json.dumps([m for m in ('pydantic', 'upright.config') if m in sys.modules]))"))
    assert after == ["pydantic", "upright.config"]  # the lazy names do load what they need


RUN = """
import json, numba
from numba.core.registry import CPUDispatcher
import upright
from upright.estimate import _ekf, _ekf_kinds, _kf
from upright.plants import integrate
from upright.sense import _kernels
from upright.sim import _compiled
from upright.config import load_config
config = load_config({path!r})
for name in ("lqr", "pid"):
    config.run(name)  # the compiled engine
config.run("cascade", engine="python")  # the reference tick's compiled pieces
stats = {{}}
for module in (_ekf, _ekf_kinds, _compiled, integrate, _kf, _kernels):
    for key, value in {{**vars(module), **getattr(module, "MADE", {{}})}}.items():
        if isinstance(value, CPUDispatcher) and value.signatures:
            stats[module.__name__ + "." + key] = [sum(value.stats.cache_hits.values()),
                                                  sum(value.stats.cache_misses.values())]
print(json.dumps(stats))
"""


@pytest.mark.slow
def test_a_second_process_compiles_nothing(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from upright.app.cli import main

    config = tmp_path / "robot.toml"
    assert main(["init", str(config)]) == 0
    code = RUN.format(path=str(config))
    _fresh(code)  # the first process may compile (a cold cache), and writes the cache
    stats = json.loads(_fresh(code))
    used = {name for name, (hits, misses) in stats.items() if hits or misses}
    assert {"upright.sim._compiled.stack_run_cartpole_pass_ekf0_w0_c0",
            "upright.estimate._ekf_kinds.ekf_step_cartpole",
            "upright.plants.integrate.advance_cartpole_pass",
            "upright.sense._kernels.sample_imu_encoder"} <= used
    compiled = {name: misses for name, (hits, misses) in stats.items() if misses}
    assert compiled == {}


@pytest.mark.parametrize("p", [0.5, 0.9, 0.95, 0.99, 0.9999])
def test_chi2_quantile_of_one_degree_of_freedom_is_scipys(p: float) -> None:
    assert chi2_1_quantile(p) == pytest.approx(chi2.ppf(p, 1), rel=1e-13)


def test_a_cold_cache_is_told_and_a_warm_one_is_not(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # a fresh numba cache: nothing compiled yet; compiling the two plants' physics fills it
    code = ("from upright.app.cli import kernels_compiled\n"
            "before = kernels_compiled()\n"
            "import numpy as np\n"
            "from upright.plants import integrate as i\n"
            "z = np.zeros((0, 2)); dist = (z, np.zeros((0, 1)), np.zeros((0, 1)), z, "
            "np.zeros((0, 1)), np.zeros(0, dtype=np.int64), np.zeros((0, 1)), np.zeros((0, 1)))\n"
            "from upright import Robot\n"
            "from upright.presets import HOBBY\n"
            "for f, robot in ((i._cartpole_pass, Robot(0.5, 0.5, 0.15)),\n"
            "                 (i._wheeled_pass, HOBBY.robot)):\n"
            "    s = np.array([0.0, 0.0, 0.1, 0.0])\n"
            "    f(robot.kernel_params, s, 0.0, np.int64(0), np.int64(1), 0.001, 1.0, "
            "np.int64(0), dist, np.zeros((1, 1, 4)), np.ones(12))\n"
            "    assert s[3] > 0.0  # it tipped further: the kernel ran\n"
            "print(before, kernels_compiled())\n")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, env=env)
    assert done.stdout.split() == ["False", "True"]


def test_the_cold_cache_note_comes_with_the_first_compile_not_before_a_refusal(
        tmp_path, monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    """On a cold cache the note is said once, with the first compile's line; a command that
    is refused before it compiles anything stays one line (the note printed at start made a
    refusal two lines whenever the cache was cold, as on CI's clean machine)."""
    import io

    import numba
    import numpy as np

    from upright.app import cli
    from upright.app.compiling import COLD, CompileNotes

    monkeypatch.setattr(cli, "kernels_compiled", lambda: False)
    assert cli.main(["simulate", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("upright: error: ") and "\n" not in err, err

    @numba.njit
    def _fresh(a):  # type: ignore[no-untyped-def]
        total = 0.0
        for v in a:
            total += v
        return total

    out = io.StringIO()
    with CompileNotes(stream=out, every=0.01, cold=True):
        _fresh(np.ones(3))
    said = out.getvalue().splitlines()
    assert said[0] == COLD and said[1].startswith("upright: compiling ")
    assert said.count(COLD) == 1


def test_a_compile_in_progress_is_said_every_so_often() -> None:
    """A cold cache's compiles are not a silent wait: while one lasts, a line names what is
    compiling and for how long (a fresh function, which no cache holds)."""
    import io

    import numba
    import numpy as np

    from upright.app.compiling import CompileNotes, kernel_words

    @numba.njit
    def _solve_it(a):  # type: ignore[no-untyped-def]
        total = 0.0
        for v in a:
            total += v * v
        return total

    out = io.StringIO()
    with CompileNotes(stream=out, every=0.01) as notes:
        _solve_it(np.ones(3))
        lines_during = notes.lines
        time.sleep(0.3)  # after the compile: nothing more is said
    said = out.getvalue().splitlines()
    assert lines_during >= 2 and len(said) == lines_during
    assert all(line.startswith("upright: compiling solve it, once (") for line in said)
    assert kernel_words("stack_run_cartpole_pass") == "the full-stack loop"
    assert kernel_words("model_f") == "the EKF's model"
