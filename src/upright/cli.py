"""The ``upright`` command: a thin layer over library calls.

Exit codes: 0 success, 1 the run failed (``--require-balance``), 2 bad input (one line on
stderr, no traceback; ``check`` lists every problem, one per line). Quiet by default: the
result and the files written; ``-v`` adds what was loaded, each step's time, the safety
events and the estimator's counters.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from rich.console import Console

from upright import __version__
from upright.config import CONTROLLERS, ESTIMATORS, DesignConfig, load_config
from upright.errors import ConfigError, UprightError
from upright.metrics import metrics
from upright.report import design_report, metrics_table
from upright.results import SimResult, output_folder

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit 2), like every other bad input."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _Log:
    """What ``-v`` adds: details on stderr, so that stdout stays the result (and --json parses)."""

    def __init__(self, verbose: int) -> None:
        self.verbose = verbose
        self.start = time.perf_counter()

    def detail(self, message: str) -> None:
        if self.verbose:
            print(f"  [{time.perf_counter() - self.start:6.2f} s] {message}", file=sys.stderr)


def _common() -> _Parser:
    common = _Parser(add_help=False)
    common.add_argument("-v", "--verbose", action="count", default=0,
                        help="say more: what was loaded, each step's time, safety events")
    return common


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="upright", description="From a balancing robot's physical parameters to a "
        "controller that keeps it upright.",
        epilog="examples:\n  upright demo                      the whole story, into "
               "./upright-demo\n  upright init robot.toml           a config to edit\n"
               "  upright design robot.toml         eigenvalues, controllability, LQR gains\n"
               "  upright simulate robot.toml -v    one controller through the scenario\n"
               "  upright compare robot.toml --animate   every controller, side by side\n"
               "  upright run robot.toml --sim      the loop in real time, simulated robot\n"
               "  upright export robot.toml --target c   the loop as C99\n\n"
               "exit codes: 0 ok, 1 the run failed (--require-balance), 2 bad input",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"upright {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    commands.required = True
    common = _common()

    def sub(name: str, **kwargs: Any) -> argparse.ArgumentParser:
        return commands.add_parser(name, parents=[common], **kwargs)
    design = sub(
        "design", help="linearise, analyse and design the LQR; print the report",
        description="Linearise the robot about upright, read its eigenvalues and "
                    "controllability, design the LQR and print the report.",
        epilog="examples:\n  upright design\n  upright design robot.toml --json",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    design.add_argument("config", nargs="?", help="TOML file with [robot] and [lqr] tables "
                        "(default: the seed's worked example)")
    design.add_argument("--json", action="store_true", help="print one JSON object instead")

    simulate = sub(
        "simulate", help="run the scenario with one controller; write the plot, CSV, metrics",
        description="Simulate the nonlinear robot under a digital controller (zero-order hold, "
                    "RK4) through the config's scenario, and write plot.png, run.csv, run.npz "
                    "and metrics.json to --out.",
        epilog="examples:\n  upright simulate\n  upright simulate robot.toml --controller pid "
               "--out runs/pid",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    simulate.add_argument("config", nargs="?", help="TOML config (default: the seed's robot)")
    simulate.add_argument("--controller", default="lqr", choices=CONTROLLERS,
                          help="which controller (default lqr)")
    simulate.add_argument("--out", default="upright-run", help="output folder")
    simulate.add_argument("--json", action="store_true", help="print the metrics as JSON")
    simulate.add_argument("--require-balance", action="store_true",
                          help="exit 1 when the robot falls or the run diverges")
    init = sub(
        "init", help="write a complete, commented config file",
        description="Write every table and key, with its unit and default, for the seed's "
                    "robot or the hobby two-wheeler.",
        epilog="examples:\n  upright init robot.toml\n  upright init --robot hobby hobby.toml",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    init.add_argument("file", help="the TOML file to write")
    init.add_argument("--robot", default="seed", choices=("seed", "hobby"))
    init.add_argument("--force", action="store_true", help="overwrite an existing file")
    init.add_argument("--json", action="store_true", help="print what was written as JSON")
    check = sub(
        "check", help="validate a config file",
        description="Read and validate a config: exit 0 when it is good, 2 with every "
                    "problem (its key path, its value, what was expected), one per line, "
                    "when it is not.",
        epilog="examples:\n  upright check robot.toml",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    check.add_argument("file", help="the TOML file to check")
    check.add_argument("--json", action="store_true",
                       help='print {"file", "ok", "problems"} as JSON (still exit 2 if bad)')
    animate = sub(
        "animate", help="saved runs (.npz) as an animated GIF or MP4, side by side",
        description="Draw runs saved by `upright simulate`, `compare` or `demo` (.npz): the "
                    "base, the wheel, the body, the pushes, the command, a time readout and "
                    "the estimated pose as a ghost; one frame every 1/fps s of simulated time. "
                    "Several runs are drawn side by side. The --out suffix picks the format "
                    "(.gif, or .mp4 with the encoder imageio-ffmpeg ships).",
        epilog="examples:\n  upright animate upright-run/run.npz\n"
               "  upright animate run.npz --out run.mp4 --fps 30\n"
               "  upright animate cmp/lqr.npz cmp/pid.npz --out lqr-vs-pid.gif",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    animate.add_argument("run", nargs="+", help="one or more .npz runs")
    animate.add_argument("--out", default=None,
                         help="a .gif or .mp4 (default: the first run's name with .gif)")
    animate.add_argument("--fps", type=float, default=25.0, help="frames per second")
    animate.add_argument("--json", action="store_true", help="print what was written as JSON")
    demo = sub(
        "demo", help="the seed come alive: design, full-stack run, figures, animation, report",
        description="Design the LQR (and its PID and pole-placement alternatives), simulate "
                    "the full stack (IMU + encoder + EKF + controller + actuator limits) "
                    "through pushes, and write the report, figures, animation, CSV and "
                    "metrics to --out.",
        epilog="examples:\n  upright demo\n  upright demo --robot hobby --out hobby-demo\n"
               "  upright demo robot.toml --json",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    demo.add_argument("config", nargs="?",
                      help="TOML config (default: the built-in --robot's demo setup)")
    demo.add_argument("--out", default="upright-demo", help="output folder")
    demo.add_argument("--robot", default="seed", choices=("seed", "hobby"),
                      help="the seed's robot or the hobby two-wheeler (without a config)")
    demo.add_argument("--json", action="store_true",
                      help="print the summary metrics and files as JSON")
    run = sub(
        "run", help="run the loop in real time: the simulated robot (--sim) or the real one",
        description="Run sense → estimate → control → actuate at the config's rate through "
                    "upright.runtime: on the simulated robot with --sim (in real time, or "
                    "as fast as possible with --virtual), or on the robot that [hardware] "
                    "wires. Writes the crash-safe telemetry log and prints the timing table "
                    "(period, lateness percentiles, overruns, each stage's compute time).",
        epilog="examples:\n  upright run --sim --duration 10\n"
               "  upright run robot.toml --sim --virtual --log run.uplog --json\n"
               "  upright run robot.toml --duration 60        (on the robot)",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("config", nargs="?", help="TOML config (default: the seed's robot)")
    run.add_argument("--sim", action="store_true", help="the simulated robot, not hardware")
    run.add_argument("--virtual", action="store_true",
                     help="with --sim: a virtual clock, as fast as possible")
    run.add_argument("--duration", type=float, default=None,
                     help="seconds (default: the scenario's duration)")
    run.add_argument("--controller", default="lqr", choices=CONTROLLERS)
    run.add_argument("--log", default="upright-run.uplog", help="the telemetry log to write")
    run.add_argument("--json", action="store_true", help="print the timing and result as JSON")
    export = sub(
        "export", help="the designed loop as C99, an Arduino sketch, or its JSON record",
        description="Generate the estimator, the controller (with its anti-windup and "
                    "derivative filter), the PWM mapper and the safety layer of a config as "
                    "C99 (header + source, no heap, fixed-size arrays, float or double), an "
                    "Arduino sketch that wires them to an MPU-6050 and an H-bridge, or the "
                    "JSON design record they are generated from. Same input, same bytes.",
        epilog="examples:\n  upright export robot.toml --target c --out firmware\n"
               "  upright export hobby.toml --target arduino --out sketch\n"
               "  upright export --target json --out design --estimator tilt_kalman",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    export.add_argument("config", nargs="?", help="TOML config (default: the seed's robot)")
    export.add_argument("--target", required=True, metavar="{c,arduino,json}",
                        help="what to write")
    export.add_argument("--out", default="upright-export", help="output folder")
    export.add_argument("--controller", default="lqr", choices=CONTROLLERS)
    export.add_argument("--estimator", default=None, metavar="{kalman,tilt_kalman}",
                        help="the estimator to export (default: the config's)")
    export.add_argument("--precision", default=None, metavar="{double,float}",
                        help="the C type (default double; float for arduino)")
    export.add_argument("--json", action="store_true", help="print the files as JSON")
    plot_cmd = sub(
        "plot", help="plot saved runs or telemetry logs",
        description="Tilt, position and command over time of runs saved by simulate, "
                    "compare or demo (.npz) or logged by run (.uplog).",
        epilog="examples:\n  upright plot upright-run.uplog\n"
               "  upright plot cmp/lqr.npz cmp/pid.npz --out both.png",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    plot_cmd.add_argument("run", nargs="+", help=".npz runs or .uplog logs")
    plot_cmd.add_argument("--out", default=None, help="the PNG (default: next to the first)")
    plot_cmd.add_argument("--json", action="store_true", help="print what was written as JSON")
    compare = sub(
        "compare", help="run every controller on the same scenario, side by side",
        description="Run LQR, PID, cascade PID and pole placement through the same scenario; "
                    "write compare.png, one CSV and one .npz per run and metrics.json to --out "
                    "(and compare.gif, the runs side by side, with --animate).",
        epilog="examples:\n  upright compare --out cmp\n  upright compare robot.toml --json\n"
               "  upright compare --estimators ekf,complementary --animate",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    compare.add_argument("config", nargs="?", help="TOML config (default: the seed's robot)")
    compare.add_argument("--out", default="upright-compare", help="output folder")
    compare.add_argument("--estimators", default=None, metavar="LIST",
                         help="compare estimators instead (comma-separated from "
                              f"{', '.join(ESTIMATORS)}) on one controller's loop, with the "
                              "config's sensors (an MPU-6050 and encoder if it has none)")
    compare.add_argument("--controller", default="lqr", choices=CONTROLLERS,
                         help="the controller for --estimators (default lqr)")
    compare.add_argument("--animate", action="store_true",
                         help="also write compare.gif: the runs side by side")
    compare.add_argument("--json", action="store_true", help="print the metrics as JSON")
    return parser


def _config(args: argparse.Namespace, log: _Log) -> DesignConfig:
    config = load_config(args.config)
    scenario = config.scenario
    assert scenario is not None
    log.detail(f"config {args.config or '(the seed defaults)'}: {type(config.robot).__name__}, "
               f"{scenario.rate:g} Hz, {scenario.duration:g} s, "
               f"{len(scenario.disturbances)} disturbance(s), "
               f"sensors {'yes' if config.tables and config.tables.sensors else 'ideal'}")
    return config


def _design(args: argparse.Namespace, log: _Log) -> int:
    config = _config(args, log)
    report = design_report(config.robot, config.Q, config.R, drive=config.drive)
    log.detail("designed")
    if args.json:
        print(json.dumps(report.to_json(), allow_nan=False))
    else:
        report.print()
    return EXIT_OK


def _tell(run: SimResult, log: _Log) -> None:
    """-v: how the run ended, its safety events and its estimator's counters."""
    log.detail(f"{run.label}: {run.reason}")
    for event in run.meta.get("safety_events", []):
        log.detail(f"{run.label}: safety at t = {event['time']:.3f} s: {event['reason']}")
    counts = {k: int(np.sum(v)) for k, v in run.diagnostics.items() if k.startswith("count_")}
    if counts:
        log.detail(f"{run.label}: estimator " + ", ".join(f"{k[6:]} {v}"
                                                          for k, v in counts.items()))


