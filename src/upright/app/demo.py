"""``upright demo``: the seed come alive — design, simulate the full stack, explain, animate.

Writes to a folder: ``report.md`` and a self-contained ``report.html`` (figures embedded),
``response.png``, ``alternatives.png``, ``estimate.png``, ``poles.png``, ``tradeoff.png``,
``robot.gif`` (and ``robot.mp4`` when an encoder is installed), ``run.csv``, ``run.npz`` and
``metrics.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from upright._json import dumps as strict_json
from upright._outputs import staged
from upright.app.demo_report import FULL_STACK, demo_pages, report_pages
from upright.app.report import design_report
from upright.config.build import CONTROLLERS, DesignConfig, load_config, parse_config
from upright.control.design import lqr, place
from upright.errors import ConfigError
from upright.sim.metrics import metrics
from upright.sim.results import SimResult

__all__ = ["DemoResult", "run_demo"]

SEED_DEMO: dict[str, Any] = {"sensors": {"imu": {}, "encoder": {}}}
HOBBY_DEMO: dict[str, Any] = {
    "wheeled_robot": {}, "battery": {"charge": 0.8}, "safety": {}, "lqr": {"R": 100.0},
    "sensors": {"imu": {"height": 0.12},
                "encoder": {"counts_per_rev": 48, "gear_ratio": 46.85, "wheel_radius": 0.04}},
    "estimator": {"force_sigma": 0.02},
    "disturbance": [{"kind": "push", "time": 5.0, "impulse": 0.3}],
}


def _course_config() -> dict[str, Any]:
    """The hobby robot that turns, on its motors, sensors and EKF, told to drive a 1 m square
    at 0.3 m/s (four straights, four 90° turns on the spot), then given 4 s to come to rest."""
    from upright.runtime.commands import ScriptCommands

    square = ScriptCommands.square(side=1.0, speed=0.3)
    rows = [{"time": float(t), "speed": float(v), "yaw_rate": float(w)}
            for t, v, w in square.table[1:]]
    return {**{k: v for k, v in HOBBY_DEMO.items() if k not in ("lqr", "disturbance")},
            "wheeled_robot": {"track_width": 0.16, "gear_friction": 1e-3},
            "scenario": {"duration": math.ceil(square.duration) + 4.0, "substeps": 5,
                         "x0": [0.0] * 6},
            "disturbance": [], "command": rows}


@dataclass(frozen=True)
class Course:
    """What the demo's course did: the run, and how far from its start it came back."""

    run: SimResult
    miss: float  # m: the true pose's distance from the start at the end
    heading_miss: float  # rad: the true heading's from the start's (wrapped)
    odometry_miss: float  # m: the largest distance between the estimated and the true pose

    def sentence(self) -> str:
        """The course in words, from its numbers."""
        return (f"The robot that turns drove a 1 m square at 0.3 m/s through its sensors, EKF, "
                f"PWM and motors and {'fell' if self.run.fell else 'stayed up'}: it came back "
                f"within {100 * self.miss:.1f} cm and {math.degrees(self.heading_miss):.2f}° of "
                f"where it started, and its odometry knew where it was within "
                f"{100 * self.odometry_miss:.1f} cm all the way round.")


def drive_course(config: DesignConfig, folder: Path, *, fps: float = 5.0) -> tuple[Course,
                                                                                      list[Path]]:
    """Drive the config's ``[[command]]`` course (a robot that turns) with the LQR and its
    full stack; write ``course.png`` (from above and over time) and ``course.gif`` (side and
    top views, ``fps`` frames a simulated second: 5 keeps a 30 s course to 150 frames, which
    take longer to draw than the course to simulate) into ``folder``."""
    from upright.app.animation import animate
    from upright.app.viz import plot

    run = config.run("lqr", label="course")
    pose_hat = run.diagnostics.get("pose_hat")
    truth = run.pose[::round(len(run.t) / max(len(run.tk), 1))][:len(run.tk)]
    odometry = (float(np.hypot(*(pose_hat[1:] - truth[1:len(pose_hat)]).T).max())
                if pose_hat is not None and len(pose_hat) > 1 else math.nan)
    course = Course(run=run, miss=float(np.hypot(*run.pose[-1])),
                    heading_miss=abs(math.remainder(float(run.x[-1, 4]), 2 * math.pi)),
                    odometry_miss=odometry)
    files = [plot(run, folder / "course.png", title="The course: a 1 m square at 0.3 m/s"),
             animate(run, folder / "course.gif", fps=fps)]
    return course, files


@dataclass(frozen=True)
class DemoResult:
    """What the demo wrote and the numbers of its summary table."""

    files: list[Path]
    summary: dict[str, dict[str, Any]]
    command: str = "force"  # what the runs' command is: "force" (N) or PWM "duty"


