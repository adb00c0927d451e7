"""``upright run``: the loop in real time, on the simulated robot or the real one, and the
identification experiments on the robot."""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from upright._json import dumps as strict_json
from upright.app.commands.common import _config, _Log
from upright.app.parser import EXIT_FAILED, EXIT_OK
from upright.config.build import DesignConfig
from upright.errors import ConfigError, ParameterError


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
    # the two-wheeler's --udp takes new gains only ({"gains": K, "ramp": s}): no commands
    reference, tuning = (source, None) if config.turning else (None, source)
    try:
        if args.sim:
            runtime = simulated_runtime(config, args.controller, virtual=args.virtual,
                                        log=args.log, reference=reference, tuning=tuning)
        else:
            runtime = hardware_runtime(config, args.controller, log=args.log,
                                       reference=reference, tuning=tuning)
        log.detail(f"{'simulated' if args.sim else 'hardware'} backend, {runtime.rate:g} Hz, "
                   f"{'virtual' if args.virtual else 'real'} clock, log {args.log}")
        if isinstance(source, UdpCommands):
            what = "commands" if config.turning else "new gains"
            print(f"upright: listening for {what} on udp://127.0.0.1:{source.port}",
                  file=sys.stderr)
        elif isinstance(source, KeyboardCommands):
            print("upright: arrow keys drive (↑/↓ speed, ←/→ turn), space stops, Ctrl-C "
                  "ends", file=sys.stderr)
        if isinstance(source, UdpCommands | KeyboardCommands) and config.turning:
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
    if not config.turning and (args.teleop or args.commands is not None):
        flag = "--teleop" if args.teleop else "--commands"
        raise ConfigError(f"{flag}: commands drive the robot that turns; give the config's "
                          "[wheeled_robot] a track_width (m)")
    if not config.turning and args.command_timeout is not None:
        raise ConfigError(f"--command-timeout {args.command_timeout}: a timeout is for the "
                          "turning robot's commands (the two-wheeler's --udp takes gains only)")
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
