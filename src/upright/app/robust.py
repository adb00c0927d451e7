"""``upright robust CONFIG``: how close to falling — the Monte Carlo of the ``[robust]`` table,
the survival maps (``--map push|roa|grid``) and the replay of one sample (``--replay I``)."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.markup import escape

from upright._json import dumps as strict_json
from upright._outputs import staged_file
from upright.app.figures import save_figure
from upright.app.parser import EXIT_FAILED, EXIT_INTERNAL, EXIT_OK
from upright.errors import ConfigError, ParameterError
from upright.robust.monte_carlo import Study, ran, run_sample, summarize

__all__ = ["grid_figure", "robust", "survival_figure"]


def robust(args: argparse.Namespace, detail: Any) -> int:
    """Run the command; returns the exit code."""
    from upright.robust.monte_carlo import MAX_WORKERS

    if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
        raise ConfigError(f"--workers {args.workers}: expected an integer from 1 to "
                          f"{MAX_WORKERS}")
    cores = os.cpu_count() or 1
    if args.workers is not None and args.workers > cores:
        print(f"upright: warning: --workers {args.workers} on {cores} cores: each worker is a "
              "process with its own memory and compiled kernels; more than the cores is "
              "slower, not faster", file=sys.stderr)
    if args.threads is not None and not 1 <= args.threads <= MAX_WORKERS:
        raise ConfigError(f"--threads {args.threads}: expected an integer from 1 to "
                          f"{MAX_WORKERS}")
    if args.threads is not None and (args.workers is not None or args.scheduler is not None):
        raise ConfigError(f"--threads {args.threads}: runs samples in this process; with "
                          "--workers or --scheduler each worker runs one at a time")
    if args.workers is not None and args.scheduler is not None:
        raise ConfigError("--workers starts a cluster here and --scheduler uses one: give one")
    if args.points is not None:
        from upright.robust.maps import check_points

        try:
            check_points(args.points)
        except ParameterError as error:  # the maps' own bound, named as the user wrote it
            raise ConfigError(f"--points {args.points}: expected {error.expected}") from None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {args.out}: is a file; expected a folder (made if missing)")
    study = Study.from_file(args.config, samples=args.samples, seed=args.seed, chunk=args.chunk)
    detail(f"study {study.key}: {study.settings.samples} samples of "
           f"{study.settings.duration:g} s, {len(study.parameters)} uncertain parameters")
    try:
        if args.replay is not None:
            return _replay(args, study, out)
        if args.map is not None:
            return _map(args, study, out)
        return _monte_carlo(args, study, out, detail)
    except OSError as error:  # a full disk, a read-only folder, a file too large: the user's
        where = f" {error.filename}" if error.filename else ""
        text = " ".join(str(error.strerror or error).split())
        raise ConfigError(f"--out {args.out}: cannot write{where}: {text}") from None


def _monte_carlo(args: argparse.Namespace, study: Study, out: Path, detail: Any) -> int:
    from upright.robust.monte_carlo import default_threads
    from upright.robust.sweep import read_samples, rich_progress, sweep

    bar, advance = rich_progress(study.settings.samples,
                                 enabled=False if args.json else None)
    found: list[int] = []

    def counted(n: int) -> None:
        found.append(n)
        advance(n)

    start = time.perf_counter()
    import importlib.util

    if args.workers and not args.json and importlib.util.find_spec("distributed"):
        print(f"upright: starting a Dask cluster of {args.workers} worker processes; each "
              "imports upright and loads its compiled kernels before its first sample (the "
              "bar waits for them)", file=sys.stderr)
    with bar:
        path = sweep(study, out, workers=args.workers, scheduler=args.scheduler,
                     progress=counted, threads=args.threads)
    seconds = time.perf_counter() - start
    columns = read_samples(path)
    summary = summarize(columns, study)
    ran = sum(found[1:])  # the first call counts the samples a resumed sweep found done
    summary["timing"] = {"seconds": seconds, "samples_run": ran, "resumed_with": found[0],
                         "samples_per_second": ran / seconds if seconds > 0 else None,
                         "workers": args.workers or (None if args.scheduler else 1),
                         "threads": (1 if args.workers or args.scheduler
                                     else args.threads or default_threads())}
    files = [str(path)]
    worst_dir = out / "worst"
    worst_dir.mkdir(parents=True, exist_ok=True)
    for index in summary["worst"]:
        _, result = run_sample(study, index, record=True)
        if result is not None:
            files.append(str(result.save(worst_dir / f"sample-{index}.npz")))
    figure = out / "robust.png"
    with staged_file(figure) as staged:
        save_figure(survival_figure(columns, summary, study), staged, dpi=110)
    files.append(str(figure))
    summary_path = out / "summary.json"
    with staged_file(summary_path) as staged:
        staged.write_text(strict_json(summary, indent=1) + "\n")
    files.append(str(summary_path))
    detail(f"{seconds:.3g} s")
    if args.json:
        print(strict_json({"summary": summary, "files": files}))
    else:
        _print_summary(summary, study, files)
    if not summary["valid"]:  # nothing to say of a robot: every draw was not one
        print(f"upright: every one of the {summary['samples']} samples drew a robot that is not "
              f"valid ({summary['first_invalid']}): narrow the [robust] distributions",
              file=sys.stderr)
        return EXIT_FAILED
    if summary["errors"]:  # a bug in upright: the sweep's results are written, and it says so
        print(f"upright: internal error: {len(summary['errors'])} samples raised (the first, "
              f"sample {summary['errors'][0]}: {summary['first_error']}; replay it with "
              f"--replay {summary['errors'][0]} -v); the others' results are in {out} (this "
              "is a bug in upright; please report it)", file=sys.stderr)
        return EXIT_INTERNAL
    return EXIT_OK


def _print_summary(summary: dict[str, Any], study: Study, files: list[str]) -> None:
    from rich.table import Table

    console = Console()
    low, high = summary["survival_ci95"]
    console.print(f"[bold]upright robust[/bold] — {escape(study.source)}: {summary['valid']} "
                  f"samples of {study.settings.duration:g} s, the design as written against "
                  "the robots \\[robust] describes")
    console.print(f"  survived {summary['survived']} of {summary['valid']}: "
                  f"{100 * summary['survival']:.1f}% (95% interval {100 * low:.1f}–"
                  f"{100 * high:.1f}%)")
    if summary["invalid"]:
        console.print(f"  {summary['invalid']} samples drew a robot that is not valid, left "
                      f"out: {summary['first_invalid']}")
    table = Table(title="Distributions", title_justify="left")
    for column in ("", "mean", "5%", "median", "95%", "max"):
        table.add_column(column, justify="left" if not column else "right")
    for name, label in (("peak_tilt_deg", "peak tilt (°)"), ("drift_m", "drift (m)"),
                        ("effort_rms", "effort, RMS"), ("effort_peak", "effort, peak")):
        d = summary[name]
        if d is not None:
            table.add_row(label, *(f"{d[k]:.3g}" for k in ("mean", "p5", "p50", "p95", "max")))
    console.print(table)
    if summary["sensitivity"]:
        ranks = Table(title="What matters most (Spearman's rank correlation)",
                      title_justify="left")
        for column in ("parameter", "with survival", "with peak tilt"):
            ranks.add_column(column, justify="left" if column == "parameter" else "right")
        for row in summary["sensitivity"]:
            ranks.add_row(row["parameter"], *("—" if row[k] is None else f"{row[k]:+.2f}"
                                              for k in ("rho_survival", "rho_peak_tilt")))
        console.print(ranks)
    timing = summary["timing"]
    resumed = (f", {timing['resumed_with']} found done in the output directory"
               if timing["resumed_with"] else "")
    console.print(f"  ran {timing['samples_run']} samples in {timing['seconds']:.3g} s"
                  + (f" ({timing['samples_per_second']:.3g} a second)" if timing["samples_run"]
                     else "") + resumed)
    console.print(f"  worst samples (replay: --replay I): {summary['worst']}")
    for f in files:
        console.print(f"  wrote {f}")


def survival_figure(columns: dict[str, Any], summary: dict[str, Any], study: Study) -> Any:
    """Peak tilt and drift histograms, and the parameter that matters most against the peak
    tilt, survivors and falls apart."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    valid = ran(columns["status"])
    up = np.asarray(columns["survived"], dtype=bool)
    fig, axes = plt.subplots(1, 3, figsize=(11, 4))  # a page's width at 100 dpi: text ≥ 9 px
    for ax, name, label in ((axes[0], "peak_tilt_deg", "peak tilt (°)"),
                            (axes[1], "drift_m", "largest drift (m)")):
        values = np.asarray(columns[name], dtype=float)
        bins = np.histogram_bin_edges(values[valid], bins=40)
        ax.hist(values[valid & up], bins=bins, color="tab:blue", label="stayed up")
        ax.hist(values[valid & ~up], bins=bins, color="tab:red", alpha=0.8, label="fell")
        ax.set_xlabel(label)
        ax.set_ylabel("samples")
        ax.legend()
    ax = axes[2]
    if summary["sensitivity"]:
        key = summary["sensitivity"][0]["parameter"]
        drawn = np.asarray(columns[key], dtype=float)
        tilt = np.asarray(columns["peak_tilt_deg"], dtype=float)
        ax.plot(drawn[valid & up], tilt[valid & up], ".", ms=3, color="tab:blue",
                label="stayed up")
        ax.plot(drawn[valid & ~up], tilt[valid & ~up], "x", ms=4, color="tab:red", label="fell")
        ax.set_xlabel(f"{key} (the parameter that matters most)")
        ax.set_ylabel("peak tilt (°)")
        ax.legend()
    low, high = summary["survival_ci95"]
    fig.suptitle(f"{study.source}: {100 * summary['survival']:.1f}% stayed up "
                 f"(95% interval {100 * low:.1f}–{100 * high:.1f}%) of {summary['valid']}")
    fig.tight_layout()
    return fig


