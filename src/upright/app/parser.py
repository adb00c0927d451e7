"""The ``upright`` command's arguments: every sub-command, its options, help and examples."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any, NoReturn

from upright._version import __version__
from upright.config.build import ESTIMATORS
from upright.config.controllers import names as controller_names

__all__ = ["EXIT_FAILED", "EXIT_INTERNAL", "EXIT_OK", "EXIT_USAGE", "build_parser"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 3
"""0 ok; 1 the run failed (fell, diverged, stopped); 2 bad input; 3 an internal error (a bug:
one line, the traceback with -v). A run stopped by signal N exits 128 + N."""
ENGINES = ("auto", "python", "compiled")
Sub = Callable[..., argparse.ArgumentParser]
"""Adds a sub-command with the options every command shares (``-v``)."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit 2), like every other bad input."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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

    for add in (_design, _simulate, _init, _check, _animate, _demo, _run, _identify, _robust,
                _record, _export, _pil, _plot, _compare, _studio):  # the order of --help's list
        add(sub)
    return parser


def _design(sub: Sub) -> None:
    design = sub(
        "design", help="linearise, analyse and design the LQR; print the report",
        description="Linearise the robot about upright, read its eigenvalues and "
                    "controllability, design the LQR and print the report.",
        epilog="examples:\n  upright design\n  upright design robot.toml --json\n"
               "  upright design identified.toml --compare robot.toml\n"
               "  upright design robot.toml --require --out tuned.toml",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    design.add_argument("config", nargs="?", help="TOML file with the robot ([robot] or "
                        "[wheeled_robot]) and its [lqr] weights (default: the seed's worked "
                        "example)")
    design.add_argument("--json", action="store_true", help="print one JSON object instead")
    design.add_argument("--compare", default=None, metavar="OLD",
                        help="the config before identification: both designs (gains, poles, "
                             "gain margins, the scenario's run) on the robot this config "
                             "describes")
    design.add_argument("--require", action="store_true",
                        help="find LQR weights whose loops (the true state's and the "
                             "config's estimator's) meet minimum margins, or say which cannot "
                             "be met and why; exit 1 when none is found")
    design.add_argument("--min-gain", type=float, default=2.0, metavar="G",
                        help="--require: gain margin both ways (default 2, i.e. 6 dB)")
    design.add_argument("--min-phase", type=float, default=30.0, metavar="DEG",
                        help="--require: phase margin (default 30)")
    design.add_argument("--min-delay", type=float, default=2.0, metavar="PERIODS",
                        help="--require: delay margin in loop periods (default 2)")
    design.add_argument("--out", default=None, metavar="FILE",
                        help="--require: write the config with the weights found (its "
                             "comments kept)")
    design.add_argument("--force", action="store_true", help="--out: overwrite FILE")


def _simulate(sub: Sub) -> None:
    simulate = sub(
        "simulate", help="run the scenario with one controller; write the plot, CSV, metrics",
        description="Simulate the nonlinear robot under a digital controller (zero-order hold, "
                    "RK4) through the config's scenario, and write plot.png, run.csv, run.npz "
                    "and metrics.json to --out.",
        epilog="examples:\n  upright simulate\n  upright simulate robot.toml --controller pid "
               "--out runs/pid",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    simulate.add_argument("config", nargs="?", help="TOML config (default: the seed's robot)")
    simulate.add_argument("--controller", default="lqr", choices=controller_names(),
                          help="which controller (default lqr)")
    simulate.add_argument("--out", default="upright-run", help="output folder")
    simulate.add_argument("--engine", default="auto", choices=ENGINES,
                          help="auto (compiled where it covers the blocks), python (the "
                               "reference tick) or compiled")
    simulate.add_argument("--json", action="store_true", help="print the metrics as JSON")
    simulate.add_argument("--require-balance", action="store_true",
                          help="exit 1 when the robot falls or the run diverges")


def _init(sub: Sub) -> None:
    init = sub(
        "init", help="write a complete, commented config file",
        description="Write every table and key, with its unit and default, for the seed's "
                    "robot, the hobby two-wheeler, or the hobby robot that turns.",
        epilog="examples:\n  upright init robot.toml\n  upright init --robot hobby hobby.toml"
               "\n  upright init --robot turning turning.toml",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    init.add_argument("file", help="the TOML file to write")
    init.add_argument("--robot", default="seed", choices=("seed", "hobby", "turning"),
                      help="turning: the hobby robot with its track, drive limits and a "
                           "square of [[command]] rows")
    init.add_argument("--force", action="store_true", help="overwrite an existing file")
    init.add_argument("--json", action="store_true", help="print what was written as JSON")


def _check(sub: Sub) -> None:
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


def _animate(sub: Sub) -> None:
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


def _demo(sub: Sub) -> None:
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


def _run(sub: Sub) -> None:
    run = sub(
        "run", help="run the loop in real time: the simulated robot (--sim) or the real one",
        description="Run sense → estimate → control → actuate at the config's rate through "
                    "upright.runtime: on the simulated robot with --sim (in real time, or "
                    "as fast as possible with --virtual), or on the robot that [hardware] "
                    "wires. Writes the crash-safe telemetry log and prints the timing table "
                    "(period, lateness percentiles, overruns, each stage's compute time).",
        epilog="examples:\n  upright run --sim --duration 10\n"
               "  upright run robot.toml --sim --virtual --log run.uplog --json\n"
               "  upright run robot.toml --duration 60        (on the robot)\n"
               "  upright run turning.toml --sim --teleop --duration 120   (arrow keys)\n"
               "  upright run turning.toml --sim --udp 5005   (a phone or gamepad bridge)\n"
               "  upright run hobby.toml --sim --experiment wheels --log wheels.csv",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("config", nargs="?", help="TOML config (default: the seed's robot)")
    run.add_argument("--sim", action="store_true", help="the simulated robot, not hardware")
    run.add_argument("--virtual", action="store_true",
                     help="with --sim: a virtual clock, as fast as possible")
    run.add_argument("--duration", type=float, default=None,
                     help="seconds (default: the scenario's duration)")
    run.add_argument("--controller", default="lqr", choices=controller_names())
    run.add_argument("--log", default=None,
                     help="the telemetry log to write (default: CONFIG-YYYYMMDD-HHMMSS.uplog, "
                          "a new one each run)")
    run.add_argument("--force", action="store_true",
                     help="overwrite an existing log (it may be the only record of a crash)")
    run.add_argument("--json", action="store_true", help="print the timing and result as JSON")
    run.add_argument("--experiment", choices=("imu", "swing", "wheels", "balance"),
                     default=None,
                     help="an identification experiment instead (imu: held still, upright, "
                          "for --duration, default 60 s; swing: hung by its axle and let go, "
                          "20 s; wheels: off the ground under SysId's ramps and steps; "
                          "balance: driving at 0.15 m/s for 15 s with a ±0.01 duty "
                          "excitation): with --sim, the simulated robot's log as the CSV; on "
                          "the robot, the open-loop scripts through the runtime and its log")
    run.add_argument("--angle", type=float, default=20.0, metavar="DEG",
                     help="swing: where it is let go from, degrees from hanging (default 20)")
    run.add_argument("--added-mass", type=float, default=0.0, metavar="KG",
                     help="swing: a mass clamped to the body below the axle (default none)")
    run.add_argument("--added-distance", type=float, default=0.0, metavar="M",
                     help="swing: how far below the axle its centre is")
    drive = run.add_mutually_exclusive_group()
    drive.add_argument("--teleop", action="store_true",
                       help="the robot that turns: drive it with the arrow keys (space stops)")
    drive.add_argument("--udp", type=int, metavar="PORT", default=None,
                       help="the robot that turns: JSON commands {\"speed\": m/s, "
                            "\"yaw_rate\": rad/s} on UDP port PORT of 127.0.0.1")
    drive.add_argument("--commands", metavar="CSV", default=None,
                       help="the robot that turns: rows of time (s), speed (m/s), yaw_rate "
                            "(rad/s) (default: the config's [[command]] tables)")
    run.add_argument("--command-timeout", type=float, default=None, metavar="S",
                     help="with --teleop or --udp: seconds without a command before the robot "
                          "stops, balancing (default 5 for keys, 0.5 for UDP)")


def _identify(sub: Sub) -> None:
    identify = sub(
        "identify", help="a robot's parameters from its own logs",
        description="Identify parameters from logs the robot made, each with its 95% interval, "
                    "and say what a log is too short or too flat to show.\n"
                    "  imu     one log of the robot standing still: each IMU axis's noise "
                    "density, bias walk, bias instability and bias (Allan deviation)\n"
                    "  swing   the robot hung by its axle and let swing; a second log with a "
                    "weighed mass clamped below the axle gives the centre of mass's height: "
                    "com_height and body_inertia\n"
                    "  wheels  the wheels off the ground under PWM ramps and steps: each "
                    "motor's k_S, k_V, k_A and the deadband (SysId's constants), and [motor]\n"
                    "  balance the robot driving slowly with a small excitation: the whole "
                    "model's grey-box fit, com_height and body_inertia\n"
                    "Logs: the runtime's telemetry or a CSV with a header (t and the channels "
                    "by name, SI; see docs/identify.md).",
        epilog="examples:\n  upright identify imu still.csv --bandwidth 94\n"
               "  upright identify swing bare.csv loaded.csv --added-mass 0.2 "
               "--added-distance 0.25 --config robot.toml --out identified.toml\n"
               "  upright identify wheels wheels.uplog --config robot.toml --plot wheels.png",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    identify.add_argument("experiment", metavar="EXPERIMENT",
                          help="imu, swing, wheels or balance")
    identify.add_argument("logs", nargs="+", metavar="LOG",
                          help="the log (swing: the bare swing, then the loaded one)")
    identify.add_argument("--bandwidth", type=float, default=None,
                          help="imu: Hz, the IMU's low-pass when the log was taken (default: "
                               "the config's [sensors.imu] bandwidth, else 94)")
    identify.add_argument("--added-mass", type=float, default=None, metavar="KG",
                          help="swing: the mass clamped to the body for the second log")
    identify.add_argument("--added-distance", type=float, default=None, metavar="M",
                          help="swing: how far below the axle its centre is")
    identify.add_argument("--latency", type=float, default=0.0, metavar="S",
                          help="wheels: seconds from the encoder's read to the PWM taking the "
                               "duty (the loop's time between them; default 0). The fit cannot "
                               "tell it from the wheels' inertia: 0.5 ms left out reads as "
                               "several %% more k_A")
    identify.add_argument("--config", default=None,
                          help="the robot's config: what the fit takes as known, and the base "
                               "of --out")
    identify.add_argument("--out", default=None,
                          help="write the config with the identified values (TOML; refused "
                               "when it exists, without --force, and when it is an input)")
    identify.add_argument("--force", action="store_true", help="--out: overwrite it")
    identify.add_argument("--plot", default=None, metavar="PNG",
                          help="the data against the model, and the residual (imu: the Allan "
                               "deviation against its fit)")
    identify.add_argument("--json", action="store_true", help="print one JSON object")


def _robust(sub: Sub) -> None:
    robust = sub(
        "robust", help="how close to falling: Monte Carlo, survival maps",
        description="Run the design as written against the robots the config's [robust] table "
                    "describes: each sample draws the uncertain parameters (any config key: "
                    "com_height = {dist = \"normal\", rel_sigma = 0.1}, battery.voltage, "
                    "disturbance[0].impulse, x0[2], …) and runs the full stack. It prints the "
                    "survival probability with its 95%% interval, the distributions of peak "
                    "tilt, drift and effort, and the parameters that matter most, and writes "
                    "OUT/samples.parquet (chunk by chunk: a killed sweep resumes), the worst "
                    "runs and a figure. --map push|roa|grid draws a survival map instead.",
        epilog="examples:\n  upright robust robot.toml --samples 2000\n"
               "  upright robust robot.toml --samples 100000 --workers 2 --out mc\n"
               "  upright robust robot.toml --scheduler tcp://10.0.0.5:8786\n"
               "  upright robust robot.toml --map push --samples 50\n"
               "  upright robust robot.toml --map roa --points 21\n"
               "  upright robust robot.toml --map grid --x disturbance[0].impulse=0:1 "
               "--y com_height=0.08:0.12\n"
               "  upright robust robot.toml --replay 17",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    robust.add_argument("config", help="TOML file with a [robust] table")
    robust.add_argument("--samples", type=int, default=None, metavar="N",
                        help="how many (default: [robust] samples, else 1000)")
    robust.add_argument("--seed", type=int, default=None,
                        help="the study's seed (default: [robust] seed, else 0)")
    robust.add_argument("--chunk", type=int, default=None, metavar="N",
                        help="samples a task and a Parquet part (default 100)")
    robust.add_argument("--workers", type=int, default=None, metavar="N",
                        help="run on a Dask LocalCluster of N worker processes (the 'cluster' "
                             "extra)")
    robust.add_argument("--threads", type=int, default=None, metavar="N",
                        help="without --workers: run a chunk's samples on N threads of this "
                             "process (default: one a core, at most 4; the rows do not depend "
                             "on N)")
    robust.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run on the Dask cluster at ADDRESS (tcp://host:8786)")
    robust.add_argument("--out", default="upright-robust", metavar="DIR",
                        help="where the samples, figures and worst runs go (default "
                             "./upright-robust); a sweep found there is resumed")
    robust.add_argument("--map", choices=("push", "roa", "grid"), default=None,
                        help="push: the largest push each of --samples robots survives "
                             "(bisection); roa: the region of attraction in (θ₀, θ̇₀); grid: "
                             "survival over --x × --y")
    robust.add_argument("--x", default=None, metavar="KEY=LOW:HIGH", help="--map grid's x axis")
    robust.add_argument("--y", default=None, metavar="KEY=LOW:HIGH", help="--map grid's y axis")
    robust.add_argument("--points", type=int, default=11, metavar="N",
                        help="--map roa and grid: points an axis (default 11)")
    robust.add_argument("--replay", type=int, default=None, metavar="I",
                        help="run sample I again and save its run (OUT/sample-I.npz)")
    robust.add_argument("--json", action="store_true", help="print one JSON object")


def _record(sub: Sub) -> None:
    record = sub(
        "record", help="the exported sketch's telemetry from a serial port into the CSV",
        description="Read the telemetry the exported Arduino sketch prints on its serial port "
                    "(a header line, then CSV rows; pyserial, the 'serial' extra) into the "
                    "documented CSV that `upright identify` reads. Lines before the header "
                    "are skipped, rows that do not parse are counted and left out; it stops "
                    "after --lines rows, --duration seconds or Ctrl-C and writes --out in "
                    "one move.",
        epilog="examples:\n  upright record --port /dev/ttyACM0 --out still.csv --duration 60\n"
               "  upright record --port COM3 --out swing.csv --lines 4000",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    record.add_argument("--port", required=True, help="the serial port (/dev/ttyACM0, COM3)")
    record.add_argument("--out", required=True, help="the CSV to write")
    record.add_argument("--baud", type=int, default=115200, help="default 115200, the sketch's")
    record.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after this many seconds")
    record.add_argument("--lines", type=int, default=None, metavar="N",
                        help="stop after this many rows")
    record.add_argument("--experiment", choices=("wheels", "balance"), default=None,
                        help="drive the experiment too: send the sketch the wheels-off script "
                             "as 'duty D' lines (the wheels off the ground), or the balancing "
                             "experiment's 'balance V A' (it drives, excited)")
    record.add_argument("--json", action="store_true", help="print the result as JSON")


def _export(sub: Sub) -> None:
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
    export.add_argument("--controller", default="lqr", choices=controller_names())
    export.add_argument("--estimator", default=None,
                        metavar="{kalman,steady_kalman,tilt_kalman}",
                        help="the estimator to export (default: the config's; steady_kalman "
                             "for float, where the full filter's covariance loses precision)")
    export.add_argument("--precision", default=None, metavar="{double,float}",
                        help="the C type (default double; float for arduino)")
    export.add_argument("--telemetry-rate", type=float, default=50.0, metavar="HZ",
                        help="arduino: how often the sketch prints its telemetry line on the "
                             "serial port, which `upright record` reads (default 50; 0: none)")
    export.add_argument("--baud", type=int, default=115200,
                        help="arduino: the serial port's rate (default 115200; a row a tick "
                             "at 200 Hz needs 500000)")
    export.add_argument("--board", default=None, metavar="{uno,nano,mega}",
                        help="arduino: the board whose pins the sketch uses (default "
                        "[arduino] board, else uno; [arduino] names the pins)")
    export.add_argument("--retune", action="store_true",
                        help="the two-wheeler's loop takes new gains while it runs (up_retune; "
                             "the sketch's serial line 'gains K1 K2 K3 K4', reached over 0.5 s); "
                             "costs RAM and flash, so off by default")
    export.add_argument("--json", action="store_true", help="print the files as JSON")


def _pil(sub: Sub) -> None:
    pil_cmd = sub(
        "pil", help="the Arduino sketch on a simulated microcontroller, in closed loop",
        description="Processor-in-the-loop: export the sketch, build it with avr-gcc against "
                    "the Arduino core as the IDE does, run it on simavr at the board's clock "
                    "with an MPU-6050 on its I²C bus, the encoders on its interrupt pins and "
                    "the H-bridge read from its timers, in lock-step with the nonlinear "
                    "robot; report flash, SRAM and stack, the cycles of each step and loop "
                    "iteration, late ticks, and the closed loop against the design. Needs "
                    "the Debian packages gcc-avr avr-libc arduino-core-avr simavr "
                    "libsimavr-dev. Exit 1 when it does not fit or the robot does not stay "
                    "up.",
        epilog="examples:\n  upright pil hobby.toml\n"
               "  upright pil hobby.toml --board nano --estimator kalman --duration 3",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    pil_cmd.add_argument("config", nargs="?", help="TOML config of a robot with motors")
    pil_cmd.add_argument("--board", default=None, metavar="{uno,nano,mega}",
                         help="the board (default [arduino] board, else uno)")
    pil_cmd.add_argument("--controller", default="lqr", choices=controller_names())
    pil_cmd.add_argument("--estimator", default="steady_kalman",
                         metavar="{kalman,steady_kalman,tilt_kalman}",
                         help="the exported estimator (default steady_kalman, float's)")
    pil_cmd.add_argument("--duration", type=float, default=None, metavar="S",
                         help="simulated seconds of the loop after its start-up (default "
                              "the scenario's)")
    pil_cmd.add_argument("--out", default="upright-pil", help="output folder")
    pil_cmd.add_argument("--retune", action="store_true",
                         help="the sketch exported with --retune (its gains line): what it "
                              "costs the chip")
    pil_cmd.add_argument("--json", action="store_true", help="print the figures as JSON")


def _plot(sub: Sub) -> None:
    plot_cmd = sub(
        "plot", help="plot saved runs or telemetry logs",
        description="Tilt, position and command over time of runs saved by simulate, "
                    "compare or demo (.npz) or logged by run (.uplog).",
        epilog="examples:\n  upright plot robot-20261221-061500.uplog\n"
               "  upright plot cmp/lqr.npz cmp/pid.npz --out both.png",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    plot_cmd.add_argument("run", nargs="+", help=".npz runs or .uplog logs")
    plot_cmd.add_argument("--out", default=None, help="the PNG (default: next to the first)")
    plot_cmd.add_argument("--json", action="store_true", help="print what was written as JSON")


def _studio(sub: Sub) -> None:
    studio = sub(
        "studio", help="design, tune and watch the robot in the browser",
        description="A local web page (pip install 'upright[studio]'): the config's controls, "
                    "its poles, response and margins re-computed on every change, a pinned "
                    "design A compared with B, saving and export, a quick Monte Carlo and the "
                    "region of attraction, and a live view of `upright run --sim` with a "
                    "drive pad.",
        epilog="examples:\n  upright studio\n  upright studio robot.toml --port 8400\n"
               "  upright studio --robot turning",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    studio.add_argument("config", nargs="?", help="TOML config (default: --robot's, as "
                                                  "upright init writes it)")
    studio.add_argument("--robot", default="seed", choices=("seed", "hobby", "turning"),
                        help="without a config: which robot to start from (default seed)")
    studio.add_argument("--port", type=int, default=8321, help="the TCP port (default 8321)")
    studio.add_argument("--host", default="127.0.0.1",
                        help="the address to listen on (default 127.0.0.1, this machine "
                             "only); any other needs the token it prints")
    studio.add_argument("--token", default=None, help=argparse.SUPPRESS)


def _compare(sub: Sub) -> None:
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
    compare.add_argument("--engine", default="auto", choices=ENGINES,
                         help="auto, python or compiled (as for simulate)")
    compare.add_argument("--estimators", default=None, metavar="LIST",
                         help="compare estimators instead (comma-separated from "
                              f"{', '.join(ESTIMATORS)}) on one controller's loop, with the "
                              "config's sensors (an MPU-6050 and encoder if it has none)")
    compare.add_argument("--controller", default="lqr", choices=controller_names(),
                         help="the controller for --estimators (default lqr)")
    compare.add_argument("--animate", action="store_true",
                         help="also write compare.gif: the runs side by side")
    compare.add_argument("--json", action="store_true", help="print the metrics as JSON")
