"""``upright animate``: a saved run as a GIF or an MP4."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console

from upright._json import dumps as strict_json
from upright._outputs import (
    staged_file,
)
from upright.app.commands.common import _Log, load_run
from upright.app.parser import EXIT_OK
from upright.errors import ConfigError

MAX_FPS, MAX_FRAMES = 100.0, 20_000
"""An animation's frame rate (a GIF's frame times are hundredths of a second) and length."""


def _animate(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.animation import FORMATS, animate, frame_times

    if not 0 < args.fps <= MAX_FPS:
        raise ConfigError(f"--fps {args.fps}: expected a number of frames per second > 0 and "
                          f"<= {MAX_FPS:g}")
    runs = []
    for name in args.run:
        run = load_run(name)
        if run.is_batch:
            raise ConfigError(f"{name}: a batch of runs; animate takes single runs")
        runs.append(run)
    out = Path(args.out) if args.out else Path(args.run[0]).with_suffix(".gif")
    if out.suffix.lower() not in FORMATS:
        raise ConfigError(f"--out {out}: expected a file ending in .gif or .mp4")
    frames = len(frame_times(runs, args.fps))
    if frames > MAX_FRAMES:
        raise ConfigError(f"--fps {args.fps:g}: {frames} frames; expected at most {MAX_FRAMES} "
                          "(a lower --fps)")
    log.detail(f"{len(runs)} run(s), {frames} frames")
    with staged_file(out) as temporary:
        animate(runs, temporary, fps=args.fps)
    path = out
    if args.json:
        print(strict_json({"file": str(path), "frames": frames, "fps": args.fps}))
    else:
        Console().print(f"  wrote {path} ({frames} frames)")
    return EXIT_OK
