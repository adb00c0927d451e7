"""``upright export``: the design as C, or as an Arduino sketch."""

from __future__ import annotations

import argparse
import sys

from upright._json import dumps as strict_json
from upright.app.commands.common import _config, _Log
from upright.app.parser import EXIT_OK
from upright.errors import ConfigError


def _export(args: argparse.Namespace, log: _Log) -> int:
    from upright.export import export

    config = _config(args, log)
    assert config.tables is not None
    if args.estimator is None and config.tables.estimator.kind == "ekf":
        what = ("the steady-state Kalman filter on its linearisation about upright is (the full "
                "filter does not fit an Uno's period or memory: docs/robot.md)"
                if args.target == "arduino" else "the Kalman filter on its linearisation about "
                "upright is")
        print(f"upright: note: the EKF is not exported; {what} (--estimator "
              "kalman|steady_kalman|tilt_kalman to choose)", file=sys.stderr)
    if args.board is not None and args.target != "arduino":
        raise ConfigError(f"--board {args.board}: the Arduino's pins; add --target arduino")
    notes: list[str] = []
    if args.target == "arduino":
        from upright.export import exported_estimator, sketch_notes, sketch_wiring

        kind = (exported_estimator(config, "arduino", args.estimator)
                or config.tables.estimator.kind)
        notes = sketch_notes(config, args.board, "kalman" if kind == "ekf" else kind)
        pins = sketch_wiring(config, args.board)
        log.detail(f"{pins.board.title}: encoders {list(pins.left_encoder)} and "
                   f"{list(pins.right_encoder)}, motors {list(pins.left_motor)} and "
                   f"{list(pins.right_motor)}")
    files = export(config, args.target, args.out, controller=args.controller,
                   estimator=args.estimator, precision=args.precision,
                   telemetry_rate=args.telemetry_rate, baud=args.baud, board=args.board,
                   retune=args.retune)
    for note in notes:
        print(f"upright: note: {note}", file=sys.stderr)
    if args.json:
        print(strict_json({"target": args.target, "files": [str(f) for f in files],
                           **({"notes": notes} if args.target == "arduino" else {})}))
    else:
        for f in files:
            print(f"  wrote {f}")
    return EXIT_OK
