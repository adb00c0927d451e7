"""Animations of a run: the base, the wheel, the body, the pushes, the force and a time readout,
with the estimated pose as a ghost; for the robot that turns, beside it the view from above
(its path so far, the commanded path dashed, the axle, wheels and heading). Headless (Agg);
frame k shows simulated time k/fps."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from upright._checks import FloatArray
from upright.errors import ConfigError, ParameterError
from upright.sim.results import SimResult

__all__ = ["FORMATS", "animate", "frame_times", "mp4_available"]


def frame_times(run: SimResult | Sequence[SimResult], fps: float) -> FloatArray:
    """The simulated instants of the frames: 0, 1/fps, …, duration·fps frames in all (the
    longest run's duration, for several runs side by side)."""
    runs = [run] if isinstance(run, SimResult) else list(run)
    duration = max(float(r.t[-1]) for r in runs)
    count = max(1, math.floor(duration * fps + 1e-9))
    return np.arange(count, dtype=np.float64) / fps


FORMATS = (".gif", ".mp4")


def animate(run: SimResult | Sequence[SimResult], path: str | Path | Sequence[str | Path], *,
            fps: float = 25.0, dpi: int = 80,
            progress: Callable[[str], None] | None = None) -> Path:
    """Write ``run`` (or several runs, side by side) as an animated GIF or, for a ``.mp4``
    path, an H.264 video (the encoder that ``imageio-ffmpeg`` ships). Frame k shows
    simulated time k/fps. Several paths (a GIF and an MP4) get the same frames, drawn once;
    the first path is returned. ``progress`` is told how far it is (a sentence, every 25
    frames and at each file)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [run] if isinstance(run, SimResult) else list(run)
    if not runs or any(r.is_batch for r in runs):
        raise ValueError("animate() takes one or more single runs")
    if not fps > 0 or not math.isfinite(fps):
        raise ParameterError("fps", fps, "a number > 0 (frames per second)")
    paths = [Path(path)] if isinstance(path, (str, Path)) else [Path(p) for p in path]
    for target in paths:
        if target.suffix.lower() not in FORMATS:
            raise ParameterError("out", str(target), "a file ending in .gif or .mp4")
    times = frame_times(runs, fps)
    # 4 in × 80 dpi per panel (6 in alone) and 3.4 in tall: pixel sizes that are multiples of
    # 16, as H.264 wants
    top = len(runs) == 1 and runs[0].pose.size > 0  # the robot that turns: seen from above too
    panels: list[_Panel | _TopPanel]
    if top:
        fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.4), dpi=dpi, squeeze=False)
        panels = [_Panel(runs[0], times, axes[0, 0], title=False),
                  _TopPanel(runs[0], times, axes[0, 1])]
    else:
        fig, axes = plt.subplots(1, len(runs), figsize=(4.0 * len(runs) + 2.0 * (len(runs) == 1),
                                                        3.4), dpi=dpi, squeeze=False)
        panels = [_Panel(r, times, ax, title=len(runs) > 1) for r, ax in zip(runs, axes[0],
                                                                              strict=True)]
    for panel in panels:  # the first frame's titles and limits, for the layout to fit
        panel.draw(0, float(times[0]))
    fig.tight_layout()
    frames = []
    canvas: Any = fig.canvas  # the Agg canvas, which has buffer_rgba
    # blitting: what does not move (axes, ticks, ground, commanded path) is drawn once, and
    # each frame only the moving artists over it (the whole figure a frame took 3× as long)
    for panel in panels:
        panel.draw(0, float(times[0]))  # the views' limits, which fix each box's shape
        for artist in panel.artists:
            artist.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    for k, t in enumerate(times):
        if progress is not None and k % 25 == 0:
            progress(f"drawing frame {k + 1} of {len(times)}")
        canvas.restore_region(background)
        for panel in panels:
            panel.draw(k, t)
            for artist in panel.artists:
                panel.ax.draw_artist(artist)
        frames.append(np.asarray(canvas.buffer_rgba())[:, :, :3].copy())
    plt.close(fig)
    for target in paths:
        if progress is not None:
            progress(f"writing {target.name}")
        try:
            if target.suffix.lower() == ".mp4":
                _write_mp4(frames, target, fps)
            else:
                from PIL import Image

                images = [Image.fromarray(frame) for frame in frames]
                images[0].save(target, save_all=True, append_images=images[1:],
                               duration=round(1000 / fps), loop=0)
        except OSError as error:
            raise ConfigError(f"{target}: cannot write: {error.strerror or error}") from None
    return paths[0]


def mp4_available() -> bool:
    """Whether an MP4 encoder (``imageio-ffmpeg``'s ffmpeg) is installed."""
    try:
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        return False
    return True


def _write_mp4(frames: list[Any], path: Path, fps: float) -> None:
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ConfigError(f"{path}: MP4 needs an encoder: pip install imageio-ffmpeg "
                          "(or write a .gif)") from None
    height, width = frames[0].shape[:2]
    if path.parent and not path.parent.is_dir():
        raise OSError(2, "no such folder", str(path.parent))
    writer = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps, quality=7,
                                         macro_block_size=16, ffmpeg_log_level="error")
    writer.send(None)
    for frame in frames:
        writer.send(np.ascontiguousarray(frame))
    writer.close()


class _Panel:
    """One run drawn in one axes: its artists made once, moved to each frame's pose (the view
    follows the base; ground marks every 10^n m show that it moves)."""

    def __init__(self, run: SimResult, times: FloatArray, ax: Any, *, title: bool) -> None:
        from matplotlib.collections import LineCollection
        from matplotlib.patches import Circle, FancyArrowPatch

        self.ax = ax
        self.label = f"{run.label}\n" if title else ""
        self.x = np.interp(times, run.t, run.x[:, 0])
        self.theta = np.interp(times, run.t, run.x[:, 2])
        self.force = np.interp(times, run.t, run.u.mean(axis=1))  # two wheels: their mean
        self.ghost = None
        if run.x_hat.size and run.tk.size:
            self.ghost = np.interp(times, run.tk, run.x_hat[:, 2])
        params = run.meta.get("robot", {})
        self.l = float(params.get("com_height", 0.15))
        self.r = float(params.get("wheel_radius", 0.25 * self.l))
        self.limit = float(run.meta.get("force_limit") or max(1e-9, np.abs(run.u).max()))
        self.pushes = [d["time"] for d in run.meta.get("disturbances", [])
                       if d["kind"] == "push"]
        l, r = self.l, self.r
        self.half = 3.0 * l
        ax.set_ylim(-r - 0.3 * l, 2.3 * l)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.axhline(-r, color="black", linewidth=1)
        self.marks = LineCollection([], colors="gray", linewidths=1)
        ax.add_collection(self.marks)
        self.wheel = Circle((0.0, 0.0), r, fill=False, color="dimgray", linewidth=2)
        ax.add_patch(self.wheel)
        self.ghost_line = ax.plot([], [], color="tab:orange", alpha=0.35, linewidth=6)[0]
        self.body = ax.plot([], [], color="tab:blue", linewidth=6, solid_capstyle="round")[0]
        self.arrow = FancyArrowPatch((0, 0), (0, 0), arrowstyle="->", color="tab:green",
                                     linewidth=2, mutation_scale=12)
        ax.add_patch(self.arrow)
        self.push = ax.annotate("push", xy=(0, 0), xytext=(0, 0), color="tab:red",
                                arrowprops={"arrowstyle": "->", "color": "tab:red",
                                            "linewidth": 2})
        self.title = ax.set_title("", fontsize=10)
        self.artists = [self.marks, self.wheel, self.ghost_line, self.body, self.arrow,
                        self.push, self.title]

    def draw(self, k: int, t: float) -> None:
        l, base, theta = self.l, float(self.x[k]), float(self.theta[k])
        half = self.half
        self.ax.set_xlim(base - half, base + half)
        step = 10 ** math.floor(math.log10(half))
        ground = -self.r
        self.marks.set_segments([[(m * step, ground), (m * step, ground - 0.1 * l)] for m in
                                 range(math.floor((base - half) / step),
                                       math.ceil((base + half) / step) + 1)])
        self.wheel.set_center((base, 0.0))
        top = (base - 2 * l * math.sin(theta), 2 * l * math.cos(theta))
        self.body.set_data([base, top[0]], [0, top[1]])
        if self.ghost is not None:
            g = float(self.ghost[k])
            self.ghost_line.set_data([base, base - 2 * l * math.sin(g)], [0, 2 * l * math.cos(g)])
        self.arrow.set_positions((base, -0.1 * l),
                                 (base + 0.6 * l * float(self.force[k]) / self.limit, -0.1 * l))
        pushed = any(0.0 <= t - when < 0.2 for when in self.pushes)
        self.push.set_visible(pushed)
        if pushed:
            mid = (base - l * math.sin(theta), l * math.cos(theta))
            self.push.xy = mid
            self.push.set_position((mid[0] - 0.8 * l, mid[1]))
        self.title.set_text(f"{self.label}t = {t:5.2f} s   θ = {math.degrees(theta):+6.1f}°")


class _TopPanel:
    """The turning robot from above: the path driven so far, the commanded path (dashed), and
    the robot as its axle, two wheels and a heading arrow, at each frame's pose."""

    def __init__(self, run: SimResult, times: FloatArray, ax: Any) -> None:
        from upright.app.viz import commanded_path

        self.ax = ax
        self.X = np.interp(times, run.t, run.pose[:, 0])
        self.Y = np.interp(times, run.t, run.pose[:, 1])
        self.psi = np.interp(times, run.t, run.x[:, 4])
        params = run.meta.get("robot", {})
        self.b = 0.5 * float(params.get("track_width", 0.16))
        self.r = float(params.get("wheel_radius", 0.04))
        if run.r.shape[0] and run.r.shape[1] == 2:
            path = commanded_path(run.r, run.dt)
            ax.plot(path[:, 0], path[:, 1], "--", color="gray", linewidth=1)
        else:
            path = run.pose
        both = np.vstack([run.pose, path])
        margin = 3.0 * self.b
        ax.set_xlim(float(both[:, 0].min()) - margin, float(both[:, 0].max()) + margin)
        ax.set_ylim(float(both[:, 1].min()) - margin, float(both[:, 1].max()) + margin)
        ax.set_aspect("equal", adjustable="box")
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
        self.trail = ax.plot([], [], color="tab:blue", linewidth=1.5)[0]
        self.axle = ax.plot([], [], color="dimgray", linewidth=2)[0]
        self.wheels = ax.plot([], [], color="black", linewidth=4, solid_capstyle="butt")[0]
        self.heading = ax.plot([], [], color="tab:green", linewidth=2)[0]
        self.title = ax.set_title("", fontsize=10)
        self.artists = [self.trail, self.axle, self.wheels, self.heading, self.title]

    def draw(self, k: int, t: float) -> None:
        X, Y, psi, b, r = float(self.X[k]), float(self.Y[k]), float(self.psi[k]), self.b, self.r
        c, s = math.cos(psi), math.sin(psi)
        self.trail.set_data(self.X[:k + 1], self.Y[:k + 1])
        left, right = (X - b * s, Y + b * c), (X + b * s, Y - b * c)
        self.axle.set_data([left[0], right[0]], [left[1], right[1]])
        xs, ys = [], []
        for wx, wy in (left, right):  # each wheel a segment 2r long along the heading
            xs += [wx - r * c, wx + r * c, math.nan]
            ys += [wy - r * s, wy + r * s, math.nan]
        self.wheels.set_data(xs, ys)
        self.heading.set_data([X, X + 2.0 * b * c], [Y, Y + 2.0 * b * s])
        self.title.set_text(f"from above: ψ = {math.degrees(psi):+6.0f}°")