def run_demo(out: str | Path, robot: Literal["seed", "hobby"] = "seed",
             progress: Any = None, *, config: str | Path | DesignConfig | None = None
             ) -> DemoResult:
    """Run the demo into folder ``out``; ``progress(message)`` is told each step.

    ``config`` (a TOML file, or one loaded) replaces the built-in ``robot``; without a
    ``[sensors]`` table the full-stack run uses an MPU-6050 and a wheel encoder."""
    if robot not in ("seed", "hobby"):
        raise ConfigError(f"--robot {robot!r}: expected 'seed' or 'hobby'")
    document: dict[str, Any] | None = None  # the TOML document, for the robustness section
    if isinstance(config, DesignConfig):
        setup, name = config, "configured"
    elif config is not None:
        setup = load_config(config)
        name = Path(config).stem
        import tomllib

        document = tomllib.loads(Path(config).read_text(encoding="utf-8"))
    else:
        document = SEED_DEMO if robot == "seed" else HOBBY_DEMO
        setup = demo_config(robot)
        name = robot
    say = progress or (lambda message: None)
    course = (parse_config(_course_config(), source="hobby course")
              if config is None and robot == "hobby" else None)
    ahead = None
    if config is None and not setup.turning:
        from upright.sim._stack import stack_cached

        if not stack_cached(setup.robot, setup.controller("lqr"), setup.actuator):
            from upright.app.ahead import Ahead  # a cold cache: the kernel compiled beside

            ahead = Ahead.start(robot)
            if ahead is not None:  # the EKF's model, compiled here while the helper compiles
                from upright.estimate._ekf_kinds import kernels  # the step's other parts

                kernels(int(setup.robot.kernel_kind))
                ahead.tell("models")
    try:
        with staged(out) as stage:
            result = _demo(setup, name, stage.path, say, course, document, ahead)
    finally:
        if ahead is not None:
            ahead.stop()
    return replace(result, files=[stage.final(f) for f in result.files])


def demo_config(robot: str) -> DesignConfig:
    """The built-in demo's config of ``robot`` ("seed" or "hobby")."""
    return parse_config(SEED_DEMO if robot == "seed" else HOBBY_DEMO, source=f"{robot} demo")


def _demo(config: DesignConfig, robot: str, folder: Path, say: Any,
          course_config: DesignConfig | None = None,
          document: dict[str, Any] | None = None, ahead: Any = None) -> DemoResult:
    if config.turning:  # a config of the robot that turns: its course is the demo
        course_config = config
    course = None
    if course_config is not None:
        say("driving the course (sensors + EKF + LQR + PWM + two motors)")
        course, course_files = drive_course(course_config, folder)
        if config.turning:
            return _course_only(config, robot, folder, course, course_files)
    say("designing the LQR")
    report = design_report(config.robot, config.Q, config.R, drive=config.drive)
    say("simulating the alternatives (PID, cascade PID, pole placement)")
    # ideal sensing on the Python engine (the same bits; 8 runs in 0.6 s): the demo compiles
    # no batch loop it would run for 0.1 s
    alternatives = [config.run(name, sensed=False, engine="python") for name in CONTROLLERS]
    say("measuring the Q/R trade-off")
    tradeoff = _tradeoff(config)
    say("drawing the figures")
    from upright.app.viz import plot

    # the figures of the ideal runs first: on a cold cache, while the helper compiles the EKF
    ideal = [plot(alternatives, folder / "alternatives.png",
                  title="LQR and its alternatives (ideal sensing, the same limits)"),
             _pole_figure(config, folder / "poles.png"),
             _tradeoff_figure(tradeoff, folder / "tradeoff.png")]
    say("simulating the full stack (IMU + encoder + EKF + LQR + actuator)")
    if ahead is not None:  # a cold cache: the run on the Python engine (the same bits) with
        ahead.wait("python")  # the EKF's step the helper compiled
    full = config.run("lqr", estimator="ekf", engine="auto" if ahead is None else "python")
    files = [full.to_csv(folder / "run.csv"), full.save(folder / "run.npz"),
             plot(full, folder / "response.png",
                  title=f"The full stack on the {robot} robot: what the robot did"),
             ideal[0], _estimate_figure(full, folder / "estimate.png"), *ideal[1:]]
    say("animating the robot")
    from upright.app.animation import animate, mp4_available

    videos = [folder / "robot.gif"] + ([folder / "robot.mp4"] if mp4_available() else [])
    animate(full, videos)
    files += videos
    rows = {FULL_STACK: metrics(full, config.Q, config.R).as_dict()}
    for run in alternatives:
        rows[f"{run.label} (ideal sensing)"] = metrics(run, config.Q, config.R).as_dict()
    metrics_path = folder / "metrics.json"
    files.append(metrics_path)
    if course is not None:
        rows["course (robot that turns, full stack)"] = metrics(course.run).as_dict()
        files += course_files
    metrics_path.write_text(strict_json(rows, indent=2) + "\n")
    extra: list[str] = []
    if document is not None:
        from upright.app.robustness import robustness_section

        if ahead is not None:
            say("compiling the full-stack loop for the Monte Carlo (once, in a second process)")
            ahead.wait("compiled")

        extra, figures, numbers = robustness_section(document, config, folder, say)
        robust_path = folder / "robustness.json"
        robust_path.write_text(strict_json(numbers, indent=2) + "\n")
        files += [*figures, robust_path]
    say("writing the report")
    runs = dict(zip(rows, [full, *alternatives], strict=False))  # the course: its own section
    files += demo_pages(folder, robot, report, full, rows, runs, tradeoff, course, extra)
    return DemoResult(files=files, summary=rows, command=full.meta["input"])


