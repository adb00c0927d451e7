"""The ``upright`` command: a thin layer over library calls.

Exit codes: 0 success, 1 the run failed (``--require-balance``), 2 bad input (one line on
stderr, no traceback; ``check`` lists every problem, one per line). Quiet by default: the
result and the files written; ``-v`` adds what was loaded, each step's time, the safety
events and the estimator's counters.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from upright._json import dumps as strict_json
from upright._outputs import (
    catching_interrupts,
    figure_file,
    interrupted,
    received_signal,
    staged,
    staged_file,
    stopped_line,
)
from upright.app.parser import EXIT_FAILED, EXIT_INTERNAL, EXIT_OK, EXIT_USAGE, build_parser
from upright.app.report import design_report, metrics_table
from upright.config.build import ESTIMATORS, DesignConfig, load_config
from upright.errors import ConfigError, ParameterError, UprightError
from upright.sim.metrics import metrics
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


def _tell(run: SimResult, log: _Log) -> None:
    """-v: how the run ended, its safety events and its estimator's counters."""
    log.detail(f"{run.label}: {run.reason}")
    why = run.meta.get("engine_reason")
    log.detail(f"{run.label}: the {run.meta.get('engine')} engine ran"
               + (f" ({why})" if why else ""))
    for event in run.meta.get("safety_events", []):
        log.detail(f"{run.label}: safety at t = {event['time']:.3f} s: {event['reason']}")
    counts = {k: int(np.sum(v)) for k, v in run.diagnostics.items() if k.startswith("count_")}
    if counts:
        log.detail(f"{run.label}: estimator " + ", ".join(f"{k[6:]} {v}"
                                                          for k, v in counts.items()))


