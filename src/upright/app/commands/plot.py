"""``upright plot``: a saved run's figure."""

from __future__ import annotations

import argparse
from pathlib import Path

from upright._json import dumps as strict_json
from upright._outputs import (
    figure_file,
    staged_file,
)
from upright.app.commands.common import _Log, load_run
from upright.app.parser import EXIT_OK
from upright.errors import ConfigError


def _plot(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.viz import plot

    runs = [load_run(name) for name in args.run]
    if any(run.is_batch for run in runs):
        raise ConfigError("plot takes single runs, not a batch")
    out = figure_file("--out", args.out if args.out else Path(args.run[0]).with_suffix(".png"))
    with staged_file(out) as temporary:
        plot(runs, temporary)
    path = out
    if args.json:
        print(strict_json({"file": str(path)}))
    else:
        print(f"  wrote {path}")
    return EXIT_OK
