"""Plots of runs: tilt, base position and force over time, with the limit and the pushes.

Headless (matplotlib's Agg backend); one PNG per call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from upright.errors import ConfigError
from upright.sim.results import SimResult

__all__ = ["plot"]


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
    fig, (ax_t, ax_x, ax_u) = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    for run in runs:
        line, = ax_t.plot(run.t, [math.degrees(v) for v in run.x[:, 2]], label=run.label)
        ax_x.plot(run.t, run.x[:, 0], color=line.get_color())
        ax_u.plot(run.t, run.u[:, 0], color=line.get_color())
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
    for ax in (ax_t, ax_x, ax_u):
        ax.grid(True, alpha=0.3)
    ax_t.legend(loc="upper right")
    fig.suptitle(title or "upright: " + ", ".join(run.label for run in runs))
    # fixed margins that fit the labels of this layout (tight_layout drew the figure twice:
    # a fifth of a command's plotting time)
    fig.subplots_adjust(left=0.085, right=0.985, bottom=0.07, top=0.94, hspace=0.1)
    path = Path(path)
    try:
        fig.savefig(path, dpi=110)
    except OSError as error:
        raise ConfigError(f"{path}: cannot write: {error.strerror or error}") from None
    finally:
        plt.close(fig)
    return path