def _simulate(args: argparse.Namespace, log: _Log) -> int:
    from upright.viz import plot

    config = _config(args, log)
    folder = output_folder(args.out)
    run = config.run(args.controller)
    _tell(run, log)
    values = metrics(run, config.Q, config.R).as_dict()
    files = [run.to_csv(folder / "run.csv"), run.save(folder / "run.npz"),
             plot(run, folder / "plot.png"), _json(folder / "metrics.json", values)]
    log.detail("wrote the files")
    if args.json:
        print(json.dumps({"controller": args.controller, "metrics": values,
                          "status": run.status, "reason": run.reason,
                          "files": [str(f) for f in files]}, allow_nan=False))
    else:
        console = Console()
        console.print(metrics_table({args.controller: values},
                                    f"upright simulate — {args.controller}",
                                    command=run.meta["input"]))
        console.print(f"  {args.controller}: {run.reason}")
        for f in files:
            console.print(f"  wrote {f}")
    if args.require_balance and run.status != "completed":
        print(f"upright: the run failed: {run.reason}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _init(args: argparse.Namespace, log: _Log) -> int:
    from upright.template import config_template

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
        print(json.dumps({"file": str(path), "robot": args.robot}))
    else:
        print(f"wrote {path}")
    return EXIT_OK


def _check(args: argparse.Namespace, log: _Log) -> int:
    try:
        config = load_config(args.file)
    except ConfigError as error:
        if args.json:
            print(json.dumps({"file": args.file, "ok": False, "problems": error.problems}))
        else:
            for problem in error.problems:
                print(f"upright: error: {problem}", file=sys.stderr)
        return EXIT_USAGE
    log.detail(f"{type(config.robot).__name__}; every controller, the sensors and the "
               "estimator built")
    if args.json:
        print(json.dumps({"file": args.file, "ok": True, "problems": []}))
    else:
        print(f"{args.file}: ok")
    return EXIT_OK


def _animate(args: argparse.Namespace, log: _Log) -> int:
    from upright.animation import animate, frame_times

    if not args.fps > 0:
        raise ConfigError(f"--fps {args.fps}: expected a number > 0")
    runs = []
    for name in args.run:
        run = load_run(name)
        if run.is_batch:
            raise ConfigError(f"{name}: a batch of runs; animate takes single runs")
        runs.append(run)
    out = Path(args.out) if args.out else Path(args.run[0]).with_suffix(".gif")
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise ConfigError(f"--out {out}: expected a file ending in .gif or .mp4")
    log.detail(f"{len(runs)} run(s), {len(frame_times(runs, args.fps))} frames")
    path = animate(runs, out, fps=args.fps)
    frames = len(frame_times(runs, args.fps))
    if args.json:
        print(json.dumps({"file": str(path), "frames": frames, "fps": args.fps}))
    else:
        Console().print(f"  wrote {path} ({frames} frames)")
    return EXIT_OK


def load_run(path: str) -> SimResult:
    """A run saved by ``simulate`` (.npz) or a telemetry log of ``run`` (any name)."""
    from upright.runtime.telemetry import MAGIC, read_log

    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError:
        head = b""
    return read_log(path).to_result() if head == MAGIC else SimResult.load(path)


def _plot(args: argparse.Namespace, log: _Log) -> int:
    from upright.viz import plot

    runs = [load_run(name) for name in args.run]
    if any(run.is_batch for run in runs):
        raise ConfigError("plot takes single runs, not a batch")
    out = Path(args.out) if args.out else Path(args.run[0]).with_suffix(".png")
    path = plot(runs, out)
    if args.json:
        print(json.dumps({"file": str(path)}))
    else:
        print(f"  wrote {path}")
    return EXIT_OK


def _export(args: argparse.Namespace, log: _Log) -> int:
    from upright.export import export

    config = _config(args, log)
    assert config.tables is not None
    if args.estimator is None and config.tables.estimator.kind == "ekf":
        print("upright: note: the EKF is not exported; the Kalman filter on its linearisation "
              "about upright is (--estimator kalman|tilt_kalman to choose)", file=sys.stderr)
    files = export(config, args.target, args.out, controller=args.controller,
                   estimator=args.estimator, precision=args.precision)
    if args.json:
        print(json.dumps({"target": args.target, "files": [str(f) for f in files]}))
    else:
        for f in files:
            print(f"  wrote {f}")
    return EXIT_OK


def _run(args: argparse.Namespace, log: _Log) -> int:
    from upright.report import timing_table
    from upright.runtime.setup import hardware_runtime, simulated_runtime

    config = _config(args, log)
    assert config.scenario is not None
    duration = config.scenario.duration if args.duration is None else args.duration
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"--duration {duration}: expected a number of seconds > 0")
    if args.virtual and not args.sim:
        raise ConfigError("--virtual: a virtual clock runs the simulated robot; add --sim")
    if args.sim:
        runtime = simulated_runtime(config, args.controller, virtual=args.virtual, log=args.log)
    else:
        runtime = hardware_runtime(config, args.controller, log=args.log)
    log.detail(f"{'simulated' if args.sim else 'hardware'} backend, {runtime.rate:g} Hz, "
               f"{'virtual' if args.virtual else 'real'} clock, log {args.log}")
    result = runtime.run(duration)
    for event in result.events:
        log.detail(f"t = {event['time']:.3f} s: {event['kind']}: {event['reason']}")
    timing = result.timing()
    if args.json:
        print(json.dumps({"timing": timing, "reason": result.reason, "stopped": result.stopped,
                          "events": result.events, "log": args.log},
                         allow_nan=True).replace("NaN", "null"))
    else:
        console = Console()
        console.print(timing_table(timing, virtual=args.virtual))
        console.print(f"  {result.reason}")
        console.print(f"  wrote {args.log}")
    return EXIT_FAILED if result.stopped else EXIT_OK