def _map(args: argparse.Namespace, study: Study, out: Path) -> int:
    from upright.robust import maps

    out.mkdir(parents=True, exist_ok=True)
    files: list[str] = []
    from upright.robust.sweep import rich_progress

    cells = (study.settings.samples + 1 if args.map == "push" else args.points ** 2)
    bar, advance = rich_progress(cells, enabled=False if args.json else None,
                                 label="robots" if args.map == "push" else "cells")
    if args.map == "push":
        with bar:  # each robot a bisection: a minute for 50 on two cores, so a bar
            pushes = maps.largest_pushes(
                study, [_drawn(study, i) for i in range(study.settings.samples)], advance)
            nominal = maps.largest_push(study)
            advance(1)
        values = np.asarray(pushes)
        result: dict[str, Any] = {
            "map": "push", "key": maps.push_key(study), "nominal": nominal,
            "samples": values.tolist(),
            "p5": float(np.percentile(values, 5)), "p50": float(np.percentile(values, 50)),
            "min": float(np.min(values))}
        figure = _push_figure(values, nominal, result["key"])
    else:
        if args.map == "roa":
            with bar:
                grid = maps.region_of_attraction(study, points=args.points, progress=advance)
        else:
            if args.x is None or args.y is None:
                raise ConfigError("--map grid takes --x KEY=LOW:HIGH and --y KEY=LOW:HIGH")
            (xk, xr), (yk, yr) = _axis("--x", args.x), _axis("--y", args.y)
            with bar:
                grid = maps.parameter_map(study, xk, xr, yk, yr, points=args.points,
                                          progress=advance)
        result = {"map": args.map, **grid.as_dict()}
        figure = grid_figure(grid, args.map)
    path = out / f"{args.map}.png"
    with staged_file(path) as staged:
        save_figure(figure, staged, dpi=110)
    files.append(str(path))
    data = out / f"{args.map}.json"
    with staged_file(data) as staged:
        staged.write_text(strict_json(result, indent=1) + "\n")
    files.append(str(data))
    if args.json:
        print(strict_json({**result, "files": files}))
        return EXIT_OK
    console = Console()
    if args.map == "push":
        console.print(f"the largest {result['key']} survived: nominal {nominal:.3g} N·s; over "
                      f"{values.size} robots of \\[robust]: min {result['min']:.3g}, 5% "
                      f"{result['p5']:.3g}, median {result['p50']:.3g} N·s")
    else:
        console.print(f"{args.map}: {100 * result['fraction_survived']:.1f}% of "
                      f"{np.size(grid.survived)} cells stayed up")
    for f in files:
        console.print(f"  wrote {f}")
    return EXIT_OK


