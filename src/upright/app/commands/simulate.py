"""``upright simulate``: the config's scenario, simulated; its metrics and files."""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np
from rich.console import Console

from upright._json import dumps as strict_json
from upright._outputs import (
    staged,
)
from upright.app.commands.common import _config, _json, _Log
from upright.app.parser import EXIT_FAILED, EXIT_OK
from upright.app.report import metrics_table
from upright.sim.metrics import metrics
from upright.sim.results import SimResult


def _tell(run: SimResult, log: _Log) -> None:
    """-v: how the run ended, its safety events and its estimator's counters."""
    log.detail(f"{run.label}: {run.reason}")
    why = run.meta.get("engine_reason")
    log.detail(f"{run.label}: the {run.meta.get('engine')} engine ran"
               + (f" ({why})" if why else ""))
    for event in run.meta.get("safety_events", []):
        log.detail(f"{run.label}: safety at t = {event['time']:.3f} s: {event['reason']}")
    counts = {k: int(np.sum(v)) for k, v in run.diagnostics.items() if k.startswith("count_")}
    if counts:
        log.detail(f"{run.label}: estimator " + ", ".join(f"{k[6:]} {v}"
                                                          for k, v in counts.items()))


def _first_run_engine(config: Any, name: str, engine: str) -> tuple[str, str | None]:
    """``auto`` where this machine's disk has no compiled full-stack loop for the robot yet:
    the Python engine, which gives the same bits. Compiling that loop is most of a first
    run's wait (measured: a cold ``upright simulate`` of ``upright init``'s config 21.7 s on
    the compiled engine, 13.8 s on the Python one; warm, 2.2-3.9 s either way); the commands
    that run many robots (robust, compare, demo) compile it and keep it on disk."""
    if engine != "auto" or config.turning or config.sensors() is None:
        return engine, None
    from upright.sim._stack import stack_cached

    if stack_cached(config.robot, config.controller(name), config.actuator):
        return engine, None
    return "python", ("the compiled full-stack loop is not on this machine's disk yet, and "
                      "one run on the Python engine, the same bits, is sooner than compiling "
                      "it; upright robust, compare and demo compile it once")


def _simulate(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.viz import plot

    config = _config(args, log)
    engine, why = _first_run_engine(config, args.controller, args.engine)
    # the folder made first: one that cannot be is refused before the run, not after it
    with staged(args.out) as stage:
        run = config.run(args.controller, engine=engine)  # type: ignore[arg-type]  # the parser's
        if why is not None:
            run.meta["engine_reason"] = why
        _tell(run, log)
        values = metrics(run, config.Q, config.R).as_dict()
        folder = stage.path
        written = [run.to_csv(folder / "run.csv"), run.save(folder / "run.npz"),
                   plot(run, folder / "plot.png"), _json(folder / "metrics.json", values)]
    files = [stage.final(f) for f in written]
    log.detail("wrote the files")
    if args.json:
        print(strict_json({"controller": args.controller, "metrics": values,
                          "status": run.status, "reason": run.reason,
                          "engine": run.meta["engine"],
                          "files": [str(f) for f in files]}))
    else:
        console = Console()
        console.print(metrics_table({args.controller: values},
                                    f"upright simulate — {args.controller}",
                                    command=run.meta["input"]))
        console.print(f"  {args.controller}: {run.reason}")
        from upright.sim.metrics import clipping_sentence

        clipped = clipping_sentence(run)
        if clipped is not None:
            console.print(f"  {args.controller}: {clipped}")
        for f in files:
            console.print(f"  wrote {f}")
    if args.require_balance and run.status != "completed":
        print(f"upright: the run failed: {run.reason}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK
