"""``upright compare``: the controllers on one scenario, side by side."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.console import Console

from upright._json import dumps as strict_json
from upright._outputs import (
    staged,
)
from upright.app.commands.common import _config, _json, _Log
from upright.app.commands.simulate import _tell
from upright.app.parser import EXIT_OK
from upright.app.report import metrics_table
from upright.config.build import ESTIMATORS, DesignConfig
from upright.errors import ConfigError
from upright.sim.metrics import metrics
from upright.sim.results import SimResult


def _compare(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.progress import steps

    config = _config(args, log)
    with steps("starting", quiet=args.json, detail=log.detail) as step:
        runs, rows, files = _compared(args, config, log, step)
    if args.json:
        print(strict_json({"metrics": rows, "files": [str(f) for f in files]}))
    else:
        console = Console()
        console.print(metrics_table(rows, "upright compare — the same scenario, side by side",
                                    command=next(iter(runs.values())).meta["input"]))
        from upright.app.demo_report import run_sentences

        for (name, run), sentence in zip(runs.items(), run_sentences(runs, rows),
                                         strict=True):
            hint = (" TiltKalman trusts the accelerometer's angle, which a balancing robot's "
                    "own acceleration hides (the tutorial, section 5)."
                    if name == "tilt_kalman" and run.status != "completed" else "")
            console.print(f"  {sentence}{hint}")
        for f in files:
            console.print(f"  wrote {f}")
    return EXIT_OK


def _compared(args: argparse.Namespace, config: DesignConfig, log: _Log,
              step: Callable[[str], None]) -> tuple[dict[str, SimResult],
                                                    dict[str, dict[str, Any]], list[Path]]:
    """compare's runs, their metrics and the files written."""
    from upright.app.viz import plot

    runs: dict[str, SimResult] = {}
    if args.estimators is not None:
        kinds = [kind.strip() for kind in args.estimators.split(",") if kind.strip()]
        for kind in kinds:
            if kind not in ESTIMATORS:
                raise ConfigError(f"--estimators {kind!r}: expected names from "
                                  f"{', '.join(ESTIMATORS)}")
        for kind in kinds:
            step(f"running {args.controller} + {kind}")
            runs[kind] = config.run(args.controller, estimator=kind, engine=args.engine,
                                    label=f"{args.controller} + {kind}")
    else:
        for name in config.controllers:
            step(f"running {name}")
            runs[name] = config.run(name, engine=args.engine)
    for run in runs.values():
        _tell(run, log)
    rows = {name: metrics(run, config.Q, config.R).as_dict() for name, run in runs.items()}
    with staged(args.out) as stage:
        folder = stage.path
        step("writing the runs")
        written = [run.to_csv(folder / f"{name}.csv") for name, run in runs.items()]
        written += [run.save(folder / f"{name}.npz") for name, run in runs.items()]
        step("drawing compare.png")
        written += [plot(list(runs.values()), folder / "compare.png"),
                    _json(folder / "metrics.json", rows)]
        if args.animate:
            from upright.app.animation import animate

            written.append(animate(list(runs.values()), folder / "compare.gif",
                                   progress=lambda said: step(f"compare.gif: {said}")))
    files = [stage.final(f) for f in written]
    log.detail("wrote the files")
    return runs, rows, files
