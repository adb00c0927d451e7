"""``upright demo``: the seed come alive — design, simulate the full stack, explain, animate.

Writes to a folder: ``report.md`` and a self-contained ``report.html`` (figures embedded),
``response.png``, ``alternatives.png``, ``estimate.png``, ``poles.png``, ``tradeoff.png``,
``robot.gif`` (and ``robot.mp4`` when an encoder is installed), ``run.csv``, ``run.npz`` and
``metrics.json``.
"""

from __future__ import annotations

import base64
import html
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from upright._json import dumps as strict_json
from upright._outputs import staged
from upright.app.report import design_report
from upright.config.build import CONTROLLERS, DesignConfig, load_config, parse_config
from upright.control.design import lqr, place
from upright.errors import ConfigError
from upright.sim.metrics import VERDICTS, metrics
from upright.sim.results import SimResult

__all__ = ["DemoResult", "run_demo"]

FULL_STACK = "full stack (LQR + EKF)"
"""The report's name for the run through the sensors and the EKF."""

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
        from upright.sim._compiled import stack_cached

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
    files += _reports(folder, robot, report, full, rows, runs, tradeoff, course, extra)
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
    written += [folder / "metrics.json", *_pages(folder, lines)]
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


FIGURES = (("response.png", "The full stack: tilt, position and command over time"),
           ("estimate.png", "True, measured and estimated tilt"),
           ("alternatives.png", "LQR against PID, cascade PID and pole placement"),
           ("poles.png", "Open- and closed-loop eigenvalues"),
           ("tradeoff.png", "The Q/R trade-off"))


def _reports(folder: Path, robot: str, report: Any, full: SimResult,
             rows: dict[str, dict[str, Any]], runs: dict[str, SimResult],
             tradeoff: list[tuple[float, float | None, float]],
             course: Course | None = None, extra: list[str] | None = None) -> list[Path]:
    data = report.to_json()
    K = np.round(np.asarray(data["lqr"]["K"])[0], 3).tolist()
    poles = ", ".join(f"{re:.3g}{im:+.3g}i" if im else f"{re:.3g}"
                      for re, im in data["lqr"]["closed_loop_eigenvalues"])
    open_poles = ", ".join(f"{re:.3g}" for re, _ in data["open_loop"]["eigenvalues"])
    m = rows[FULL_STACK]
    alternatives = [name for name in rows if name.endswith("(ideal sensing)")]
    up = [name for name in alternatives if rows[name]["verdict"] == "up"]
    others = len(alternatives)
    pushes = [d for d in full.meta.get("disturbances", []) if d["kind"] == "push"]
    through = (" through a push of " + ", ".join(f"{d['impulse']:g} N·s at {d['time']:g} s"
                                                 for d in pushes) if pushes else "")
    verdict = ("stayed up" if m["verdict"] == "up" else
               "fell" if m["fell"] else f"stayed up but {m['verdict']}")
    lines = [
        f"# upright demo — the {robot} robot",
        "",
        f"> upright designed an LQR for the {robot} robot and ran the whole loop a robot runs "
        f"— its sensors' models, the EKF, the controller, the {_limit_words(full)}, the "
        f"nonlinear plant — for {full.t[-1]:g} s{through}: it {verdict} ({full.reason}), "
        f"tilting at most {math.degrees(m['peak_tilt']):.1f}°. {len(up)} of {others} "
        "controllers stayed up with ideal sensing. Below: the design, each figure with what "
        "it shows, then how close to falling the robot is.",
        "",
        f"- Open-loop eigenvalues: {open_poles} (1/s): upright is unstable.",
        f"- Controllability rank: {data['controllability']['rank']} of 4.",
        f"- LQR gain K = {K}; closed-loop eigenvalues {poles}.",
        f"- Full stack run: {full.reason}; peak tilt {math.degrees(m['peak_tilt']):.2f}°, "
        f"tilt estimation RMS {math.degrees(m['estimation_rms'][2]):.3f}°.",
        "",
        f"| run | verdict | peak tilt (deg) | peak \\|x\\| (m) | peak command "
        f"({'PWM duty' if full.meta['input'] == 'duty' else 'N'}) | settles in (s) |",
        "|---|---|---|---|---|---|",
    ]
    for name, row in rows.items():
        settle = "—" if row["settling_time"] is None else f"{row['settling_time']:.2f}"
        lines.append(f"| {name} | {row['verdict']} | "
                     f"{math.degrees(row['peak_tilt']):.2f} | {row['peak_position']:.3f} | "
                     f"{row['peak_force']:.3f} | {settle} |")
    lines.append("")
    lines += [f"- {sentence}" for sentence in run_sentences(runs, rows)]
    lines.append("")
    said = figure_sentences(full, rows, runs, report, tradeoff)
    for name, caption in FIGURES:
        lines += [f"## {caption}", "", f"- {said[name]}", "", f"![{caption}]({name})", ""]
    lines += ["## The robot", "", "- The full-stack run as the robot moved (the estimated pose "
              "faint behind the true one).", "", "![the robot](robot.gif)", ""]
    if course is not None:
        lines += ["## Driving: a 1 m square", "", f"- {course.sentence()}", "",
                  "![The course from above](course.png)", "",
                  "![The robot driving it](course.gif)", ""]
    return _pages(folder, lines + (extra or []))