def _drawn(study: Study, index: int) -> dict[str, float]:
    """Sample ``index``'s drawn values (the push's own impulse is what is bisected)."""
    _, values, _ = study.document(index)
    return values


def _axis(option: str, text: str) -> tuple[str, tuple[float, float]]:
    key, _, span = text.partition("=")
    low, _, high = span.partition(":")
    try:
        lo, hi = float(low), float(high)
    except ValueError:
        raise ConfigError(f"{option} {text!r}: expected KEY=LOW:HIGH, such as "
                          "disturbance[0].impulse=0:1") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi and key):
        raise ConfigError(f"{option} {text!r}: expected KEY=LOW:HIGH with finite LOW < HIGH")
    return key, (lo, hi)


def _push_figure(values: Any, nominal: float, key: str) -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.hist(values, bins=min(40, max(5, values.size // 5)), color="tab:blue")
    ax.axvline(nominal, color="k", ls="--", label=f"nominal robot: {nominal:.3g} N·s")
    ax.set_xlabel(f"largest {key} survived (N·s)")
    ax.set_ylabel("robots")
    ax.legend()
    fig.tight_layout()
    return fig


def grid_figure(grid: Any, kind: str) -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5.5))
    mesh = ax.pcolormesh(grid.x, grid.y, grid.peak_tilt_deg, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="peak tilt (°)")
    fell = grid.survived < 0.5
    X, Y = np.meshgrid(grid.x, grid.y)
    ax.plot(X[fell], Y[fell], "x", color="tab:red", ms=6, label="fell")
    labels = {"theta0_deg": "θ₀ (°)", "theta_dot0_deg_s": "θ̇₀ (°/s)"}
    ax.set_xlabel(labels.get(grid.x_key, grid.x_key))
    ax.set_ylabel(labels.get(grid.y_key, grid.y_key))
    ax.set_title("region of attraction" if kind == "roa" else "survival map")
    if fell.any():  # above the map, not over its cells
        ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), frameon=False, borderaxespad=0.2)
    fig.tight_layout()
    return fig


def _replay(args: argparse.Namespace, study: Study, out: Path) -> int:
    if args.replay < 0:
        raise ConfigError(f"--replay {args.replay}: expected a sample index >= 0")
    from upright.robust.monte_carlo import run_document

    data, values, run_seed = study.document(args.replay)
    if args.verbose:  # the run itself, not caught: a bug shows its traceback
        row: dict[str, Any] = {"index": args.replay, **values, "run_seed": run_seed}
        row, result = run_document(study, data, run_seed, row, record=True, catch=False)
    else:
        row, result = run_sample(study, args.replay, record=True)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    if result is not None:
        files.append(str(result.save(out / f"sample-{args.replay}.npz")))
    if args.json:
        print(strict_json({"sample": row, "files": files}))
        return EXIT_OK
    console = Console()
    for key, value in row.items():
        console.print(f"  {key} = {value}")
    for f in files:
        console.print(f"  wrote {f}")
    return EXIT_OK

