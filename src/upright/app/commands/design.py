"""``upright design``: the LQR of a config, its margins, and ``--compare`` of two designs."""

from __future__ import annotations

import argparse
import sys

from rich.console import Console

from upright._json import dumps as strict_json
from upright.app.commands.common import _config, _Log
from upright.app.parser import EXIT_OK
from upright.app.report import design_report
from upright.config.build import DesignConfig, load_config
from upright.errors import ConfigError


def _design(args: argparse.Namespace, log: _Log) -> int:
    config = _config(args, log)
    assert config.scenario is not None
    if args.compare is not None:
        return _compare_designs(args, config, log)
    if args.require:
        from upright.app.require import require_command

        return require_command(args, config, log)
    if args.out is not None:
        raise ConfigError("--out: writes the weights --require finds; give --require")
    from upright.robust.loops import loop_margins

    report = design_report(config.robot, config.Q, config.R, drive=config.drive,
                           rate=config.scenario.rate, margins=loop_margins(config))
    log.detail("designed")
    if args.json:
        for warning in report.margin_warnings():
            print(f"upright: warning: {warning}", file=sys.stderr)
    sampling = report.rate_section()
    if sampling is not None and sampling["warning"] and args.json:
        print(f"upright: warning: {sampling['warning']}", file=sys.stderr)
    if args.json:
        print(strict_json(report.to_json()))
    else:
        report.print()
    return EXIT_OK


def _compare_designs(args: argparse.Namespace, config: DesignConfig, log: _Log) -> int:
    """``design NEW --compare OLD``: both designs on the robot NEW describes."""
    from rich.table import Table

    from upright.app.compare import compare_designs

    old = load_config(args.compare)
    result = compare_designs(config, old)
    log.detail("compared")
    if args.json:
        print(strict_json(result))
        return EXIT_OK
    console = Console()
    changed = Table(title=f"What changed: {args.compare} → {args.config}", title_justify="left")
    for column in ("parameter", "was", "is"):
        changed.add_column(column, justify="left" if column == "parameter" else "right")
    for name, (was, now) in result["parameters"].items():
        changed.add_row(name, f"{was:.5g}", f"{now:.5g}")
    console.print(changed)
    table = Table(title=f"Both designs on the robot {args.config} describes (the sampled loop "
                        "and the scenario's run)", title_justify="left",
                  caption="largest |z|: the sampled closed loop's slowest pole (below 1: stable). "
                          "Gain margins: the loop broken at the duty, the state fed back at the "
                          "loop's rate — design's \"LQR at N Hz\" row; its EKF row adds the "
                          "estimator", caption_justify="left")
    for column in ("design", "gains K", "largest |z| (< 1 stable)",
                   "gain margin at the duty (down, up)", "run"):
        table.add_column(column)
    for name in ("old", "new"):
        row = result[name]
        down, up = row["gain_margin_down"], row["gain_margin_up"]
        margin = ("unstable" if not row["stable"] else
                  f"{'—' if down is None else f'{down:.3g}'}, {'∞' if up is None else f'{up:.3g}'}")
        run = row["run"]
        table.add_row(f"{name} ({args.compare if name == 'old' else args.config})",
                      " ".join(f"{k:.3g}" for k in row["gains"]), f"{row['largest_abs_z']:.5f}",
                      margin, ("fell: " + run["reason"]) if run["fell"] else
                      f"{'stayed up' if run['verdict'] == 'up' else run['verdict']}, peak tilt "
                      f"{run['peak_tilt_deg']:.2f}°")
    console.print(table)
    return EXIT_OK
