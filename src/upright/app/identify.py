"""``upright identify EXPERIMENT LOG… [--config robot.toml] [--out identified.toml] [--json]``:
each experiment's parameters with their 95% intervals, the fit's quality, what the log cannot
show, a figure of the data against the model, and the config with the identified values.

- ``imu``: one stationary log → ``[sensors.imu]``'s noise densities (Allan deviation).
  ``--plot``: each axis's Allan deviation against its fit.
- ``swing``: the bare swing's log, and a second with ``--added-mass`` kg clamped
  ``--added-distance`` m below the axle → ``[wheeled_robot]`` com_height and body_inertia (or
  one log, the com_height taken from the config, measured on an edge).
- ``balance``: the robot's log driving slowly with the excitation (``run --experiment
  balance``) → ``[wheeled_robot]`` com_height and body_inertia, from the whole model's
  prediction-error fit with the config's values as priors.
- ``wheels``: the wheels-off log (each wheel's duty and encoder, the battery) → ``[motor]``
  deadband, friction and constants: SysId's k_S, k_V, k_A in volts, turned into torques with
  the config's R / (η K) (the datasheet's until the balancing log measures it).
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from upright._json import dumps as strict_json
from upright._outputs import figure_file, staged_file
from upright.app.parser import EXIT_OK
from upright.config.build import DesignConfig, load_config, parse_config
from upright.errors import ConfigError

__all__ = ["EXPERIMENTS", "identified_into", "identify", "identify_logs"]

EXPERIMENTS = ("imu", "swing", "wheels", "balance")


def identify(args: argparse.Namespace, detail: Any) -> int:
    """Run one experiment's identification; the exit code."""
    if args.experiment not in EXPERIMENTS:
        raise ConfigError(f"experiment {args.experiment!r}: expected one of "
                          f"{', '.join(EXPERIMENTS)}")
    if args.out is not None:  # refused before the fit, as init and run --log refuse
        out = Path(args.out)
        inputs = [Path(p) for p in (*args.logs, args.config) if p is not None]
        if any(out.exists() and p.exists() and out.samefile(p) for p in inputs):
            raise ConfigError(f"--out {args.out}: is one of the files this reads; write the "
                              "identified config to another file")
        if out.exists() and not args.force:
            raise ConfigError(f"--out {args.out}: exists; give --force to overwrite it")
    if args.plot is not None:
        figure_file("--plot", args.plot)
    from upright.app.progress import steps

    with steps(f"identifying: {args.experiment}", quiet=args.json, detail=detail):
        result = _identified(args, detail)
    if args.json:
        print(strict_json(result))
        return EXIT_OK
    _print(result)
    return EXIT_OK


def _identified(args: argparse.Namespace, detail: Any) -> dict[str, Any]:
    """The fit's result, its --out and --plot written."""
    result, updates, data = _fitted(args, detail)
    result["out"] = _write(args, data, updates, result) if args.out is not None else None
    return result


def _fitted(args: argparse.Namespace, detail: Any
            ) -> tuple[dict[str, Any], dict[str, dict[str, Any]], dict[str, Any]]:
    """The fit: its result (the --plot written), the config's updates ({table: {key:
    value}}) and the config's document."""
    data: dict[str, Any] = {}
    config = load_config(args.config)  # validated first: --out must stay a good config
    if args.config is not None:
        data = tomllib.loads(Path(args.config).read_text(encoding="utf-8"))
    run = {"imu": _imu, "swing": _swing, "wheels": _wheels,
           "balance": _balance}[args.experiment]
    result, updates, figure = run(args, config, data, detail)
    result["warnings"] = [*result.get("warnings", [])]
    if figure is not None:
        import matplotlib.pyplot as plt

        try:
            if args.plot is not None:
                with staged_file(Path(args.plot), "--plot") as temporary:
                    from upright.app.figures import save_figure

                    save_figure(figure, temporary, dpi=110)
                result["plot"] = args.plot
        finally:  # made whether or not it is drawn: closed, or a long process collects them
            plt.close(figure)
    return result, updates, data


