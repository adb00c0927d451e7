"""The Monte Carlo at scale, on the hobby robot's full stack (MPU-6050 + encoders → EKF → LQR
→ PWM mapper → two motors on a sagging battery → the nonlinear plant), 5 s a sample:

1. the single run: one sample in this (warm) process, the median of 30 — what a sample costs;
2. ``upright robust --samples 100000`` as a whole command in a fresh process — on this
   process's threads (the default: one a core) and with ``--workers 2`` (its cluster's start,
   the workers' numba cache loads and the Parquet writes included);
3. the same 20,000-sample study on one thread (``--threads 1``), on the default threads, and
   on a 2-worker LocalCluster that is killed (SIGKILL) halfway and then resumed: the three
   samples files' SHA-256.

Writes benchmarks/results/robust.json. Usage: python benchmarks/bench_robust.py [--quick]
(--quick: 2,000 and 1,000 samples, to try the script).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROBUST = """
[robust]
duration = 5.0
chunk = 500
"wheeled_robot.body_mass" = {dist = "uniform", rel_range = 0.1}
"wheeled_robot.com_height" = {dist = "uniform", rel_range = 0.1}
"battery.voltage" = {dist = "uniform", low = 10.5, high = 12.6}
"imu.gyro_noise_density" = {dist = "uniform", low = 5e-5, high = 3e-4}
"disturbance[0].impulse" = {dist = "uniform", low = 0.0, high = 0.8}
"disturbance[0].time" = {dist = "uniform", low = 1.0, high = 3.0}
"""


def config(folder: Path) -> Path:
    path = folder / "hobby.toml"
    subprocess.run([sys.executable, "-m", "upright", "init", str(path), "--robot", "hobby"],
                   check=True, capture_output=True)
    text = path.read_text()
    text = text[:text.index("\n# [robust]")] + "\n"  # init's own study, replaced by this one
    path.write_text(text.replace("time = 5.0 ", "time = 2.0 ") + ROBUST)
    return path


def single(path: Path, repeats: int = 30) -> float:
    from upright.robust.monte_carlo import Study, run_sample

    study = Study.from_file(path)
    run_sample(study, 0)  # the compiled kernels loaded
    times = []
    for i in range(repeats):
        start = time.perf_counter()
        run_sample(study, i)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def command(path: Path, out: Path, samples: int, *extra: str) -> float:
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "upright", "robust", str(path), "--samples",
                           str(samples), "--out", str(out), "--json", "-v", *extra],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"exit {done.returncode}: {done.stderr[-3000:]}")
    return time.perf_counter() - start


def killed_and_resumed(path: Path, out: Path, samples: int) -> dict[str, float]:
    args = [sys.executable, "-m", "upright", "robust", str(path), "--samples", str(samples),
            "--out", str(out), "--json", "--workers", "2"]
    start = time.perf_counter()
    job = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           start_new_session=True)
    parts = samples // 500
    while len(list((out / "parts").glob("*.parquet"))) < parts // 2:
        time.sleep(0.2)
    os.killpg(job.pid, signal.SIGKILL)  # the command and its cluster's workers
    job.wait()
    first = time.perf_counter() - start
    found = len(list((out / "parts").glob("*.parquet")))
    start = time.perf_counter()
    subprocess.run(args, check=True, capture_output=True)
    return {"killed_after_s": first, "parts_found": found, "parts": parts,
            "resumed_s": time.perf_counter() - start}


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    big, equal = (2_000, 1_000) if args.quick else (100_000, 20_000)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = config(folder)
        one = single(path)
        print(f"single sample (warm, median of 30): {1e3 * one:.1f} ms", flush=True)
        runs = {}
        for name, extra in (("threads", ()), ("workers", ("--workers", "2"))):
            seconds = command(path, folder / f"big-{name}", big, *extra)
            rate = big / seconds
            print(f"{big} samples, {' '.join(extra) or 'threads (default)'}, whole command: "
                  f"{seconds:.0f} s = {rate:.1f} samples/s = {rate / 2:.1f} a core (single "
                  f"run: {1 / one:.1f} a second)", flush=True)
            summary = json.loads((folder / f"big-{name}" / "summary.json").read_text())
            runs[name] = {"samples": big, "seconds": seconds, "samples_per_second": rate,
                          "samples_per_second_per_core": rate / 2,
                          "survival": summary["survival"],
                          "survival_ci95": summary["survival_ci95"],
                          "sha256": digest(folder / f"big-{name}" / "samples.parquet")}
        serial_s = command(path, folder / "serial", equal, "--threads", "1")
        threads_s = command(path, folder / "threads", equal)
        resumed = killed_and_resumed(path, folder / "dask", equal)
        a = digest(folder / "serial" / "samples.parquet")
        t = digest(folder / "threads" / "samples.parquet")
        b = digest(folder / "dask" / "samples.parquet")
        print(f"{equal} samples: one thread {serial_s:.0f} s, two {threads_s:.0f} s; "
              f"LocalCluster killed after {resumed['killed_after_s']:.0f} s with "
              f"{resumed['parts_found']} of {resumed['parts']} parts, resumed in "
              f"{resumed['resumed_s']:.0f} s; SHA-256 {a[:16]}, {t[:16]}, {b[:16]}: "
              f"{'equal' if a == b == t else 'DIFFERENT'}")
        result = {
            "single_sample_s": one, "big": runs["workers"], "big_threads": runs["threads"],
            "equal": {"samples": equal, "serial_s": serial_s, "threads_s": threads_s,
                      **resumed, "serial_sha256": a, "threads_sha256": t,
                      "dask_resumed_sha256": b, "identical": a == b == t},
            "cpu_count": os.cpu_count()}
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / ("robust-quick.json" if args.quick else "robust.json")).write_text(
        json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
