"""A machine's first ``upright demo``: the full-stack kernel compiled in a second process
(``upright.app.ahead``), the demo's single runs on the Python engine meanwhile — the same
files, bit for bit, as a warm demo's; and the kernels each run compiles are its own kinds'."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from upright.app import ahead as ahead_module
from upright.app.demo import demo_config, run_demo


def _fresh(code: str, cache: Path) -> str:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, env=env)
    return done.stdout


def test_a_cold_cache_is_told_by_the_full_stack_kernel_itself(tmp_path: Path) -> None:
    """stack_cached reads the index of the kernel of these kinds, compiling nothing: False on
    an empty cache; True for the kernel a run has compiled (the warm shared cache), False
    for kinds it has not (another controller)."""
    code = ("from upright.app.demo import demo_config\n"
            "from upright.sim._compiled import MADE\n"
            "from upright.sim._stack import stack_cached\n"
            "c = demo_config('seed')\n"
            "print(stack_cached(c.robot, c.controller('lqr'), c.actuator), len(MADE))\n")
    assert _fresh(code, tmp_path / "cache").split() == ["False", "0"]
    from upright.sim._stack import stack_cached

    config = demo_config("seed")
    config.run("lqr", estimator="ekf", engine="compiled")
    assert stack_cached(config.robot, config.controller("lqr"), config.actuator)


@pytest.mark.slow
def test_the_step_parts_compiled_beside_are_the_ones_a_run_loads_with_its_own_kinds(
        tmp_path: Path) -> None:
    """compile_step_parts caches every part of the EKF's step for the filter's own argument
    types: a second process's run then loads each part from the cache (a hit, no compile),
    and compiles the cart-pole's physics only, none of the two-wheeler's (the four kinds in
    one kernel were 15 s of a cold start)."""
    cache = tmp_path / "cache"
    setup = ("import json, numpy as np\n"
             "from upright.app.demo import demo_config\n"
             "from upright.estimate import _ekf, _ekf_kinds\n"
             "from upright.plants import integrate\n"
             "c = demo_config('seed')\n"
             "ekf = c.estimator('ekf', c.sensors(default=True), c.scenario.rate)\n"
             "y = np.zeros(len(ekf.channels))\n"
             "PARTS = ('_usable', '_joint_nis', '_gate', '_widen', '_sequential_update',\n"
             "         '_is_positive_definite', '_sandwich', '_add_into', '_copy_into')\n")
    _fresh(setup + "_ekf_kinds.compile_step_parts(ekf.step_arguments(y, 0.0, 0.005))\n", cache)
    found = json.loads(_fresh(setup + (
        "run = c.run('lqr', estimator='ekf', engine='python')\n"
        "assert run.status == 'completed'\n"
        "print(json.dumps({'parts': {p: [sum(getattr(_ekf, p).stats.cache_hits.values()),\n"
        "                                sum(getattr(_ekf, p).stats.cache_misses.values())]\n"
        "                            for p in PARTS},\n"
        "                  'kinds': sorted(n for n in ('_cartpole_pass', '_wheeled_pass',\n"
        "                      '_cartpole_motor', '_wheeled_motor')\n"
        "                      if getattr(integrate, n).signatures)}))\n"), cache))
    assert found["parts"] == {part: [1, 0] for part in found["parts"]}, found
    assert found["kinds"] == ["_cartpole_pass"]


def test_a_cold_demo_gives_the_warm_demos_files_bit_for_bit(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The demo told its cache is cold starts the helper, runs its single runs on the Python
    engine with the helper's EKF step, waits for the full-stack kernel before the Monte
    Carlo, and stops the helper: its numbers are the warm (compiled) demo's, bit for bit."""
    from upright.sim import _stack

    said: list[list[str]] = []
    stop = ahead_module.Ahead.stop

    def stopped(self: ahead_module.Ahead) -> None:
        said.append(list(self.said))
        stop(self)
        assert self.process.returncode == 0

    run_demo(tmp_path / "warm", "seed")  # the shared cache: compiled where covered
    monkeypatch.setattr(_stack, "stack_cached", lambda *args: False)
    monkeypatch.setattr(ahead_module.Ahead, "stop", stopped)
    cold = run_demo(tmp_path / "cold", "seed")
    assert said == [list(ahead_module.STAGES)]
    for name in ("run.csv", "metrics.json", "robustness.json"):
        assert (tmp_path / "cold" / name).read_bytes() == (tmp_path / "warm" / name).read_bytes()
    assert {f.name for f in cold.files} == {f.name for f in (tmp_path / "warm").iterdir()}


def test_the_helper_is_not_started_on_one_core(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ahead_module, "cores", lambda: 1)
    assert ahead_module.Ahead.start("seed") is None


def test_the_helper_refuses_what_it_does_not_know() -> None:
    done = subprocess.run([sys.executable, "-m", "upright.app.ahead", "demo", "mine"],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 2 and "usage" in done.stderr