def _compare(args: argparse.Namespace, log: _Log) -> int:
    from upright.viz import plot

    config = _config(args, log)
    folder = output_folder(args.out)
    if args.estimators is not None:
        kinds = [kind.strip() for kind in args.estimators.split(",") if kind.strip()]
        for kind in kinds:
            if kind not in ESTIMATORS:
                raise ConfigError(f"--estimators {kind!r}: expected names from "
                                  f"{', '.join(ESTIMATORS)}")
        runs = {kind: config.run(args.controller, estimator=kind,
                                 label=f"{args.controller} + {kind}") for kind in kinds}
    else:
        runs = {name: config.run(name) for name in CONTROLLERS}
    for run in runs.values():
        _tell(run, log)
    rows = {name: metrics(run, config.Q, config.R).as_dict() for name, run in runs.items()}
    files = [run.to_csv(folder / f"{name}.csv") for name, run in runs.items()]
    files += [run.save(folder / f"{name}.npz") for name, run in runs.items()]
    files += [plot(list(runs.values()), folder / "compare.png"),
              _json(folder / "metrics.json", rows)]
    if args.animate:
        from upright.animation import animate

        files.append(animate(list(runs.values()), folder / "compare.gif"))
    log.detail("wrote the files")
    if args.json:
        print(json.dumps({"metrics": rows, "files": [str(f) for f in files]}, allow_nan=False))
    else:
        console = Console()
        console.print(metrics_table(rows, "upright compare — the same scenario, side by side",
                                    command=next(iter(runs.values())).meta["input"]))
        for f in files:
            console.print(f"  wrote {f}")
    return EXIT_OK


