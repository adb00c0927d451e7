"""``upright check``: every problem of a config, one a line, and its warnings."""

from __future__ import annotations

import argparse
import sys

from upright._json import dumps as strict_json
from upright.app.commands.common import _Log
from upright.app.parser import EXIT_OK, EXIT_USAGE
from upright.config.build import load_config
from upright.errors import ConfigError


def _check(args: argparse.Namespace, log: _Log) -> int:
    try:
        config = load_config(args.file)
        studied = config.tables is not None and config.tables.robust is not None
        if studied and not config.turning:
            from upright.robust.monte_carlo import Study  # its keys, its distributions

            Study.from_file(args.file)
    except ConfigError as error:
        if args.json:
            print(strict_json({"file": args.file, "ok": False, "problems": error.problems}))
        else:
            for problem in error.problems:
                print(f"upright: error: {problem}", file=sys.stderr)
        return EXIT_USAGE
    log.detail(f"{type(config.robot).__name__}; every controller, the sensors and the "
               "estimator built")
    warnings = config.warnings()
    if studied and config.turning:  # the table is robust's alone: the rest runs without it
        warnings.append("robust: the Monte Carlo covers the two-wheeler and the pendulum, not "
                        "the robot that turns: `upright robust` refuses this config; every "
                        "other command leaves its [robust] table alone")
    if config.drive is not None and config.drive.monitor is not None:
        from upright.robust.belief import belief_warnings  # a margin computation: motors only

        warnings += belief_warnings(config)
    for warning in warnings if not args.json else []:
        print(f"upright: warning: {warning}", file=sys.stderr)
    if args.json:
        print(strict_json({"file": args.file, "ok": True, "problems": [],
                           "warnings": warnings}))
    else:
        print(f"{args.file}: ok")
    return EXIT_OK