STYLE = """
body{font:16px/1.5 system-ui,-apple-system,"Segoe UI",sans-serif;color:#1d2430;
  max-width:64em;margin:0 auto;padding:1.5em 1.25em 4em;background:#fff}
h1{font-size:1.9em;margin:.2em 0 .4em;border-bottom:3px solid #2b6cb0;padding-bottom:.2em}
h2{font-size:1.3em;margin:1.8em 0 .5em;color:#2b4a73;border-bottom:1px solid #d5dde8}
p{margin:.45em 0}
p.summary{font-size:1.08em;background:#f2f6fb;border-left:4px solid #2b6cb0;
  padding:.7em 1em;margin:1em 0 1.4em}
table{border-collapse:collapse;margin:.8em 0 1em;font-size:.95em}
th{background:#e8eef6;text-align:left;font-weight:600}
td,th{border:1px solid #c9d3df;padding:3px 8px}
td.num{text-align:right;font-variant-numeric:tabular-nums}
tr.failed td{background:#fdecec}
figure{margin:1em 0 1.6em}
figure img{display:block;max-width:100%;height:auto;border:1px solid #e3e8ef}
figcaption{font-size:.95em;color:#3c4858;margin-top:.4em}
figcaption b{color:#1d2430}
"""
"""The report's stylesheet (self-contained: no font or file to fetch)."""



def _limit_words(run: SimResult) -> str:
    """What stands between the command and the plant, as the run's metadata says."""
    if run.meta.get("input") == "duty":
        return "PWM duty into DC motors on a battery"
    return "force limit"


def _pages(folder: Path, lines: list[str]) -> list[Path]:
    """report.md from ``lines``, and report.html with every figure embedded: a heading's
    first sentence and the figures under it become those figures' caption; a line starting
    "> " is the opening summary; a table's first row is its header; rows whose verdict is
    not "up" are marked."""
    markdown = folder / "report.md"
    markdown.write_text("\n".join(lines))
    body: list[str] = []
    heading = sentence = None  # the sentence just before a figure is its caption
    header_next = True
    for line in lines:
        if line.startswith("![") and "](" in line:
            caption, name = line[2:].split("](")
            name = name.rstrip(")")
            kind = "gif" if name.endswith(".gif") else "png"
            encoded = base64.b64encode((folder / name).read_bytes()).decode()
            said = ""
            if sentence is not None and body and body[-1] == f"<p>{sentence}</p>":
                body.pop()  # the sentence is the caption now
                said = sentence
            title = html.escape(caption) if caption != heading else ""
            text = f"<b>{title}.</b> {said}".strip() if title else said
            body.append(f'<figure><img alt="{html.escape(caption)}" '
                        f'src="data:image/{kind};base64,{encoded}">'
                        + (f"<figcaption>{text}</figcaption>" if text else "") + "</figure>")
            sentence = None
        elif line.startswith("## "):
            heading, sentence = line[3:], None
            body.append(f"<h2>{html.escape(heading)}</h2>")
        elif line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("> "):
            body.append(f'<p class="summary">{html.escape(line[2:])}</p>')
        elif line.startswith("|"):
            if set(line) <= set("|-"):
                continue
            cells = [html.escape(c) for c in table_cells(line)]
            if header_next:
                body.append("<tr>" + "".join(f"<th>{c}</th>" for c in cells) + "</tr>")
            else:
                failed = len(cells) > 1 and cells[1] in set(VERDICTS) - {"up"}
                body.append(("<tr class='failed'>" if failed else "<tr>") + "".join(
                    f"<td class='num'>{c}</td>" if _numeric(c) else f"<td>{c}</td>"
                    for c in cells) + "</tr>")
            header_next = False
            continue
        elif line.startswith("- "):
            sentence = html.escape(line[2:])
            body.append(f"<p>{sentence}</p>")
        elif line.strip():
            sentence = None
        header_next = True
    page = ("<!doctype html><html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width,initial-scale=1'>"
            f"<title>upright demo</title><style>{STYLE}</style></head>"
            "<body>" + "\n".join(_tables(body)) + "</body></html>")
    page_path = folder / "report.html"
    page_path.write_text(page)
    return [markdown, page_path]


def _numeric(cell: str) -> bool:
    try:
        float(cell.replace("∞", "inf").replace("—", "nan"))
    except ValueError:
        return False
    return True