def _demo(args: argparse.Namespace, log: _Log) -> int:
    from rich.progress import Progress, SpinnerColumn, TextColumn

    from upright.demo import run_demo

    config = _config(args, log) if args.config else None
    folder = output_folder(args.out)
    console = Console(stderr=args.json)

    def step(message: str) -> None:
        bar.update(task, description=message)
        log.detail(message)

    with Progress(SpinnerColumn(), TextColumn("{task.description}"), console=console,
                  transient=True) as bar:
        task = bar.add_task("starting", total=None)
        result = run_demo(folder, args.robot, progress=step, config=config)
    if args.json:
        print(json.dumps({"metrics": result.summary, "files": [str(f) for f in result.files]},
                         allow_nan=False))
        return EXIT_OK
    name = Path(args.config).stem if args.config else args.robot
    console.print(metrics_table(result.summary, f"upright demo — the {name} robot",
                                command=result.command))
    for f in result.files:
        console.print(f"  wrote {f}")
    return EXIT_OK


def _json(path: Path, data: object) -> Path:
    try:
        path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
    except OSError as error:
        raise ConfigError(f"{path}: cannot write: {error.strerror or error}") from None
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    commands = {"design": _design, "simulate": _simulate, "compare": _compare, "demo": _demo,
                "animate": _animate, "init": _init, "check": _check, "run": _run,
                "plot": _plot, "export": _export}
    try:
        return commands[args.command](args, _Log(args.verbose))
    except UprightError as error:
        print(f"upright: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # the reader (e.g. `head`) closed the pipe: not our failure
        sys.stderr.close()
        return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
