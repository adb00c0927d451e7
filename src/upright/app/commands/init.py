"""``upright init``: a config to start from (the seed's, or a hobby robot's)."""

from __future__ import annotations

import argparse
from pathlib import Path

from upright._json import dumps as strict_json
from upright.app.commands.common import _Log
from upright.app.parser import EXIT_OK
from upright.errors import ConfigError


def _init(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.template import config_template

    path = Path(args.file)
    if path.exists() and not args.force:
        raise ConfigError(f"{path}: exists already (use --force to overwrite)")
    text = config_template(args.robot)
    try:
        path.write_text(text)
    except OSError as error:
        raise ConfigError(f"{path}: cannot write: {error.strerror or error}") from None
    log.detail(f"{len(text.splitlines())} lines for the {args.robot} robot")
    if args.json:
        print(strict_json({"file": str(path), "robot": args.robot}))
    else:
        print(f"wrote {path}")
    return EXIT_OK
