"""The demo's robustness section: the loop's margins (LQR against LQG), the survival of the
design under ±10% on the robot's parameters (a Monte Carlo through the full stack), the
largest push it survives and its region of attraction — computed in this process, without
the cluster extra."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from upright.config.build import DesignConfig

__all__ = ["SAMPLES", "robustness_section"]

SAMPLES = 200
"""The demo's Monte Carlo samples."""
SPREAD = 0.1
"""± this fraction, uniform, on each uncertain parameter."""


def _uncertain(data: dict[str, Any]) -> list[str]:
    if "wheeled_robot" in data:
        return ["wheeled_robot.body_mass", "wheeled_robot.com_height",
                "wheeled_robot.wheel_radius", "battery.voltage"]
    return ["robot.base_mass", "robot.body_mass", "robot.com_height"]


def robustness_section(data: dict[str, Any], config: DesignConfig, folder: Path,
                       say: Any) -> tuple[list[str], list[Path], dict[str, Any]]:
    """The report's lines, the figures written and the numbers (for metrics.json)."""
    from upright.app.figures import save_figure
    from upright.app.robust import grid_figure, survival_figure
    from upright.robust import maps
    from upright.robust.loops import loop_margins
    from upright.robust.monte_carlo import Study, run_sample, summarize

    say("the margins of the loop (LQR, sampled, through the EKF)")
    rows = loop_margins(config, ("ekf",))
    assert config.scenario is not None
    pushes = [d.start for d in config.scenario.disturbances]
    duration = min(config.scenario.duration, (max(pushes) + 2.0) if pushes else 5.0)
    keys = _uncertain(data)
    document = {**data, "robust": {
        "samples": SAMPLES, "duration": duration, "estimator": "ekf", "chunk": SAMPLES,
        **{key: {"dist": "uniform", "rel_range": SPREAD} for key in keys}}}
    study = Study.from_data(document, source="the demo's robot")
    say(f"Monte Carlo: {SAMPLES} robots within ±{100 * SPREAD:g}% (full stack)")
    samples = [run_sample(study, i)[0] for i in range(SAMPLES)]
    columns = {name: np.asarray([row[name] for row in samples]) for name in samples[0]}
    summary = summarize(columns, study)
    figure = folder / "survival.png"
    save_figure(survival_figure(columns, summary, study), figure, dpi=100)
    files = [figure]
    say("the largest push and the region of attraction")
    push = maps.largest_push(study) if pushes else None
    grid = maps.region_of_attraction(study, points=9)
    roa = folder / "attraction.png"
    save_figure(grid_figure(grid, "roa"), roa, dpi=100)
    files.append(roa)
    lines = ["## How close to falling", ""]
    lines += [
        "| loop, broken at the plant's input | gain down | gain up | phase (°) | delay (ms) | "
        "delay (periods) | disk α |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        def show(value: Any, digits: int = 3) -> str:
            return "∞" if value is None else f"{value:.{digits}g}"

        delay = row["delay_s"]
        lines.append(f"| {row['name']} | {show(row['gain_down'])} | {show(row['gain_up'])} | "
                     f"{show(row['phase_deg'])} | {show(None if delay is None else 1e3 * delay)}"
                     f" | {'—' if row['delay_periods'] is None else show(row['delay_periods'])}"
                     f" | {show(row['disk_alpha'])} |")
    lqr, lqg = rows[0], rows[-1]
    motors = ", the PWM mapper and the motors' back-EMF" if config.drive else ""
    lines += ["", f"- The continuous LQR keeps its textbook margins (gain down to "
              f"{lqr['gain_down']:.3g}, phase {lqr['phase_deg']:.3g}°); the loop the robot "
              f"runs — sampled at {config.scenario.rate:g} Hz, through the EKF"
              f"{motors} — keeps "
              f"gain {lqg['gain_down']:.3g}–{_inf(lqg['gain_up'])}, phase "
              f"{lqg['phase_deg']:.3g}° and {lqg['delay_periods']:.3g} periods of delay "
              "(LQG has no guaranteed margins: these are the ones it has)."]
    low, high = summary["survival_ci95"]
    lines.append(f"- Under ±{100 * SPREAD:g}% on {', '.join(keys)}: {summary['survived']} of "
                 f"{summary['valid']} robots stayed up ({100 * summary['survival']:.1f}%, 95% "
                 f"interval {100 * low:.1f}–{100 * high:.1f}%); the parameter that matters "
                 f"most is {summary['sensitivity'][0]['parameter']}.")
    lines += ["", "![Survival under ±10% parameters](survival.png)", ""]
    if push is not None:
        configured = config.scenario.disturbances[0]
        lines.append(f"- The nominal robot survives a push of up to {push:.3g} N·s at "
                     f"{configured.start:g} s (the scenario's is "
                     f"{getattr(configured, 'impulse', math.nan):g} N·s).")
    lines.append(f"- From rest, it recovers from {100 * float(np.mean(grid.survived)):.0f}% of "
                 f"the initial tilts and tilt rates on the grid of ±40° × ±200°/s.")
    lines += ["", "![The region of attraction](attraction.png)", ""]
    numbers = {"margins": rows, "monte_carlo": summary, "largest_push": push,
               "region_of_attraction": grid.as_dict()}
    return lines, files, numbers


def _inf(value: float | None) -> str:
    return "∞" if value is None else f"{value:.3g}"
