"""Start-up: ``import upright`` leaves the heavy packages for later, and the compiled kernels
are cached on disk, so a second process compiles nothing (the times are benchmarks/)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from scipy.stats import chi2

from upright.estimate.kalman import chi2_1_quantile

HEAVY = ("numba", "scipy.signal", "scipy.stats", "matplotlib", "pydantic", "rich",
         "upright.drivers", "upright.runtime", "upright.config")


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
from upright.estimate import _ekf, _kf
from upright.plants import integrate
from upright.sense import _kernels
from upright.sim import _compiled
from upright.config import load_config
config = load_config({path!r})
for name in ("lqr", "pid"):
    config.run(name)  # the compiled engine
config.run("cascade", engine="python")  # the reference tick's compiled pieces
stats = {{}}
for module in (_ekf, _compiled, integrate, _kf, _kernels):
    for key, value in vars(module).items():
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
    assert {"upright.sim._compiled.stack_run", "upright.estimate._ekf.ekf_step",
            "upright.plants.integrate.advance", "upright.sense._kernels.sample_imu_encoder"
            } <= used
    compiled = {name: misses for name, (hits, misses) in stats.items() if misses}
    assert compiled == {}


@pytest.mark.parametrize("p", [0.5, 0.9, 0.95, 0.99, 0.9999])
def test_chi2_quantile_of_one_degree_of_freedom_is_scipys(p: float) -> None:
    assert chi2_1_quantile(p) == pytest.approx(chi2.ppf(p, 1), rel=1e-13)