def identify_logs(experiment: str, logs: list[str], *, config: str | None = None,
                  bandwidth: float | None = None, added_mass: float | None = None,
                  added_distance: float | None = None, latency: float = 0.0,
                  plot: str | None = None) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """What ``upright identify EXPERIMENT LOGS --config CONFIG [--plot PLOT]`` computes,
    without printing: the result (as ``--json`` prints it) and the config's updates
    ({table: {key: value}}, what ``--out`` writes). The studio's identify view calls it."""
    if experiment not in EXPERIMENTS:
        raise ConfigError(f"experiment {experiment!r}: expected one of "
                          f"{', '.join(EXPERIMENTS)}")
    if plot is not None:
        figure_file("--plot", plot)
    args = argparse.Namespace(experiment=experiment, logs=list(logs), config=config,
                              bandwidth=bandwidth, added_mass=added_mass,
                              added_distance=added_distance, latency=latency, out=None,
                              force=False, plot=plot, json=True)
    result, updates, _ = _fitted(args, lambda *_: None)
    return result, updates


def _write(args: argparse.Namespace, data: dict[str, Any],
           updates: dict[str, dict[str, Any]], result: dict[str, Any]) -> str:
    """The user's config with ``updates`` ({table: {key: value}}) edited in place (tomlkit:
    its comments, order and layout kept), each changed key commented with where its value came
    from and its interval; validated, written in one move. (It was rewritten whole by
    tomli-w: comments and units gone, lists exploded, 17-digit floats, tables moved.)"""
    import tomlkit

    text = Path(args.config).read_text(encoding="utf-8") if args.config is not None else ""
    document = tomlkit.parse(text)
    shown = " ".join(_printable(name) for name in args.logs)  # a name is no TOML line
    identified_into(document, updates, result, f"identify {args.experiment} {shown}")
    head = (f"# upright identify {args.experiment} " + shown + ": "
            + ", ".join(f"{t}.{k}" for t, v in updates.items() for k in v) + " identified\n")
    text = head + tomlkit.dumps(document)
    parse_config(tomllib.loads(text), source=args.out)  # a config upright takes as it is
    with staged_file(Path(args.out)) as temporary:
        temporary.write_text(text, encoding="utf-8")
    return str(args.out)


def identified_into(document: Any, updates: dict[str, dict[str, Any]], result: Any,
                    source: str) -> None:
    """Write ``updates`` ({table: {key: value}}) into a tomlkit document in place (its
    comments, order and layout kept), each changed key commented with ``source`` and its
    value's interval from ``result``."""
    import tomlkit

    notes = _notes(result)
    for table, values in updates.items():
        node: Any = document
        parts = table.split(".")  # sensors.imu: [sensors] holds only [sensors.imu]
        for part in parts:
            if part not in node:
                node[part] = tomlkit.table(is_super_table=part != parts[-1])
            node = node[part]
        for key, value in values.items():
            item = tomlkit.item(float(f"{value:.6g}") if isinstance(value, float) else value)
            item.comment(source + (f": {notes[f'{table}.{key}']}" if f"{table}.{key}" in notes
                                   else ""))
            node[key] = item


def _notes(result: Any) -> dict[str, str]:
    """Each identified config key's value and 95% interval, from the result (wherever its
    estimates sit: parameters, a wheel's, a channel's)."""
    found: dict[str, str] = {}
    if isinstance(result, dict):
        if result.get("config") and result.get("value") is not None and result.get("ci"):
            low, high = result["ci"]
            found[str(result["config"])] = (f"{result['value']:.4g} [{low:.4g}, {high:.4g}] "
                                            f"{result.get('unit') or ''}".rstrip() + " (95%)")
        for value in result.values():
            found.update(_notes(value))
    elif isinstance(result, list):
        for value in result:
            found.update(_notes(value))
    return found


