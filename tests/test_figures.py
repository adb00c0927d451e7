"""The figure checks of issue 25 (a legend over a map's cells, text drawn over text, text too
small), on figures made to have each fault and on the fixed ones; and the animation's titles
inside its frames."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from PIL import Image

from upright.app.figures import legibility, save_figure


def _map(legend_inside: bool) -> object:
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.pcolormesh(np.arange(5), np.arange(4), np.random.default_rng(0).random((4, 5)),
                  shading="nearest")
    ax.plot([1, 2], [1, 2], "x", label="fell")
    ax.set_title("a map")
    if legend_inside:
        ax.legend(loc="upper right")
    else:
        ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), frameon=False)
    return fig


def test_a_legend_over_a_maps_cells_is_found_and_one_above_it_is_not() -> None:
    inside, outside = _map(True), _map(False)
    assert any("legend over the cells" in f for f in legibility(inside)[1])
    assert legibility(outside)[1] == []
    plt.close("all")


def test_text_over_text_and_small_text_are_found(tmp_path: Path) -> None:
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.text(0.5, 0.5, "one label", fontsize=10)
    ax.text(0.52, 0.5, "another", fontsize=7)
    smallest, found = legibility(fig)
    assert smallest == 7 and any("'one label' over text 'another'" in f for f in found)
    path = save_figure(fig, tmp_path / "crowded.png")  # the findings travel with the PNG
    with Image.open(path) as image:
        info = image.info
    assert info["upright:min-font-pt"] == "7" and "one label" in info["upright:overlaps"]
    assert not plt.get_fignums()  # saved and closed
    clean, _ = plt.subplots(figsize=(4, 3))
    clean.axes[0].plot([0, 1], [0, 1], label="a line")
    clean.axes[0].legend()
    with Image.open(save_figure(clean, tmp_path / "clean.png")) as image:
        assert image.info["upright:overlaps"] == "none"


def test_the_turning_robots_animation_keeps_its_titles_inside_the_frame(tmp_path: Path) -> None:
    # issue 25: course.gif clipped its view from above's title (laid out before it had one)
    from upright import Saturation, simulate
    from upright.app.animation import animate
    from upright.control.drive import DriveController
    from upright.presets import HOBBY_TURNING
    from upright.runtime.commands import ScriptCommands

    square = ScriptCommands.square(side=1.0, speed=0.3)
    run = simulate(HOBBY_TURNING, DriveController(HOBBY_TURNING), x0=[0] * 6, duration=16.0,
                   substeps=5, actuator=Saturation(0.5), reference=square, record="ticks")
    gif = animate([run], tmp_path / "course.gif", fps=4.0)
    with Image.open(gif) as image:
        image.seek(image.n_frames - 1)
        frame = np.asarray(image.convert("L"))
    assert frame[:3].min() > 200  # nothing drawn at the top edge: no title cut there
    ink = np.nonzero(frame.min(axis=1) < 100)[0]
    assert ink[0] > 3  # the first dark row (the titles' text) lies inside the frame
