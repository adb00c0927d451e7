"""Plots of runs: tilt, base position and force over time, with the limit and the pushes; for
the turning robot, its path seen from above, commanded against driven.

Headless (matplotlib's Agg backend); one PNG per call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from upright._checks import FloatArray
from upright.app.figures import save_figure
from upright.errors import ConfigError
from upright.sim.results import SimResult

__all__ = ["commanded_path", "plot"]


def commanded_path(commands: FloatArray, dt: float) -> FloatArray:
    """The floor path (X, Y) the commands alone would drive from the origin facing +X: each
    period's (speed, yaw rate), held over dt, an arc of radius v/ω (a line when ω = 0),
    integrated exactly. Shape (N + 1, 2)."""
    r = np.asarray(commands, dtype=np.float64).reshape(-1, 2)
    v, w = r[:, 0], r[:, 1]
    psi = np.concatenate([[0.0], np.cumsum(w * dt)])
    a, b = psi[:-1], psi[1:]
    turning = np.abs(w * dt) > 1e-9
    safe = np.where(turning, w, 1.0)
    dX = np.where(turning, v / safe * (np.sin(b) - np.sin(a)), v * dt * np.cos(a))
    dY = np.where(turning, v / safe * (np.cos(a) - np.cos(b)), v * dt * np.sin(a))
    return np.column_stack([np.concatenate([[0.0], np.cumsum(dX)]),
                            np.concatenate([[0.0], np.cumsum(dY)])])


def plot(results: SimResult | Sequence[SimResult], path: str | Path, *,
         title: str | None = None) -> Path:
    """Tilt (degrees), base position (m) and force (N) of one or several runs, to a PNG.

    Each run is labelled with its ``label`` (the controller's name); the actuator's force limit
    is drawn dashed, pushes as vertical lines and constant forces as shaded spans; a fall is
    marked with a cross.
    """
    runs = [results] if isinstance(results, SimResult) else list(results)
    if not runs or any(run.is_batch for run in runs):
        raise ValueError("plot() takes one or more single runs")
    if any(run.pose.size for run in runs):
        return _drive_plot(runs, Path(path), title)
    fig, (ax_t, ax_x, ax_u) = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    chattered = False
    for run in runs:
        line, = ax_t.plot(run.t, [math.degrees(v) for v in run.x[:, 2]], label=run.label)
        ax_x.plot(run.t, run.x[:, 0], color=line.get_color())
        mean = _chatter_mean(run.t, run.u[:, 0])
        if mean is None:
            ax_u.plot(run.t, run.u[:, 0], color=line.get_color())
        else:  # a command that flips sign tick after tick draws a solid band: its mean too
            chattered = True
            ax_u.plot(run.t, run.u[:, 0], color=line.get_color(), alpha=0.25, linewidth=0.6)
            ax_u.plot(run.t, mean, color=line.get_color(), linewidth=1.6)
        if run.fell and run.fell_at is not None:
            ax_t.plot([run.fell_at], [math.degrees(run.x[-1, 2])], "x", color=line.get_color(),
                      markersize=10)
    limits = {float(run.meta["force_limit"]) for run in runs if run.meta.get("force_limit")}
    for limit in limits:
        for sign in (1, -1):
            ax_u.axhline(sign * float(limit), color="grey", linestyle="--", linewidth=1)
    for d in runs[0].meta.get("disturbances", []):
        for ax in (ax_t, ax_x, ax_u):
            if d["kind"] == "push":
                ax.axvline(d["time"], color="tab:red", alpha=0.5, linewidth=1)
            elif d["kind"] == "force":
                ax.axvspan(d["start"], d["end"], color="tab:red", alpha=0.12)
    ax_t.set_ylabel("tilt θ (deg)")
    ax_x.set_ylabel("base position x (m)")
    duty = all(run.meta.get("input") == "duty" for run in runs)
    ax_u.set_ylabel("PWM duty (−1…1)" if duty else "force F (N)")
    ax_u.set_xlabel("time (s)")
    if chattered:
        ax_u.text(0.01, 0.9, "faint: every tick (it flips sign at rest); bold: its "
                  f"{CHATTER_MEAN_S * 1e3:g} ms mean", transform=ax_u.transAxes, fontsize=9,
                  va="top", bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.85})
    for ax in (ax_t, ax_x, ax_u):
        ax.grid(True, alpha=0.3)
    ax_t.legend(loc="upper right")
    fig.suptitle(title or "upright: " + ", ".join(run.label for run in runs))
    # fixed margins that fit the labels of this layout (tight_layout drew the figure twice:
    # a fifth of a command's plotting time)
    fig.subplots_adjust(left=0.085, right=0.985, bottom=0.07, top=0.94, hspace=0.1)
    return save_figure(fig, Path(path), dpi=110)


CHATTER_MEAN_S = 0.05
"""The window (s) of the mean drawn over a command that chatters."""
CHATTER_FLIPS_HZ = 20.0
"""Sign flips a second above which a command chatters (a 200 Hz loop's at rest: ~100)."""


def _chatter_mean(t: Any, u: Any) -> Any:
    """The command's running mean over :data:`CHATTER_MEAN_S` when it flips sign more than
    :data:`CHATTER_FLIPS_HZ` times a second (a friction or deadband compensation at rest),
    else None."""
    u = np.asarray(u, dtype=float)
    finite = np.isfinite(u)
    if u.size < 20 or not finite.all():
        return None
    flips = np.count_nonzero(np.sign(u[1:]) * np.sign(u[:-1]) < 0)
    span = float(t[-1] - t[0])
    if not span > 0 or flips / span <= CHATTER_FLIPS_HZ:
        return None
    step = float(t[1] - t[0])
    window = max(1, round(CHATTER_MEAN_S / step)) if step > 0 else 1
    kernel = np.ones(window) / window
    return np.convolve(u, kernel, mode="same")


def _drive_plot(runs: list[SimResult], path: Path, title: str | None) -> Path:
    """The turning robot: its path from above (driven; what the commands alone would drive,
    dashed; the estimator's dead-reckoned pose, dotted, when it kept one), and speed, yaw rate
    and tilt over time (commanded dashed)."""
    if not all(run.pose.size for run in runs):
        raise ConfigError("plot: runs of the turning robot and of another plant cannot share "
                          "a figure")
    fig = plt.figure(figsize=(12, 7))
    ax_p = fig.add_axes((0.06, 0.08, 0.44, 0.84))
    ax_v = fig.add_axes((0.58, 0.69, 0.4, 0.23))
    ax_w = fig.add_axes((0.58, 0.385, 0.4, 0.23), sharex=ax_v)
    ax_t = fig.add_axes((0.58, 0.08, 0.4, 0.23), sharex=ax_v)
    for run in runs:
        line, = ax_p.plot(run.pose[:, 0], run.pose[:, 1], label=f"{run.label}: driven")
        color = line.get_color()
        ax_v.plot(run.t, run.x[:, 1], color=color)
        ax_w.plot(run.t, run.x[:, 5], color=color)
        ax_t.plot(run.t, np.degrees(run.x[:, 2]), color=color)
        if run.r.shape[0] and run.r.shape[1] == 2:
            path_cmd = commanded_path(run.r, run.dt)
            ax_p.plot(path_cmd[:, 0], path_cmd[:, 1], "--", color=color, alpha=0.6,
                      label=f"{run.label}: commanded")
            ax_v.step(run.tk, run.r[:, 0], "--", where="post", color=color, alpha=0.6)
            ax_w.step(run.tk, run.r[:, 1], "--", where="post", color=color, alpha=0.6)
        estimated = run.diagnostics.get("pose_hat")
        if estimated is not None and len(estimated) > 1:  # at t_1 … (t_0's is x0's)
            ax_p.plot(estimated[1:, 0], estimated[1:, 1], ":", color=color, linewidth=2,
                      label=f"{run.label}: estimated (odometry)")
        ax_p.plot(*run.pose[0], "o", color=color)
        ax_p.plot(*run.pose[-1], "s", color=color)
    ax_p.set_aspect("equal", adjustable="datalim")
    ax_p.set_xlabel("X (m)")
    ax_p.set_ylabel("Y (m)")
    ax_p.set_title("seen from above (o start, ■ end)")
    ax_p.legend(loc="best", fontsize=9)
    ax_v.set_ylabel("speed (m/s)")
    ax_w.set_ylabel("yaw rate (rad/s)")
    ax_t.set_ylabel("tilt θ (deg)")
    ax_t.set_xlabel("time (s)")
    for ax in (ax_p, ax_v, ax_w, ax_t):
        ax.grid(True, alpha=0.3)
    fig.suptitle(title or "upright: " + ", ".join(run.label for run in runs))
    return save_figure(fig, path, dpi=110)