def _printable(name: str) -> str:
    """A file name as one line of a TOML comment: its control characters escaped."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in name)


def _columns(path: str, needed: tuple[str, ...]) -> tuple[dict[str, Any], float]:
    from upright.identify.logs import read_samples

    columns, rate = read_samples(path)
    missing = [c for c in needed if c not in columns]
    if missing:
        raise ConfigError(f"{path}: no {', '.join(missing)} column: expected "
                          f"{', '.join(needed)}; it has {', '.join(sorted(columns))}")
    return columns, rate


def _battery(columns: dict[str, Any], config: DesignConfig, path: str) -> None:
    """The log's battery column, or where the robot measured none (the Arduino sketch without
    a divider writes 0.000 V) the configured pack's voltage, said on stderr: the fits multiply
    the duty by it, and 0 V would make every torque zero."""
    battery = np.asarray(columns["battery"], dtype=np.float64)
    if np.all(battery > 0.0):
        return
    if np.any(battery > 0.0):
        raise ConfigError(f"{path}: battery column: {int(np.sum(battery <= 0.0))} rows at or "
                          "below 0 V among measured ones: expected a battery read every row "
                          "(or none: a column of zeros)")
    drive = config.drive
    assert drive is not None
    volts = float(drive.battery.open_circuit)
    print(f"upright: note: {path}: the battery column is 0 V (not measured: [arduino] "
          f"battery_divider = 0): taking the configured pack's {volts:.3g} V throughout; the "
          "fit's k_V, k_A and torque scale with the battery the robot really had (a divider "
          "makes it follow the pack's sag)", file=sys.stderr)
    columns["battery"] = np.full(battery.shape, volts)


def _imu(args: argparse.Namespace, config: DesignConfig, data: dict[str, Any],
         detail: Any) -> tuple[dict[str, Any], dict[str, dict[str, Any]], Any]:
    from upright.identify.imu import identify_imu
    from upright.identify.logs import IMU_CHANNELS

    if len(args.logs) != 1:
        raise ConfigError(f"imu: {len(args.logs)} logs: expected one stationary log (an Allan "
                          "deviation needs one unbroken record)")
    imu_table: dict[str, Any] = data.get("sensors", {}).get("imu", {})
    bandwidth = (args.bandwidth if args.bandwidth is not None
                 else float(imu_table.get("bandwidth", 94.0)))
    if not (math.isfinite(bandwidth) and bandwidth > 0):
        raise ConfigError(f"--bandwidth {bandwidth}: expected a number of Hz > 0")
    columns, rate = _columns(args.logs[0], ("accel_fwd", "accel_up", "gyro"))
    channels = tuple(c for c in IMU_CHANNELS if c in columns)
    y = np.column_stack([columns[c] for c in channels])
    fits = identify_imu(y, rate, bandwidth, gravity=float(config.robot.gravity),
                        channels=channels)
    detail(f"{y.shape[0]} samples at {rate:g} Hz, bandwidth {bandwidth:g} Hz")
    accel = 0.5 * (fits["accel_fwd"].density + fits["accel_up"].density)
    updates = {"sensors.imu": {"bandwidth": bandwidth,
                               "gyro_noise_density": fits["gyro"].density,
                               "accel_noise_density": accel}}
    result = {"experiment": "imu", "log": args.logs[0], "rate": rate, "bandwidth": bandwidth,
              "samples": y.shape[0],
              "channels": {name: fit.as_dict() for name, fit in fits.items()},
              "warnings": [why for fit in fits.values() for why in fit.why]}
    return result, updates, _allan_figure(fits)


def _swing(args: argparse.Namespace, config: DesignConfig, data: dict[str, Any],
           detail: Any) -> tuple[dict[str, Any], dict[str, dict[str, Any]], Any]:
    from upright.identify.swing import fit_swing, identify_swing
    from upright.plants.wheeled import WheeledRobot

    robot = config.robot
    if not isinstance(robot, WheeledRobot) or config.turning:
        raise ConfigError("swing: expected a config with a [wheeled_robot] table (the robot "
                          "hung by its axle)")
    if len(args.logs) not in (1, 2):
        raise ConfigError(f"swing: {len(args.logs)} logs: expected the bare swing, and a "
                          "second with --added-mass at --added-distance")
    loaded = len(args.logs) == 2
    if loaded and (args.added_mass is None or args.added_distance is None):
        raise ConfigError("swing: two logs need --added-mass KG and --added-distance M (the "
                          "mass clamped below the axle for the second)")
    step = _count(config)
    fits = []
    for path in args.logs:
        columns, _ = _columns(path, ("t", "gyro"))
        angle = columns.get("encoder", columns.get("encoder_left"))
        fits.append(fit_swing(columns["t"], columns["gyro"], encoder=angle, step=step,
                              name=Path(path).name))
    assert robot.wheel_inertia is not None
    turning_with = robot.wheel_inertia + robot.motors * robot.rotor_inertia
    estimates = identify_swing(
        fits[0], body_mass=robot.body_mass, turning_with=turning_with,
        loaded=fits[1] if loaded else None, added_mass=args.added_mass or 0.0,
        added_distance=args.added_distance or 0.0,
        com_height=None if loaded else robot.com_height, gravity=robot.gravity)
    detail(" ".join(f"{f.period:.4f} s" for f in fits))
    updates = {"wheeled_robot": {e.config.split(".")[1]: float(e.value) for e in estimates
                                 if e.config and e.value is not None}}
    warnings = [w for f in fits for w in f.warnings]
    warnings += [f"{e.name}: {e.why}" for e in estimates if e.value is None]
    result = {"experiment": "swing", "logs": list(args.logs),
              "parameters": {e.name: e.as_dict() for e in estimates},
              "fits": [{"period": f.period, "r2": f.r2, "rms": f.rms,
                        "gyro_scale_error": float(f.p[6])} for f in fits],
              "warnings": warnings}
    return result, updates, _figure([(f.t, f.gyro, f.model, Path(p).name, "pitch rate (rad/s)")
                                     for f, p in zip(fits, args.logs, strict=True)])


def _wheels(args: argparse.Namespace, config: DesignConfig, data: dict[str, Any],
            detail: Any) -> tuple[dict[str, Any], dict[str, dict[str, Any]], Any]:
    from upright.identify.wheels import fit_wheels

    drive = config.drive
    if drive is None:
        raise ConfigError("wheels: expected a config with [wheeled_robot] and [motor] tables "
                          "(the wheels driven by PWM)")
    if len(args.logs) != 1:
        raise ConfigError(f"wheels: {len(args.logs)} logs: expected one wheels-off log")
    columns, rate = _columns(args.logs[0], ("t", "battery"))
    _battery(columns, config, args.logs[0])
    pairs = [(d, e) for d, e in (("duty", "encoder"), ("duty_left", "encoder_left"),
                                 ("duty_right", "encoder_right"))
             if d in columns and e in columns]
    if not pairs:
        raise ConfigError(f"{args.logs[0]}: no duty and encoder columns: expected duty and "
                          "encoder, or duty_left/encoder_left and duty_right/encoder_right")
    robot = config.robot
    step = _count(config)
    if step == 0.0:
        raise ConfigError("wheels: expected a [sensors.encoder] on the motors (the fit reads "
                          "the wheels' angle)")
    latency = float(args.latency)
    if not (math.isfinite(latency) and 0.0 <= latency < 1.0 / rate):
        raise ConfigError(f"--latency {args.latency}: expected seconds, at least 0 and below "
                          f"the log's period ({1.0 / rate:g} s)")
    fits = {e: fit_wheels(columns["t"], columns[d], columns["battery"], columns[e], step=step,
                          name=e, duty_name=d, latency=latency) for d, e in pairs}
    motor = drive.motor
    beta = motor.efficiency * motor.torque_constant / motor.resistance  # N·m per V, a motor
    n = robot.motors
    mean = {name: float(np.mean(np.array([f[name].value for f in fits.values()
                                          if f[name].value is not None] or [math.nan],
                                         dtype=np.float64)))
            for name in ("kS", "kV", "kA", "deadband")}
    updates: dict[str, dict[str, Any]] = {"motor": {}, "wheeled_robot": {}}
    if math.isfinite(mean["kV"]):
        # the circuit's torque per volt β = η K / R stays the config's: K := k_V (its viscous
        # part with it, so the gear friction goes), R := η k_V / β, τ_c := β k_S
        updates["motor"].update({"preset": "custom", "torque_constant": mean["kV"],
                                 "resistance": motor.efficiency * mean["kV"] / beta,
                                 "efficiency": motor.efficiency,
                                 "rated_voltage": motor.rated_voltage})
        updates["wheeled_robot"]["gear_friction"] = 0.0
        if math.isfinite(mean["kS"]):
            updates["motor"]["friction_torque"] = beta * mean["kS"]
        if math.isfinite(mean["kA"]):
            assert robot.wheel_inertia is not None
            rotor = (n * beta * mean["kA"] - robot.wheel_inertia) / (n * robot.gear_ratio**2)
            if rotor > 0:
                updates["wheeled_robot"]["rotor_inertia"] = rotor
    if math.isfinite(mean["deadband"]):
        updates["motor"]["deadband"] = mean["deadband"]
    if motor.current_limit != math.inf:
        updates["motor"]["current_limit"] = motor.current_limit
    updates = {table: values for table, values in updates.items() if values}
    warnings = [f"{e}: {w}" for e, f in fits.items() for w in f.warnings]
    warnings += [f"{e}: {est.name}: {est.why}" for e, f in fits.items() for est in f.estimates
                 if est.value is None]
    warnings.append(f"the torques use the config's R / (η K) = {1 / beta:.4g} V per N·m: a "
                    "speed-only log cannot weigh them (the balancing log will)")
    result = {"experiment": "wheels", "logs": list(args.logs),
              "wheels": {e: {"parameters": {est.name: est.as_dict() for est in f.estimates},
                             "r2": f.r2, "rms": f.rms} for e, f in fits.items()},
              "warnings": warnings}
    return result, updates, _figure([(f.t, f.angle, f.model, e, "wheel angle (rad)")
                                     for e, f in fits.items()])


def _balance(args: argparse.Namespace, config: DesignConfig, data: dict[str, Any],
             detail: Any) -> tuple[dict[str, Any], dict[str, dict[str, Any]], Any]:
    from upright.identify.balance import fit_balance
    from upright.plants.wheeled import WheeledRobot

    drive, robot = config.drive, config.robot
    if drive is None or not isinstance(robot, WheeledRobot) or config.turning:
        raise ConfigError("balance: expected a config with [wheeled_robot] and [motor] tables "
                          "(the two-wheeled robot)")
    if len(args.logs) != 1:
        raise ConfigError(f"balance: {len(args.logs)} logs: expected one balancing log")
    columns, rate = _columns(args.logs[0], ("t", "gyro", "accel_fwd", "encoder", "duty",
                                            "battery"))
    _battery(columns, config, args.logs[0])
    assert config.scenario is not None
    if abs(rate / config.scenario.rate - 1.0) > 0.01:
        raise ConfigError(f"{args.logs[0]}: {rate:g} Hz: expected the loop's rate, "
                          f"{config.scenario.rate:g} Hz (one row a tick)")
    suite = config.sensors(default=True)
    imu = getattr(suite, "imu", None)
    step = _count(config)
    if imu is None or step == 0.0:
        raise ConfigError("balance: expected [sensors.imu] and a [sensors.encoder] on the "
                          "motors")
    sigma = (imu.gyro.sigma(imu.bandwidth), imu.accel.sigma(imu.bandwidth),
             step / math.sqrt(12.0))
    fit = fit_balance(columns["duty"], columns["battery"], columns["gyro"],
                      columns["accel_fwd"], columns["encoder"], rate=rate, robot=robot,
                      motor=drive.motor, imu_height=imu.height, sigma=sigma,
                      bandwidth=imu.bandwidth)
    detail(f"{fit.samples} ticks, whitened innovations' RMS {fit.whitened_rms:.3f}")
    updates = {"wheeled_robot": {e.config.split(".")[1]: float(e.value)
                                 for e in fit.estimates if e.config and e.value is not None}}
    result = {"experiment": "balance", "logs": list(args.logs),
              "parameters": {e.name: e.as_dict() for e in fit.estimates},
              "whitened_rms": fit.whitened_rms,
              "warnings": [*fit.warnings, *(f"{e.name}: {e.why}" for e in fit.estimates
                                           if e.value is None)]}
    t = columns["t"] - columns["t"][0]
    labels = ("pitch rate (rad/s)", "forward specific force (m/s²)", "wheel angle (rad)")
    return result, updates, _figure([
        (t, fit.measured[:, i], fit.predicted[:, i], f"{name}: data and the one-tick "
         "prediction", label) for i, (name, label) in enumerate(zip(
             ("gyro", "accel_fwd", "encoder"), labels, strict=True))])


def _allan_figure(fits: dict[str, Any]) -> Any:
    """Each axis's overlapping Allan deviation against the fitted N²/τ + K²τ/3."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for name, fit in fits.items():
        ax = axes[0 if name.startswith("gyro") else 1]
        line = ax.loglog(fit.taus, fit.adev, ".", ms=5, label=f"{name}")[0]
        K = fit.K or 0.0
        model = np.sqrt(fit.N**2 / fit.taus + K**2 * fit.taus / 3.0)
        ax.loglog(fit.taus, model, "-", lw=1, color=line.get_color())
    for ax, unit in zip(axes, ("rad/s", "m/s²"), strict=True):
        ax.set_xlabel("cluster time τ (s)")
        ax.set_ylabel(f"Allan deviation ({unit})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(title="dots: data, lines: fit")
    fig.tight_layout()
    return fig


def _count(config: DesignConfig) -> float:
    """One encoder count (rad at the wheel), 0 without a motor encoder."""
    suite = config.sensors(default=True)
    encoder = getattr(suite, "encoder", None)
    if encoder is None or encoder.mount != "motor":
        return 0.0
    return float(encoder.radians_per_count)


def _figure(panels: list[tuple[Any, Any, Any, str, str]]) -> Any:
    """Data against the model, one panel a log, with the residual below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(panels), figsize=(6.5 * len(panels), 5.5), squeeze=False,
                             sharex="col", gridspec_kw={"height_ratios": [3, 1]})
    for (t, data, model, name, label), top, bottom in zip(panels, axes[0], axes[1],
                                                          strict=True):
        top.plot(t, data, ".", ms=2, color="0.3", label="data")
        top.plot(t, model, "-", lw=1, color="tab:red", label="model")
        top.set_title(name)
        top.set_ylabel(label)
        top.legend(loc="upper right")
        bottom.plot(t, np.asarray(data) - np.asarray(model), lw=0.6, color="tab:blue")
        bottom.set_ylabel("residual")
        bottom.set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def _print(result: dict[str, Any]) -> None:
    from rich.table import Table

    console = Console()
    if result["experiment"] == "imu":
        _print_imu(result, console)
    else:
        groups = ({"": result["parameters"]} if "parameters" in result else
                  {name: wheel["parameters"] for name, wheel in result["wheels"].items()})
        for group, parameters in groups.items():
            table = Table(title=f"upright identify {result['experiment']} {group}".rstrip(),
                          title_justify="left")
            for column in ("parameter", "value [95%]", "config key"):
                table.add_column(column)
            for name, e in parameters.items():
                table.add_row(name, _interval(e), e["config"] or "")
            console.print(table)
    for warning in result["warnings"]:
        console.print(f"  {warning}")
    for key in ("out", "plot"):
        if result.get(key):
            console.print(f"  wrote {result[key]}")


def _interval(e: dict[str, Any]) -> str:
    if e["value"] is None:
        bound = "" if e["ci"] is None else f" (≤ {e['ci'][1]:.4g})"
        return f"not identified{bound}"
    return f"{e['value']:.4g} [{e['ci'][0]:.4g}, {e['ci'][1]:.4g}] {e['unit']}".rstrip()


def _print_imu(result: dict[str, Any], console: Console) -> None:
    from rich.table import Table

    table = Table(title=f"upright identify imu — {result['log']} ({result['samples']} samples "
                        f"at {result['rate']:g} Hz, DLPF {result['bandwidth']:g} Hz)",
                  title_justify="left")
    for column in ("channel", "noise density [95%]", "bias walk K [95%]", "bias [95%]",
                   "bias instability"):
        table.add_column(column, justify="left" if column == "channel" else "right")
    for name, fit in result["channels"].items():
        unit = (("rad/s/√Hz", "rad/s/√s", "rad/s") if name.startswith("gyro") else
                ("m/s²/√Hz", "m/s²/√s", "m/s²"))
        walk = ("not identifiable" if fit["K"] is None else
                f"{fit['K']:.3g} [{fit['K_ci'][0]:.3g}, {fit['K_ci'][1]:.3g}] {unit[1]}")
        instability = ("—" if fit["instability"] is None else
                       f"{fit['instability']:.3g} {unit[2]} at {fit['instability_tau']:.3g} s")
        table.add_row(name, f"{fit['density']:.3g} [{fit['density_ci'][0]:.3g}, "
                            f"{fit['density_ci'][1]:.3g}] {unit[0]}", walk,
                      f"{fit['bias']:.3g} [{fit['bias_ci'][0]:.3g}, {fit['bias_ci'][1]:.3g}] "
                      f"{unit[2]}", instability)
    console.print(table)
