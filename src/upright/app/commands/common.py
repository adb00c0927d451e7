"""What every sub-command shares: its log (-v), the config it reads, the JSON it writes."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from upright._json import dumps as strict_json
from upright.config.build import DesignConfig, load_config
from upright.errors import ConfigError
from upright.sim.results import SimResult


class _Log:
    """What ``-v`` adds: details on stderr, so that stdout stays the result (and --json parses)."""

    def __init__(self, verbose: int) -> None:
        self.verbose = verbose
        self.start = time.perf_counter()

    def detail(self, message: str) -> None:
        if self.verbose:
            print(f"  [{time.perf_counter() - self.start:6.2f} s] {message}", file=sys.stderr)


def _config(args: argparse.Namespace, log: _Log) -> DesignConfig:
    config = load_config(args.config)
    for warning in config.warnings():
        print(f"upright: warning: {warning}", file=sys.stderr)
    scenario = config.scenario
    assert scenario is not None
    log.detail(f"config {args.config or '(the seed defaults)'}: {type(config.robot).__name__}, "
               f"{scenario.rate:g} Hz, {scenario.duration:g} s, "
               f"{len(scenario.disturbances)} disturbance(s), "
               f"sensors {'yes' if config.tables and config.tables.sensors else 'ideal'}")
    return config


def load_run(path: str) -> SimResult:
    """A run saved by ``simulate`` (.npz) or a telemetry log of ``run`` (any name)."""
    from upright.runtime.telemetry import MAGIC, read_log

    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError:
        head = b""
    return read_log(path).to_result() if head == MAGIC else SimResult.load(path)


def _json(path: Path, data: object) -> Path:
    try:
        path.write_text(strict_json(data, indent=2) + "\n")
    except OSError as error:
        raise ConfigError(f"{path}: cannot write: {error.strerror or error}") from None
    return path
