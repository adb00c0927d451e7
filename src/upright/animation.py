"""Animations of a run: the base, the wheel, the body, the pushes, the force and a time readout,
with the estimated pose as a ghost. Headless (Agg); frame k shows simulated time k/fps."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from upright._checks import FloatArray
from upright.errors import ConfigError, ParameterError
from upright.results import SimResult

__all__ = ["FORMATS", "animate", "frame_times", "mp4_available"]


def frame_times(run: SimResult | Sequence[SimResult], fps: float) -> FloatArray:
    """The simulated instants of the frames: 0, 1/fps, …, duration·fps frames in all (the
    longest run's duration, for several runs side by side)."""
    runs = [run] if isinstance(run, SimResult) else list(run)
    duration = max(float(r.t[-1]) for r in runs)
    count = max(1, math.floor(duration * fps + 1e-9))
    return np.arange(count, dtype=np.float64) / fps


FORMATS = (".gif", ".mp4")


def animate(run: SimResult | Sequence[SimResult], path: str | Path, *, fps: float = 25.0,
            dpi: int = 80) -> Path:
    """Write ``run`` (or several runs, side by side) as an animated GIF or, for a ``.mp4``
    path, an H.264 video (the encoder that ``imageio-ffmpeg`` ships). Frame k shows
    simulated time k/fps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [run] if isinstance(run, SimResult) else list(run)
    if not runs or any(r.is_batch for r in runs):
        raise ValueError("animate() takes one or more single runs")
    if not fps > 0 or not math.isfinite(fps):
        raise ParameterError("fps", fps, "a number > 0 (frames per second)")
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise ParameterError("out", str(path), "a file ending in .gif or .mp4")
    times = frame_times(runs, fps)
    panels = [_Panel(r, times) for r in runs]
    # 4 in × 80 dpi per panel and 3.4 in tall: pixel sizes that are multiples of 16 (for H.264)
    fig, axes = plt.subplots(1, len(runs), figsize=(4.0 * len(runs) + 2.0 * (len(runs) == 1),
                                                    3.4), dpi=dpi, squeeze=False)
    frames = []
    for k, t in enumerate(times):
        for panel, ax in zip(panels, axes[0], strict=True):
            panel.draw(ax, k, t, title=len(runs) > 1)
        fig.canvas.draw()
        canvas: Any = fig.canvas  # the Agg canvas, which has buffer_rgba
        frames.append(np.asarray(canvas.buffer_rgba())[:, :, :3].copy())
    plt.close(fig)
    try:
        if path.suffix.lower() == ".mp4":
            _write_mp4(frames, path, fps)
        else:
            from PIL import Image

            images = [Image.fromarray(frame) for frame in frames]
            images[0].save(path, save_all=True, append_images=images[1:],
                           duration=round(1000 / fps), loop=0)
    except OSError as error:
        raise ConfigError(f"{path}: cannot write: {error.strerror or error}") from None
    return path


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
    """One run drawn in one axes: its trajectory sampled at the frame times."""

    def __init__(self, run: SimResult, times: FloatArray) -> None:
        self.label = run.label
        self.x = np.interp(times, run.t, run.x[:, 0])
        self.theta = np.interp(times, run.t, run.x[:, 2])
        self.force = np.interp(times, run.t, run.u[:, 0])
        self.ghost = None
        if run.x_hat.size and run.tk.size:
            self.ghost = np.interp(times, run.tk, run.x_hat[:, 2])
        params = run.meta.get("robot", {})
        self.l = float(params.get("com_height", 0.15))
        self.r = float(params.get("wheel_radius", 0.25 * self.l))
        self.limit = float(run.meta.get("force_limit") or max(1e-9, np.abs(run.u).max()))
        self.pushes = [d["time"] for d in run.meta.get("disturbances", [])
                       if d["kind"] == "push"]

    def draw(self, ax: Any, k: int, t: float, *, title: bool) -> None:
        from matplotlib.patches import Circle

        l, r, base, theta = self.l, self.r, self.x[k], self.theta[k]
        half = 3.0 * l  # the view follows the base; ground marks show that it moves
        ax.clear()
        ax.set_xlim(base - half, base + half)
        ax.set_ylim(-r - 0.3 * l, 2.3 * l)
        ax.set_aspect("equal")
        ax.axhline(-r, color="black", linewidth=1)
        step = 10 ** math.floor(math.log10(half))  # a ground mark every 10^n m
        for mark in np.arange(math.floor((base - half) / step), math.ceil((base + half) / step)):
            ax.plot([mark * step] * 2, [-r, -r - 0.1 * l], color="gray", linewidth=1)
        ax.add_patch(Circle((base, 0.0), r, fill=False, color="dimgray", linewidth=2))
        top = (base - 2 * l * math.sin(theta), 2 * l * math.cos(theta))
        if self.ghost is not None:
            g = (base - 2 * l * math.sin(self.ghost[k]), 2 * l * math.cos(self.ghost[k]))
            ax.plot([base, g[0]], [0, g[1]], color="tab:orange", alpha=0.35, linewidth=6)
        ax.plot([base, top[0]], [0, top[1]], color="tab:blue", linewidth=6,
                solid_capstyle="round")
        ax.annotate("", xy=(base + 0.6 * l * self.force[k] / self.limit, -0.1 * l),
                    xytext=(base, -0.1 * l),
                    arrowprops={"arrowstyle": "->", "color": "tab:green", "linewidth": 2})
        for when in self.pushes:
            if 0.0 <= t - when < 0.2:
                mid = (base - l * math.sin(theta), l * math.cos(theta))
                ax.annotate("push", xy=mid, xytext=(mid[0] - 0.8 * l, mid[1]), color="tab:red",
                            arrowprops={"arrowstyle": "->", "color": "tab:red", "linewidth": 2})
        head = f"{self.label}\n" if title else ""
        ax.set_title(f"{head}t = {t:5.2f} s   θ = {math.degrees(theta):+6.1f}°", fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
