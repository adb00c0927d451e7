"""The margins table of docs/robust.md, made by code (test_duty_design checks the page holds it
as computed): each preset's loops, as `upright design` reports them."""

from __future__ import annotations

import copy
import math
import tomllib
from typing import Any

from upright.app.template import config_template
from upright.config import parse_config
from upright.robust.loops import ideal_loop, sampled_loop
from upright.robust.margins import margins
from upright.robust.turning import turning_loop


def _cells(m: Any, dt: float | None) -> list[str]:
    if not m.stable:
        return ["unstable", "", "", "", ""]
    up = "∞" if m.gain_up is None else f"{m.gain_up:.3g}"
    delay = f"{1e3 * m.delay:.3g} ms"
    if m.delay_periods is not None:
        delay += f" ({m.delay_periods:.3g} periods)"
    disk = "—" if m.disk is None else f"{m.disk:.3g}"
    return [f"{m.gain_down:.3g}", up, f"{m.phase:.3g}°", delay, disk]


def margins_table() -> str:
    """The markdown table's rows (header included)."""
    rows = ["| robot | loop | gain down | gain up | phase | delay | disk α |",
            "|---|---|---|---|---|---|---|"]
    seed = parse_config(tomllib.loads(config_template("seed")))
    for name, loop in (("LQR, continuous", ideal_loop(seed)), ("LQR at 200 Hz",
                                                               sampled_loop(seed)),
                       ("LQR + EKF at 200 Hz", sampled_loop(seed, "ekf"))):
        rows.append("| seed | " + " | ".join([name, *_cells(margins(loop), loop.dt)]) + " |")
    hobby_data = tomllib.loads(config_template("hobby"))
    for label, kind in (("EKF", "ekf"), ("Kalman", "kalman"),
                        ("complementary (τ = 1 s)", "complementary"),
                        ("TiltKalman", "tilt_kalman")):
        data = copy.deepcopy(hobby_data)
        data["estimator"]["kind"] = kind
        hobby = parse_config(data)
        if kind == "ekf":
            for name, loop in (("LQR, continuous", ideal_loop(hobby)),
                               ("LQR at 200 Hz", sampled_loop(hobby))):
                rows.append("| hobby | " + " | ".join([name, *_cells(margins(loop), loop.dt)])
                            + " |")
        loop = sampled_loop(hobby, kind)
        rows.append("| hobby | " + " | ".join([f"LQR + {label} at 200 Hz",
                                               *_cells(margins(loop), loop.dt)]) + " |")
    turning = parse_config(tomllib.loads(config_template("turning")))
    for name, kind, broken in (("LQR + EKF at 200 Hz, both wheels", "ekf", "both"),
                               ("LQR + EKF at 200 Hz, one wheel", "ekf", "left")):
        loop = turning_loop(turning, kind, broken)
        rows.append("| turning | " + " | ".join([name, *_cells(margins(loop), loop.dt)])
                    + " |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(margins_table())


def bench_rows(result: dict[str, Any]) -> tuple[str, str]:
    """docs/robust.md's cost table and the README's Monte Carlo row, from
    benchmarks/results/robust.json (what bench_robust.py measured)."""
    one = result["single_sample_s"]
    dask, threads, equal = result["big"], result["big_threads"], result["equal"]
    best = max(dask["samples_per_second"], threads["samples_per_second"])
    million = 1e6 / best / 3600
    low, high = threads["survival_ci95"]
    same = "the same SHA-256" if equal["identical"] else "DIFFERENT SHA-256s"

    def big(run: dict[str, Any], how: str, after: str = "") -> str:
        per_core = run["samples_per_second_per_core"]
        return (f"| `upright robust --samples {run['samples']:,}{how}`{after}, the whole command "
                f"in a fresh process | {run['seconds']:,.0f} s: {run['samples_per_second']:.1f} "
                f"samples a second, {per_core:.1f} per core ({100 * per_core * one:.0f}% of the "
                "single run's rate) |")

    table = "\n".join([
        "| what | measured |",
        "|---|---|",
        f"| one sample, in a warm process | {1e3 * one:.1f} ms: {1 / one:.1f} samples a second |",
        big(threads, "", " on this process's two threads (the default; `--threads N` to "
            "choose)"),
        big(dask, " --workers 2"),
        f"| a million samples at the faster rate | {million:.1f} h on these 2 cores; a "
        "cluster's cores divide it |",
        f"| the study's {equal['samples']:,} samples on one thread (`--threads 1`), on two, "
        "and on a 2-worker `LocalCluster` killed (SIGKILL, the command and its workers) at "
        f"{equal['parts_found']} of {equal['parts']} parts, then resumed | "
        f"{equal['serial_s']:.0f} s on one thread, {equal['threads_s']:.0f} s on two "
        f"({equal['serial_s'] / equal['threads_s']:.2f}×); {equal['killed_after_s']:.0f} s "
        f"to the kill and {equal['resumed_s']:.0f} s to finish; the three `samples.parquet` "
        f"files have {same} |",
        f"| the {threads['samples']:,} samples' survival | {100 * threads['survival']:.1f}% "
        f"(95% interval {100 * low:.1f}–{100 * high:.1f}%) |"])
    readme = (
        f"{threads['samples']:,} samples in {threads['seconds']:,.0f} s on the default two "
        f"threads ({threads['samples_per_second']:.1f} samples/s), {dask['seconds']:,.0f} s on "
        f"two Dask workers | one sample in a warm process: {1e3 * one:.1f} ms, "
        f"{1 / one:.1f} a second; a million samples take {million:.1f} h on these 2 cores. "
        f"The same study's {equal['samples']:,} samples on one thread "
        f"({equal['serial_s']:.0f} s), two ({equal['threads_s']:.0f} s) and on a 2-worker "
        f"`LocalCluster` killed (SIGKILL) at {equal['parts_found']} of {equal['parts']} parts "
        f"and resumed: {same}; {100 * threads['survival']:.1f}% of the robots survive")
    return table, readme


def _g(value: float) -> str:
    """A rate in two significant figures, as 9.8e6."""
    return f"{value:.2g}".replace("e+0", "e").replace("e+", "e")


def batch_row(result: dict[str, Any]) -> str:
    """The README's performance table's state-feedback batch row, from
    benchmarks/results/batch.json (what benchmarks/bench_batch.py measured)."""
    a, b = result["1024"], result["10000"]
    return ("| batch, 10 s at 100 Hz, 1 RK4 substep, no record (`bench_batch.py`) | N = 1,024: "
            f"{_g(a['upright'])} robot-steps/s; N = 10,000: {_g(b['upright'])} | Gymnasium "
            f"`CartPoleVectorEnv` (Euler) at the same N: {_g(a['cartpole'])} and "
            f"{_g(b['cartpole'])} env-steps/s ({a['upright'] / a['cartpole']:.2f}× and "
            f"{b['upright'] / b['cartpole']:.2f}×; target 2×) |")


def gym_row(result: dict[str, Any]) -> str:
    """The README's performance table's Gymnasium row, from benchmarks/results/gym.json (what
    benchmarks/bench_gym.py measured)."""
    ten, one = (result[f"upright/Balance-v0 vector, {s} substeps"]["median"] for s in (10, 1))
    single = result["upright/Balance-v0 single"]["median"]
    vec, pole = result["CartPoleVectorEnv"]["median"], result["CartPole-v1 single"]["median"]
    return (f"| `upright/Balance-v0`, the hobby robot's motors and sensors at 200 Hz "
            f"(`bench_gym.py`) | vector env, N = {result['N']:,}: {_g(ten)} env-steps/s with "
            f"the config's 10 RK4 substeps, {_g(one)} with 1; one env {_g(single)} | "
            f"`CartPoleVectorEnv` {_g(vec)} ({ten / vec:.2f}× and {one / vec:.2f}×; target "
            f"1×); `CartPole-v1` {_g(pole)} ({single / pole:.2f}×) |")


def studio_row(result: dict[str, Any]) -> str:
    """The README's performance table's studio row, from benchmarks/results/studio.json (what
    benchmarks/bench_studio.py measured in headless Chromium)."""
    seed, hobby, soak = result["seed"], result["hobby"], result["soak"]
    return ("| `upright studio`: the R slider stepped, from the key to the redrawn view, in "
            f"headless Chromium (`bench_studio.py`) | seed {seed['change_ms']['median']:.0f} ms "
            f"(p90 {seed['change_ms']['p90']:.0f}), hobby {hobby['change_ms']['median']:.0f} ms "
            f"(p90 {hobby['change_ms']['p90']:.0f}); target 150 ms | the same page redrawn "
            f"without computing {seed['redraw_only_ms']['median']:.0f} and "
            f"{hobby['redraw_only_ms']['median']:.0f} ms; the computation alone "
            f"{seed['compute_ms']['median']:.0f} and {hobby['compute_ms']['median']:.0f} ms. "
            f"Left open {soak['seconds'] / 60:.0f} min on a 50 Hz telemetry log: "
            f"{soak['fps']['min']:.0f}–{soak['fps']['max']:.0f} frames/s, the server "
            f"{soak['server_rss_mb'][0]:.0f} → {soak['server_rss_mb'][1]:.0f} MB, the page's "
            f"JavaScript heap {min(s['js_heap_mb'] for s in soak['samples']):.0f}–"
            f"{max(s['js_heap_mb'] for s in soak['samples']):.0f} MB |")


def first_run_sentence(result: dict[str, Any]) -> str:
    """The README's quick-start timing, from benchmarks/results/first_run.json (what
    benchmarks/bench_first_run.py measured: a fresh venv's first demo and warm ones)."""
    warm = sorted(result["warm_s"])
    median = warm[len(warm) // 2]
    return (f"in about {median:.0f} s on a {result['cpus']}-core machine (warm runs measured "
            f"{', '.join(f'{w:.1f}' for w in warm[:-1])} and {warm[-1]:.1f} s). The very "
            "first run in a fresh environment also compiles upright's kernels (the Monte "
            "Carlo's full-stack loop in a second process while the demo designs, simulates "
            "and animates) and byte-compiles its packages: "
            f"{result['first_s']:.0f} s here in all, "
            f"{result['ratio']:.1f}× a warm run ({result['kernels_cold_s']:.0f} s with only "
            "the kernels to compile); numba keeps them on disk, so this happens once")


def first_run_rows(result: dict[str, Any]) -> list[str]:
    """The README's performance table's rows of a fresh process's demo and a machine's first
    run, from benchmarks/results/first_run.json."""
    warm = sorted(result["warm_s"])
    return [f"| `upright demo`, a fresh process (`bench_first_run.py`) | {warm[0]:.1f}–"
            f"{warm[-1]:.1f} s warm; the first in a fresh environment {result['first_s']:.0f} s "
            f"| {result['ratio']:.2f}× a warm one (target 2×) |",
            "| first run on a new machine (a cold cache), `upright simulate` of the `upright "
            f"init` config | {result['simulate_cold_s']:.1f} s, once | warm "
            f"{result['simulate_warm_s']:.1f} s |"]


STUDY_TARGETS = {"imu density": 0.05, "swing l": 0.01, "swing I": 0.01, "balance l": 0.03,
                 "balance I": None, "balance gyro scale (absolute)": None, "wheels kA": 0.02}
"""Issue 26's targets for the study's worst errors (None: no target named)."""


def study_table(result: dict[str, Any]) -> str:
    """docs/identify.md's table of benchmarks/results/identify_study.json (what
    benchmarks/study_identify.py measured): each quantity's worst and median error, and how
    often its 95% interval held the truth, against the issue's targets."""
    rows = ["| quantity | estimates | worst error | median error | 95% interval held | target |",
            "|---|---|---|---|---|---|"]
    for name, row in result["quantities"].items():
        target = STUDY_TARGETS.get(name)
        unit = " (points of scale)" if "absolute" in name else ""
        missing = row.get("not_identified", 0)
        worst = f"{100 * row['worst_error']:.2f}%" + (f" ({missing} not identified: the "
                                                      "interval reached 0)" if missing else "")
        rows.append(
            f"| {name.replace(' (absolute)', '')}{unit} | {row['estimates']} | "
            f"{worst} | {100 * row['median_error']:.2f}% | "
            f"{row['held']} of {row['estimates']} ({100 * row['held_fraction']:.0f}%) | "
            + (f"within {100 * target:.0f}%, held ≥ 90%" if target else "held ≥ 90%") + " |")
    rows.append("")
    rows.append(f"{result['robots']} robots; the swing clipped the gyro's register on "
                f"{result['swings_that_clipped']} of them.")
    return "\n".join(rows)


def study_shortfalls(result: dict[str, Any]) -> str:
    """docs/identify.md's sentence on what the study found below issue 26's targets: each
    interval held less than 90% of the time, and each error beyond its target (how many)."""
    below = []
    for name, row in result["quantities"].items():
        shown = name.replace(" (absolute)", "")
        if row["held_fraction"] < 0.9:
            below.append(f"the {shown}'s interval held {row['held']} of {row['estimates']} "
                         f"({100 * row['held_fraction']:.0f}%)")
        target = STUDY_TARGETS.get(name)
        errors = [abs(e) for e, _ in result["each"][name] if math.isfinite(e)]
        beyond = sum(e > target for e in errors) if target else 0
        if beyond:
            below.append(f"{beyond} {shown} of {row['estimates']} beyond {100 * target:.0f}% "
                         f"(worst {100 * row['worst_error']:.2f}%)")
    return ("Below the targets: " + "; ".join(below) + "." if below
            else "Every row meets its target.")


PIL_NAMES = {"kalman": "Kalman (full covariance)", "steady_kalman": "steady-state Kalman",
             "tilt_kalman": "TiltKalman"}


def pil_cost_table(result: dict[str, Any]) -> str:
    """docs/robot.md's estimator-cost table of benchmarks/results/pil_costs.json (what
    benchmarks/pil_costs.py measured with ``upright pil`` on the simulated Uno): the step's and
    the whole loop iteration's cycles, as % of the period, and whether it fits."""
    rows = ["| estimator | rate | `up_step()` cycles (median / max) | loop, worst (% of the "
            "period) | flash / static SRAM (bytes) | on the Uno |", "|---|---|---|---|---|---|"]
    for row in result["rows"]:
        if row["step_percent"] > 100:
            verdict = (f"does not fit: a step takes up to {row['step_percent'] / 100:.1f} "
                       "periods" + ("; the CPU crashed, its painted stack down to the static "
                                    "data" if row["crashed"] and row["stack_headroom"] <= 0
                                    else "; the CPU crashed" if row["crashed"] else ""))
        elif row["crashed"]:
            verdict = ("the CPU crashed before its first step, its painted stack down to the "
                       "static data" if row["stack_headroom"] <= 0 else "the CPU crashed")
        elif not row["fits"]:
            verdict = (f"does not fit: {row['late']} late ticks in {result['seconds']:g} s"
                       if row["late"] else "does not fit")
        else:
            verdict = "fits"
        step = (f"{row['step_median']:,.0f} / {row['step_max']:,.0f}"
                if math.isfinite(row["step_median"]) else "—")
        loop = (f"{row['loop_max']:,.0f} ({row['loop_percent']:.0f}%)"
                if math.isfinite(row["loop_max"]) and row["step_percent"] <= 100 else "—")
        rows.append(f"| {PIL_NAMES[row['estimator']]} | {row['rate_hz']:g} Hz | {step} | "
                    f"{loop} | {row['flash']:,} / {row['sram']:,} | {verdict} |")
    rows.append("")
    rows.append("The EKF and the complementary filter are not exported (`export` has kalman, "
                "steady_kalman and tilt_kalman; for the EKF it writes the Kalman filter on its "
                "linearisation about upright).")
    return "\n".join(rows)


def dlpf_numbers() -> dict[str, str]:
    """docs/robust.md's figures of what the MPU-6050's DLPF does to the hobby loop's margins
    (:func:`upright.robust.loops.sampled_loop` with and without ``dlpf``)."""
    base = tomllib.loads(config_template("hobby"))
    out: dict[str, str] = {}
    for delay, suffix in ((0, ""), (1, "_late")):
        data = copy.deepcopy(base)
        data["estimator"]["kind"] = "complementary"
        data["scenario"]["delay_ticks"] = delay
        config = parse_config(data)
        for dlpf, tag in ((True, "cf"), (False, "cf_raw")):
            m = margins(sampled_loop(config, "complementary", dlpf=dlpf))
            out[tag + suffix] = f"{m.gain_up:.3g}"
            if delay == 0:
                out[tag + "_delay"] = f"{m.delay_periods:.3g}"
    ekf = parse_config(base)
    for dlpf, tag in ((True, "ekf"), (False, "ekf_raw")):
        out[tag] = f"{1e3 * margins(sampled_loop(ekf, 'ekf', dlpf=dlpf)).delay:.3g}"
    return out