def _course_only(config: DesignConfig, robot: str, folder: Path, course: Course,
                 files: list[Path]) -> DemoResult:
    """The demo of a config of the robot that turns: its course, its numbers, a report."""
    row = metrics(course.run).as_dict()
    rows = {"course (LQR + EKF)": row}
    written = [course.run.to_csv(folder / "run.csv"), course.run.save(folder / "run.npz"),
               *files]
    (folder / "metrics.json").write_text(strict_json(rows, indent=2) + "\n")
    lines = [f"# upright demo — the {robot} robot", "", f"- {course.sentence()}", "",
             "## The course", "", "![The course from above](course.png)", "",
             "![The robot driving it](course.gif)", ""]
    written += [folder / "metrics.json", *report_pages(folder, lines)]
    return DemoResult(files=written, summary=rows, command=course.run.meta["input"])


def _tradeoff(config: DesignConfig) -> list[tuple[float, float | None, float]]:
    from upright.control.controllers import StateFeedback
    from upright.sim import simulate

    rows = []
    for scale in (0.1, 1.0, 10.0, 100.0):
        # simulated without motors (no actuator): designed on the same plant, the robot's own
        gain = StateFeedback.from_design(lqr(config.robot.linearize(), config.Q * scale,
                                             config.R))
        run = simulate(config.robot, gain, x0=[0, 0, 0.1, 0], duration=10.0, engine="python")
        m = metrics(run)
        rows.append((scale, m.position_settling_time, m.peak_force))
    return rows


def _figure() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(fig: Any, ax: Any, title: str, path: Path) -> Path:
    """Grid, legend, title, save, close: how every demo figure ends."""
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    from upright.app.figures import save_figure

    return save_figure(fig, path, dpi=100)


def _estimate_figure(run: SimResult, path: Path) -> Path:
    plt = _figure()
    fig, ax = plt.subplots(figsize=(9, 4))
    measured = np.degrees(np.arctan2(run.y[:, 0], run.y[:, 1]))
    ax.plot(run.tk, measured, ".", markersize=2, color="grey",
            label="measured: atan2(a_fwd, a_up)")
    ax.plot(run.tk, np.degrees(run.diagnostics["x_true"][:, 2]), linewidth=2, label="true θ")
    ax.plot(run.tk, np.degrees(run.x_hat[:, 2]), "--", label="EKF estimate")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tilt (deg)")
    return _finish(fig, ax, "What the sensors see and what the filter makes of it", path)


def _pole_figure(config: DesignConfig, path: Path) -> Path:
    plt = _figure()
    model = config.model
    open_loop = np.linalg.eigvals(model.A)
    closed = lqr(model, config.Q, config.R).poles
    poles = (config.tables.place.poles if config.tables else [])
    placed = place(model, [complex(p[0], p[1]) if isinstance(p, list) else complex(p)
                           for p in poles]).poles
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.axvline(0, color="black", linewidth=1)
    ax.axhline(0, color="black", linewidth=0.5)
    ax.plot(open_loop.real, open_loop.imag, "x", markersize=10, label="open loop (A)")
    ax.plot(closed.real, closed.imag, "o", label="LQR (A − BK)")
    ax.plot(placed.real, placed.imag, "s", fillstyle="none", label="pole placement")
    ax.set_xlabel("Re λ (1/s)")
    ax.set_ylabel("Im λ (rad/s)")
    return _finish(fig, ax, "Eigenvalues: right of the axis grows, left decays", path)


def _tradeoff_figure(rows: list[tuple[float, float | None, float]], path: Path) -> Path:
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6, 4))
    settle = [math.nan if s is None else s for _, s, _ in rows]
    peak = [p for _, _, p in rows]
    ax.plot(peak, settle, "o-")
    for (scale, _, _), px, sy in zip(rows, peak, settle, strict=True):
        ax.annotate(f"Q/R × {scale:g}", (px, sy), textcoords="offset points", xytext=(5, 5))
    ax.set_xlabel("peak command from a 0.1 rad tilt")
    ax.set_ylabel("base settles in (s)")
    return _finish(fig, ax, "Large Q/R: fast and aggressive; small: gentle and slow", path)
