"""``upright demo``: the seed come alive."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from rich.console import Console

from upright._json import dumps as strict_json
from upright._outputs import (
    staged,
)
from upright.app.commands.common import _config, _Log
from upright.app.parser import EXIT_OK
from upright.app.report import metrics_table


def _demo(args: argparse.Namespace, log: _Log) -> int:
    from rich.progress import Progress, SpinnerColumn, TextColumn

    from upright.app.demo import run_demo

    config = _config(args, log) if args.config else None
    console = Console(stderr=args.json)

    def step(message: str) -> None:
        bar.update(task, description=message)
        log.detail(message)

    with staged(args.out) as stage, Progress(  # the folder checked before the spinner starts
            SpinnerColumn(), TextColumn("{task.description}"), console=console,
            transient=True) as bar:
        task = bar.add_task("starting", total=None)
        result = run_demo(stage.path, args.robot, progress=step, config=config)
    result = replace(result, files=[stage.final(f) for f in result.files])
    if args.json:
        print(strict_json({"metrics": result.summary, "files": [str(f) for f in result.files]}))
        return EXIT_OK
    name = Path(args.config).stem if args.config else args.robot
    console.print(metrics_table(result.summary, f"upright demo — the {name} robot",
                                command=result.command))
    for f in result.files:
        console.print(f"  wrote {f}")
    return EXIT_OK
