"""``upright studio``: the design, compare and live views in the browser."""

from __future__ import annotations

import argparse

from upright.app.commands.common import _Log


def _studio(args: argparse.Namespace, log: _Log) -> int:
    from upright.studio.serve import serve  # the studio extra's layer, above the app's

    return serve(args.config, robot=args.robot, host=args.host, port=args.port,
                 token=args.token)
