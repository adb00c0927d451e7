"""The very first ``upright demo`` on a new machine against a warm one (issue 25: at most 2×).

A fresh virtual environment gets ``pip install .`` of this checkout (the README's first line;
pip's own download cache may hold the wheels); then ``upright demo`` runs in it three times:
the first (nothing compiled, nothing byte-compiled: numba's kernels and Python's ``.pyc`` of
every package are made then) and two warm ones. Each is a whole command in a fresh process.
A second cold run follows with only numba's cache emptied (``NUMBA_CACHE_DIR`` pointed at a
new folder), to separate the kernels' share from the byte-compiling's; then a user's first
command on their own robot, ``upright simulate`` of the ``upright init`` config, on an empty
numba cache and again warm.

    python benchmarks/bench_first_run.py [--out benchmarks/results/first_run.json]

The README's quick-start figures are generated from the JSON it writes
(``tests/doc_tables.py: first_run_sentence``; ``tests/test_readme.py`` checks them).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_startup import timed  # noqa: E402  (a whole command in a fresh process)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" /
                        "first_run.json")
    args = parser.parse_args()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "VIRTUAL_ENV"))}
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        venv = work / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        start = time.perf_counter()
        subprocess.run([str(venv / "bin" / "pip"), "install", "-q", str(ROOT)], check=True,
                       env=env)
        install = time.perf_counter() - start
        upright = str(venv / "bin" / "upright")
        runs = []
        for n in range(3):
            runs.append(timed([upright, "demo", "--out", f"demo{n}"], work, env))
            print(f"demo {n + 1}: {runs[-1]:.1f} s", flush=True)
        kernels_only = timed([upright, "demo", "--out", "demo-kernels"], work,
                             {**env, "NUMBA_CACHE_DIR": str(work / "numba-cache")})
        print(f"demo with only numba's cache cold: {kernels_only:.1f} s", flush=True)
        warm = timed([upright, "demo", "--out", "demo-warm"], work, env)
        # a user's first command on their own robot: simulate the init config, cold and warm
        timed([upright, "init", "robot.toml"], work, env)
        cold_env = {**env, "NUMBA_CACHE_DIR": str(work / "numba-simulate")}
        simulate_cold = timed([upright, "simulate", "robot.toml", "--out", "sim0"], work,
                              cold_env)
        simulate_warm = timed([upright, "simulate", "robot.toml", "--out", "sim1"], work,
                              cold_env)
        print(f"simulate, cold cache: {simulate_cold:.1f} s; warm {simulate_warm:.1f} s",
              flush=True)
    result = {
        "cpus": os.cpu_count(),
        "pip_install_s": round(install, 1),
        "first_s": round(runs[0], 1),
        "warm_s": [round(runs[1], 1), round(runs[2], 1), round(warm, 1)],
        "kernels_cold_s": round(kernels_only, 1),
        "simulate_cold_s": round(simulate_cold, 1),
        "simulate_warm_s": round(simulate_warm, 1),
        "ratio": round(runs[0] / statistics.median([runs[1], runs[2], warm]), 2),
        "measured": time.strftime("%Y-%m-%d"),
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