def table_cells(line: str) -> list[str]:
    """The cells of a Markdown table row: split at the pipes that are not escaped (``\\|``),
    each stripped and unescaped."""
    inner = line.strip().removeprefix("|").removesuffix("|")
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", inner)]


def figure_sentences(full: SimResult, rows: dict[str, dict[str, Any]],
                     runs: dict[str, SimResult], report: Any,
                     tradeoff: list[tuple[float, float | None, float]]) -> dict[str, str]:
    """A sentence a figure, computed from the runs and the design it shows."""
    m = rows[FULL_STACK]
    tilt = np.degrees(np.abs(full.x[:, 2]))
    peak_at = float(full.t[int(np.argmax(tilt))])
    pushes = [d["time"] for d in full.meta.get("disturbances", []) if d["kind"] == "push"]
    pushed = f" (pushed at {', '.join(f'{t:g}' for t in pushes)} s)" if pushes else ""
    response = (f"The robot{pushed} tilted at most {tilt.max():.1f}° (at t = {peak_at:.2f} s) "
                f"and {'fell' if m['fell'] else 'stayed up'}: {full.reason}.")
    rms, peak = (np.degrees(m["estimation_rms"][2]), np.degrees(m["estimation_peak"][2])) \
        if m["estimation_rms"] is not None else (math.nan, math.nan)
    estimate = (f"The EKF's tilt followed the true tilt within {rms:.3f}° RMS ({peak:.3f}° at "
                "worst); the accelerometer's own angle is the noisy trace.")
    shown = {name: run for name, run in runs.items() if run is not full}  # the figure's
    stayed = [name for name in shown if rows[name]["verdict"] == "up"]
    failed = [s for s in run_sentences(shown, rows) if ": stayed up" not in s]
    alternatives = (f"{len(stayed)} of {len(shown)} runs stayed up and settled"
                    + (f"; {' '.join(failed)}" if failed else "."))
    opened = report.analysis.eigenvalues
    closed = report.design.poles
    poles = (f"Upright is unstable (an open-loop pole at +{float(max(opened.real)):.3g} 1/s); "
             f"the LQR moves every pole to the left half-plane, the slowest to "
             f"{float(max(closed.real)):.3g} 1/s.")
    return {"response.png": response, "estimate.png": estimate,
            "alternatives.png": alternatives, "poles.png": poles,
            "tradeoff.png": tradeoff_sentence(report.robot, tradeoff)}


def tradeoff_sentence(robot: Any, tradeoff: list[tuple[float, float | None, float]]) -> str:
    """The Q/R trade-off figure's sentence. It is designed and run on the robot's own model:
    the command is a cart's force (N) or a wheeled robot's wheel torque (N·m; it said N)."""
    scales = [row[0] for row in tradeoff]
    forces = [row[2] for row in tradeoff]
    what, unit = ("torque", "N·m") if hasattr(robot, "wheel_radius") else ("force", "N")
    return (f"Weighting the state {scales[0]:g}× to {scales[-1]:g}× more against the {what} "
            f"takes the peak {what} from {forces[0]:.3g} to {forces[-1]:.3g} {unit} from a "
            f"0.1 rad tilt: a faster return costs {what}.")


def run_sentences(runs: dict[str, SimResult], rows: dict[str, dict[str, Any]]) -> list[str]:
    """What the table's runs did, in words computed from each run: who stayed up, and for
    a run that did not, when and how it fell and how much of the time its command was at the
    actuator's limit."""
    from upright.sim.metrics import clipping_sentence

    sentences = []
    for name, run in runs.items():
        row = rows[name]
        verdict = row.get("verdict", "up")
        clipped = clipping_sentence(run)
        also = "" if clipped is None else f"; {clipped}"  # one sentence a run, all it did
        if run.status == "completed" and verdict == "up":
            sentences.append(f"{name}: stayed up ({run.reason}){also}.")
            continue
        if run.status == "completed":  # up, but not well: say how
            what = {"drifted": f"drifted {row['peak_position']:.2f} m away",
                    "chatter": "chattered between the actuator's limits",
                    "limit cycle": "kept rocking (a limit cycle)"}.get(verdict, verdict)
            sentences.append(f"{name}: did not fall but {what} ({run.reason}){also}.")
            continue
        at_limit = row.get("saturated_fraction") or 0.0
        why = (f"; its command was at the actuator's limit {100 * at_limit:.0f}% of the time"
               if at_limit > 0.05 else "")
        sentences.append(f"{name}: did not stay up — {run.reason}{why}{also}.")
    return sentences


def _tables(body: list[str]) -> list[str]:
    """Wrap runs of <tr> rows in a <table>."""
    out: list[str] = []
    for item in body:
        if item.startswith("<tr") and (not out or not out[-1].endswith("</tr>")):
            out.append("<table>")
        if not item.startswith("<tr") and out and out[-1].endswith("</tr>"):
            out.append("</table>")
        out.append(item)
    if out and out[-1].endswith("</tr>"):
        out.append("</table>")
    return out
