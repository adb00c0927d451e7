"""``upright pil``: the exported sketch on a simulated ATmega328P, in closed loop."""

from __future__ import annotations

import argparse
import math

from upright.app.commands.common import _config, _Log
from upright.errors import ConfigError


def _pil(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.pil import pil

    config = _config(args, log)
    if args.duration is not None and not (math.isfinite(args.duration)
                                          and 0 < args.duration <= 600):
        raise ConfigError(f"--duration {args.duration}: expected simulated seconds in "
                          "(0, 600]")
    return pil(args, config, log)