def _simulate(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.viz import plot

    config = _config(args, log)
    run = config.run(args.controller, engine=args.engine)
    _tell(run, log)
    values = metrics(run, config.Q, config.R).as_dict()
    with staged(args.out) as stage:
        folder = stage.path
        written = [run.to_csv(folder / "run.csv"), run.save(folder / "run.npz"),
                   plot(run, folder / "plot.png"), _json(folder / "metrics.json", values)]
    files = [stage.final(f) for f in written]
    log.detail("wrote the files")
    if args.json:
        print(strict_json({"controller": args.controller, "metrics": values,
                          "status": run.status, "reason": run.reason,
                          "engine": run.meta["engine"],
                          "files": [str(f) for f in files]}))
    else:
        console = Console()
        console.print(metrics_table({args.controller: values},
                                    f"upright simulate — {args.controller}",
                                    command=run.meta["input"]))
        console.print(f"  {args.controller}: {run.reason}")
        from upright.sim.metrics import clipping_sentence

        clipped = clipping_sentence(run)
        if clipped is not None:
            console.print(f"  {args.controller}: {clipped}")
        for f in files:
            console.print(f"  wrote {f}")
    if args.require_balance and run.status != "completed":
        print(f"upright: the run failed: {run.reason}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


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
        from upright.robust.loops import belief_warnings  # a margin computation: motors only

        warnings += belief_warnings(config)
    for warning in warnings if not args.json else []:
        print(f"upright: warning: {warning}", file=sys.stderr)
    if args.json:
        print(strict_json({"file": args.file, "ok": True, "problems": [],
                           "warnings": warnings}))
    else:
        print(f"{args.file}: ok")
    return EXIT_OK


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


MAX_FPS, MAX_FRAMES = 100.0, 20_000
"""An animation's frame rate (a GIF's frame times are hundredths of a second) and length."""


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
                   telemetry_rate=args.telemetry_rate, baud=args.baud, board=args.board)
    for note in notes:
        print(f"upright: note: {note}", file=sys.stderr)
    if args.json:
        print(strict_json({"target": args.target, "files": [str(f) for f in files],
                           **({"notes": notes} if args.target == "arduino" else {})}))
    else:
        for f in files:
            print(f"  wrote {f}")
    return EXIT_OK


def _pil(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.pil import pil

    config = _config(args, log)
    if args.duration is not None and not (math.isfinite(args.duration)
                                          and 0 < args.duration <= 600):
        raise ConfigError(f"--duration {args.duration}: expected simulated seconds in "
                          "(0, 600]")
    return pil(args, config, log)


def _run(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.report import timing_table
    from upright.app.runtime_setup import hardware_runtime, simulated_runtime
    from upright.runtime.commands import KeyboardCommands, UdpCommands

    config = _config(args, log)
    assert config.scenario is not None
    if args.experiment is not None:
        return _experiment(args, config, log)
    duration = config.scenario.duration if args.duration is None else args.duration
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"--duration {duration}: expected a number of seconds > 0")
    from upright.config.build import MAX_TICKS

    if duration * config.scenario.rate > MAX_TICKS:  # the bound check enforces, kept here too
        raise ConfigError(f"--duration {duration:g}: at most {MAX_TICKS:,} ticks at "
                          f"{config.scenario.rate:g} Hz ({MAX_TICKS / config.scenario.rate:g} "
                          "s); a longer run is several runs")
    if args.virtual and not args.sim:
        raise ConfigError("--virtual: a virtual clock runs the simulated robot; add --sim")
    if args.log is None:  # a new log each run: a second run does not trip over the first's
        args.log = default_log(args.config)
    if Path(args.log).exists() and not args.force:
        raise ConfigError(f"--log {args.log}: exists already (it may be the only record of a "
                          "crash); use --force to overwrite it, or another --log")
    source = _command_source(args, config)
    try:
        if args.sim:
            runtime = simulated_runtime(config, args.controller, virtual=args.virtual,
                                        log=args.log, reference=source)
        else:
            runtime = hardware_runtime(config, args.controller, log=args.log,
                                       reference=source)
        log.detail(f"{'simulated' if args.sim else 'hardware'} backend, {runtime.rate:g} Hz, "
                   f"{'virtual' if args.virtual else 'real'} clock, log {args.log}")
        if isinstance(source, UdpCommands):
            print(f"upright: listening for commands on udp://127.0.0.1:{source.port}",
                  file=sys.stderr)
        elif isinstance(source, KeyboardCommands):
            print("upright: arrow keys drive (↑/↓ speed, ←/→ turn), space stops, Ctrl-C "
                  "ends", file=sys.stderr)
        if isinstance(source, UdpCommands | KeyboardCommands):
            from upright.app.live import StatusLine

            key = "key" if isinstance(source, KeyboardCommands) else "datagram"
            with StatusLine(runtime, source, key):
                result = runtime.run(duration)
        else:
            result = runtime.run(duration)
    finally:
        if isinstance(source, UdpCommands | KeyboardCommands):
            source.close()
    if isinstance(source, UdpCommands | KeyboardCommands):
        log.detail(f"commands: {source.received} received, {source.rejected} rejected")
    for event in result.events:
        log.detail(f"t = {event['time']:.3f} s: {event['kind']}: {event['reason']}")
    timing = result.timing()
    # SIGHUP: the terminal went away (an SSH session dropped, a teleop window closed): what
    # would be printed has nowhere to go, and the log holds it all; stdout and stderr apart,
    # so that one gone does not silence the other
    def gone() -> Any:
        hung_up = result.signal == signal.SIGHUP
        return contextlib.suppress(OSError) if hung_up else contextlib.nullcontext()

    with gone():
        _report_run(args, result, timing, timing_table)
    with gone():
        if result.log_error is not None:
            print(f"upright: error: {result.log_error}", file=sys.stderr)
        if result.signal is not None:
            print(f"upright: {result.reason}", file=sys.stderr)
    if result.signal is not None:
        return 128 + result.signal
    return EXIT_FAILED if result.stopped else EXIT_OK


def default_log(config: str | None) -> str:
    """``CONFIG-YYYYMMDD-HHMMSS.uplog`` beside where the command runs (``upright`` for the
    seed's defaults), numbered ``-2``, ``-3`` … when a log of that second exists."""
    stem = Path(config).stem if config else "upright"
    base = f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    name, n = f"{base}.uplog", 1
    while Path(name).exists():
        n += 1
        name = f"{base}-{n}.uplog"
    return name


def _report_run(args: argparse.Namespace, result: Any, timing: dict[str, Any],
                timing_table: Any) -> None:
    if args.json:
        print(strict_json({"timing": timing, "status": result.status, "reason": result.reason,
                           "stopped": result.stopped, "signal": result.signal,
                           "log_error": result.log_error, "events": result.events,
                           "log": args.log}))
    else:
        console = Console()
        if timing["ticks"] > 1:  # a run stopped before its second tick has no timing to show
            console.print(timing_table(timing, virtual=args.virtual))
        console.print(f"  {result.reason}", markup=False)
        console.print(f"  wrote {args.log}" + (" (incomplete)" if result.log_error else ""),
                      markup=False)
        hint = overrun_hint(result.reason, str(timing.get("scheduling", "")))
        if hint:
            console.print(f"  {hint}", markup=False)


def overrun_hint(reason: str, scheduling: str) -> str | None:
    """What to try when the watchdog stopped a real-time run for a late tick (issue 25: the
    reason alone, beside a table of nan, left a user with nothing to do)."""
    if "cycle overrun" not in reason:
        return None
    ordinary = scheduling.startswith("ordinary")
    return ("the machine was too busy to keep the loop's deadlines: "
            + ("run it as root or give it CAP_SYS_NICE, for real-time scheduling; " if ordinary
               else "")
            + "close what else runs, allow later ticks with [runtime] max_late (periods; a "
            "real robot needs it small), or rehearse on the virtual clock (--virtual)")


def _experiment(args: argparse.Namespace, config: DesignConfig, log: _Log) -> int:
    """``run --experiment``: the simulated robot's log of a bench experiment, as the CSV."""
    from upright.identify.logs import write_samples
    from upright.sim import experiments

    if config.drive is None or config.turning:
        raise ConfigError(f"--experiment {args.experiment}: expected a config with a "
                          "[wheeled_robot] table (the two-wheeled robot)")
    suffix = ".csv" if args.sim else ".uplog"
    path = Path("upright-" + args.experiment + suffix if args.log is None else args.log)
    if path.exists() and not args.force:
        raise ConfigError(f"--log {path}: exists already; use --force to overwrite it")
    if not args.sim:
        return _experiment_on_the_robot(args, config, path, log)
    sensors = config.sensors(default=True)
    assert config.scenario is not None and sensors is not None
    rate, rng = config.scenario.rate, np.random.default_rng(config.seed)
    if args.experiment == "balance":
        from upright.identify.balance import balance_log

        columns = balance_log(config, seed=config.seed, **(
            {} if args.duration is None else {"seconds": float(args.duration)}))
    elif args.experiment == "swing":
        if not (math.isfinite(args.angle) and 0 < args.angle < 90):
            raise ConfigError(f"--angle {args.angle}: expected degrees in (0, 90)")
        for option, value in (("--added-mass", args.added_mass),
                              ("--added-distance", args.added_distance)):
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{option} {value}: expected a number >= 0")
        duration = 20.0 if args.duration is None else args.duration
        columns = experiments.simulate_swing(config.robot, sensors, rate=rate, seconds=duration,
                                             angle=math.radians(args.angle), rng=rng,
                                             added_mass=args.added_mass,
                                             added_distance=args.added_distance)
    else:  # the wheels off the ground: under the script, or (imu) held still, no duty
        drive = config.drive
        duration = 60.0 if args.duration is None else args.duration
        if not (math.isfinite(duration) and duration > 0):
            raise ConfigError(f"--duration {duration}: expected a number of seconds > 0")
        script = (experiments.quasistatic_and_dynamic() if args.experiment == "wheels"
                  else [(0.0, 0.0), (duration - 1.0 / rate, 0.0)])
        columns = experiments.simulate_wheels_off(config.robot, drive.motor, drive.battery,
                                                  sensors, rate=rate, script=script, rng=rng)
    write_samples(path, columns, comment=f"upright run --sim --experiment {args.experiment}: "
                                         f"{rate:g} Hz, seed {config.seed}")
    log.detail(f"{len(columns['t'])} samples")
    if args.json:
        print(strict_json({"experiment": args.experiment, "log": str(path),
                           "samples": len(columns["t"]), "rate": rate}))
    else:
        Console().print(f"  wrote {path} ({len(columns['t'])} samples at {rate:g} Hz)")
    return EXIT_OK


def _experiment_on_the_robot(args: argparse.Namespace, config: DesignConfig, path: Path,
                             log: _Log) -> int:
    """``run --experiment`` on the robot: the open-loop duty script through the runtime, its
    telemetry logged (``upright identify`` reads it)."""
    from upright.app.runtime_setup import experiment_runtime, hardware_runtime
    from upright.control.script import DutyScript
    from upright.identify.balance import EXPERIMENT
    from upright.sim.experiments import quasistatic_and_dynamic

    duration = (None if args.duration is None else float(args.duration))
    if args.experiment == "balance":  # balancing, driving slowly, the excitation added
        speed = EXPERIMENT["speed"]
        runtime = hardware_runtime(
            config, "lqr", log=path, reference=lambda t: [speed * t, speed, 0.0, 0.0],
            excitation={"amplitude": EXPERIMENT["amplitude"], "switch": EXPERIMENT["switch"],
                        "seed": config.seed})
        print("upright: let it go upright on the floor, with 3 m of room ahead: it drives "
              f"at {speed:g} m/s", file=sys.stderr)
        return _finish_experiment(args, runtime.run(EXPERIMENT["seconds"] if duration is None
                                                    else duration), path, log)
    if args.experiment == "wheels":
        script = DutyScript(quasistatic_and_dynamic())
        duration = script.duration if duration is None else duration
    else:  # standing still (imu) or swinging (swing): no duty
        duration = (60.0 if args.experiment == "imu" else 20.0) if duration is None else duration
        script = DutyScript([[0.0, 0.0]])
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"--duration {duration}: expected a number of seconds > 0")
    runtime = experiment_runtime(config, script, log=path,
                                 guarded=args.experiment != "swing")
    print({"imu": "upright: hold the robot still and upright, on its stand",
           "swing": "upright: hang the robot by its axle, its motors unplugged; let it go now",
           "wheels": "upright: hold the body still with its wheels off the ground: the "
                     "wheels will turn"}[args.experiment], file=sys.stderr)
    return _finish_experiment(args, runtime.run(duration), path, log)


def _finish_experiment(args: argparse.Namespace, result: Any, path: Path, log: _Log) -> int:
    log.detail(result.reason)
    if args.json:
        print(strict_json({"experiment": args.experiment, "log": str(path),
                           "status": result.status, "reason": result.reason}))
    else:
        Console().print(f"  {result.reason}\n  wrote {path}")
    if result.signal is not None:
        return 128 + int(result.signal)
    return EXIT_FAILED if result.stopped else EXIT_OK


def _command_source(args: argparse.Namespace, config: DesignConfig) -> Any:
    """Where ``run``'s commands come from: the keys, UDP, a CSV, or the config's rows."""
    from upright.runtime.commands import KeyboardCommands, ScriptCommands, UdpCommands

    live = args.teleop or args.udp is not None
    if not config.turning and (live or args.commands is not None):
        flag = "--teleop" if args.teleop else "--udp" if args.udp is not None else "--commands"
        raise ConfigError(f"{flag}: commands drive the robot that turns; give the config's "
                          "[wheeled_robot] a track_width (m)")
    timeout = args.command_timeout
    if timeout is not None and not live:
        raise ConfigError(f"--command-timeout {timeout}: a timeout is for --teleop or --udp")
    if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
        raise ConfigError(f"--command-timeout {timeout}: expected a number of seconds > 0")
    if args.teleop:
        if args.virtual:
            raise ConfigError("--teleop: a person drives in real time; drop --virtual")
        if not sys.stdin.isatty():
            raise ConfigError("--teleop: the arrow keys are read from a terminal, and stdin "
                              "is not one")
        limits = config.drive_limits()
        return KeyboardCommands(sys.stdin.fileno(), timeout=timeout or 5.0,
                                max_speed=limits.max_speed, max_yaw_rate=limits.max_yaw_rate)
    if args.udp is not None:
        try:
            return UdpCommands(args.udp, timeout=timeout or 0.5)
        except ParameterError as error:
            raise ConfigError(f"--udp {args.udp}: expected {error.expected}") from None
    if args.commands is not None:
        return ScriptCommands.from_csv(args.commands)
    return None


def _compare(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.progress import steps

    config = _config(args, log)
    with steps("starting", quiet=args.json, detail=log.detail) as step:
        runs, rows, files = _compared(args, config, log, step)
    if args.json:
        print(strict_json({"metrics": rows, "files": [str(f) for f in files]}))
    else:
        console = Console()
        console.print(metrics_table(rows, "upright compare — the same scenario, side by side",
                                    command=next(iter(runs.values())).meta["input"]))
        from upright.app.demo import run_sentences

        for (name, run), sentence in zip(runs.items(), run_sentences(runs, rows),
                                         strict=True):
            hint = (" TiltKalman trusts the accelerometer's angle, which a balancing robot's "
                    "own acceleration hides (the tutorial, section 5)."
                    if name == "tilt_kalman" and run.status != "completed" else "")
            console.print(f"  {sentence}{hint}")
        for f in files:
            console.print(f"  wrote {f}")
    return EXIT_OK


def _compared(args: argparse.Namespace, config: DesignConfig, log: _Log,
              step: Callable[[str], None]) -> tuple[dict[str, SimResult],
                                                    dict[str, dict[str, Any]], list[Path]]:
    """compare's runs, their metrics and the files written."""
    from upright.app.viz import plot

    runs: dict[str, SimResult] = {}
    if args.estimators is not None:
        kinds = [kind.strip() for kind in args.estimators.split(",") if kind.strip()]
        for kind in kinds:
            if kind not in ESTIMATORS:
                raise ConfigError(f"--estimators {kind!r}: expected names from "
                                  f"{', '.join(ESTIMATORS)}")
        for kind in kinds:
            step(f"running {args.controller} + {kind}")
            runs[kind] = config.run(args.controller, estimator=kind, engine=args.engine,
                                    label=f"{args.controller} + {kind}")
    else:
        for name in config.controllers:
            step(f"running {name}")
            runs[name] = config.run(name, engine=args.engine)
    for run in runs.values():
        _tell(run, log)
    rows = {name: metrics(run, config.Q, config.R).as_dict() for name, run in runs.items()}
    with staged(args.out) as stage:
        folder = stage.path
        step("writing the runs")
        written = [run.to_csv(folder / f"{name}.csv") for name, run in runs.items()]
        written += [run.save(folder / f"{name}.npz") for name, run in runs.items()]
        step("drawing compare.png")
        written += [plot(list(runs.values()), folder / "compare.png"),
                    _json(folder / "metrics.json", rows)]
        if args.animate:
            from upright.app.animation import animate

            written.append(animate(list(runs.values()), folder / "compare.gif",
                                   progress=lambda said: step(f"compare.gif: {said}")))
    files = [stage.final(f) for f in written]
    log.detail("wrote the files")
    return runs, rows, files


def _demo(args: argparse.Namespace, log: _Log) -> int:
    from rich.progress import Progress, SpinnerColumn, TextColumn

    from upright.app.demo import run_demo

    config = _config(args, log) if args.config else None
    console = Console(stderr=args.json)

    def step(message: str) -> None:
        bar.update(task, description=message)
        log.detail(message)

    with staged(args.out) as stage, Progress(  # the folder checked before the spinner starts
            SpinnerColumn(), TextColumn("{task.description}"), console=console,
            transient=True) as bar:
        task = bar.add_task("starting", total=None)
        result = run_demo(stage.path, args.robot, progress=step, config=config)
    result = replace(result, files=[stage.final(f) for f in result.files])
    if args.json:
        print(strict_json({"metrics": result.summary, "files": [str(f) for f in result.files]}))
        return EXIT_OK
    name = Path(args.config).stem if args.config else args.robot
    console.print(metrics_table(result.summary, f"upright demo — the {name} robot",
                                command=result.command))
    for f in result.files:
        console.print(f"  wrote {f}")
    return EXIT_OK


def _record(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.record import record

    return record(args, log.detail)


def _robust(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.robust import robust

    return robust(args, log.detail)


def _identify(args: argparse.Namespace, log: _Log) -> int:
    from upright.app.identify import identify

    return identify(args, log.detail)


def _json(path: Path, data: object) -> Path:
    try:
        path.write_text(strict_json(data, indent=2) + "\n")
    except OSError as error:
        raise ConfigError(f"{path}: cannot write: {error.strerror or error}") from None
    return path


QUICK_COMMANDS = ("init", "check", "plot", "animate", "export")
"""Commands that run no compiled kernel."""


@contextlib.contextmanager
def _compile_notes(on: bool) -> Iterator[None]:
    """A line every second or so while numba compiles (no silent wait): on a machine's first
    run, and whenever a command first runs a kind of robot or controller."""
    if not on:
        yield
        return
    from upright.app.compiling import CompileNotes

    with CompileNotes(cold=not kernels_compiled()):
        yield


def kernels_compiled() -> bool:
    """Whether this machine has compiled upright's physics already (numba's cache holds the
    two-wheeler's and the cart-pole's, which every simulation and every EKF uses); True
    when that cannot be told."""
    try:
        from upright.plants import integrate

        kernels: tuple[Any, ...] = (integrate._cartpole_pass, integrate._wheeled_pass)
        return all(os.path.exists(kernel._cache._cache_file._index_path) for kernel in kernels)
    except Exception:  # numba's cache layout is its own: no note rather than a wrong one
        return True


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    commands = {"design": _design, "simulate": _simulate, "compare": _compare, "demo": _demo,
                "animate": _animate, "init": _init, "check": _check, "run": _run,
                "plot": _plot, "export": _export, "identify": _identify, "pil": _pil,
                "record": _record, "robust": _robust}
    verbose = 0
    try:
        args = build_parser().parse_args(argv)  # a Ctrl-C here too is one line
        verbose = args.verbose
        with catching_interrupts():
            compiles = args.command not in QUICK_COMMANDS
            quiet = bool(getattr(args, "json", False))  # --json: stderr as quiet as the spinners
            with _compile_notes(compiles and not quiet):  # any compile said
                code = commands[args.command](args, _Log(args.verbose))
        if interrupted():  # a library swallowed the KeyboardInterrupt: the command still ends
            raise KeyboardInterrupt
        return code
    except UprightError as error:
        print(f"upright: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # the reader (e.g. `head`) closed the pipe: not our failure
        sys.stderr.close()
        return EXIT_OK
    except KeyboardInterrupt as stop:
        number = (stop.args[0] if stop.args and isinstance(stop.args[0], int)
                  else received_signal())
        with contextlib.suppress(OSError):  # after SIGHUP the terminal may be gone
            print(stopped_line(number), file=sys.stderr)
        return 128 + number
    except Exception as error:  # a bug: one line, the traceback with -v
        if interrupted():  # a library broken by the interrupt it swallowed (numba's compiler
            # mid-compile: "no compiled object yet"): the interrupt is what ended the command
            number = received_signal()
            with contextlib.suppress(OSError):
                print(stopped_line(number), file=sys.stderr)
            return 128 + number
        if verbose:
            traceback.print_exc()
        text = " ".join(str(error).split())[:300]
        print(f"upright: internal error: {type(error).__name__}: {text} (this is a bug in "
              "upright; please report it, with -v for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
