"""How every figure upright writes is saved: closed after saving (pyplot keeps every open
figure), and checked for what makes a figure hard to read — text smaller than
:data:`MIN_FONT_PT`, text or a legend drawn over other text, a legend over an image's cells.
What was found goes into the PNG's own text chunks (``upright:min-font-pt``,
``upright:overlaps``), so a test can check each figure at the size a page shows it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from upright.errors import ConfigError

__all__ = ["MIN_FONT_PT", "legibility", "save_figure"]

MIN_FONT_PT = 9.0
"""The smallest text a figure draws (points at the figure's own size)."""


def legibility(fig: Any) -> tuple[float, list[str]]:
    """(the smallest font size drawn, in points; the overlaps found, each named)."""
    from matplotlib.image import AxesImage
    from matplotlib.legend import Legend
    from matplotlib.text import Text

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legends = [legend for legend in fig.findobj(Legend) if legend.get_visible()]
    in_legend = {id(t) for legend in legends for t in legend.get_texts()}
    if any(legend.get_title().get_text() for legend in legends):
        in_legend |= {id(legend.get_title()) for legend in legends}
    hidden = _unshown_tick_labels(fig, renderer)
    drawn = [t for t in fig.findobj(Text)
             if t.get_visible() and t.get_text().strip() and id(t) not in hidden]
    texts = [t for t in drawn if id(t) not in in_legend]
    sizes = [t.get_fontsize() for t in drawn]
    boxes = [(f"text {t.get_text()!r}", t.get_window_extent(renderer)) for t in texts]
    boxes += [(f"legend {[x.get_text() for x in legend.get_texts()]}",
               legend.get_window_extent(renderer)) for legend in legends]
    found = []
    for a in range(len(boxes)):
        for b in range(a + 1, len(boxes)):
            (name_a, box_a), (name_b, box_b) = boxes[a], boxes[b]
            if _overlap(box_a, box_b) > 1.0:  # more than a pixel's width of each other
                found.append(f"{name_a} over {name_b}")
    for legend in legends:
        box = legend.get_window_extent(renderer)
        for ax in fig.axes:
            if any(isinstance(c, AxesImage) or type(c).__name__ == "QuadMesh"
                   for c in ax.get_children()) and _overlap(box, ax.get_window_extent(
                       renderer)) > 1.0:
                found.append(f"legend over the cells of {ax.get_title() or 'a map'!r}")
    return (min(sizes) if sizes else MIN_FONT_PT), found


def _unshown_tick_labels(fig: Any, renderer: Any) -> set[int]:
    """The tick labels matplotlib keeps for ticks outside an axis' view, which it does not
    draw (their text is set all the same)."""
    hidden: set[int] = set()
    for ax in fig.axes:
        box = ax.get_window_extent(renderer)
        for axis, low, high, across in ((ax.xaxis, box.x0, box.x1, False),
                                        (ax.yaxis, box.y0, box.y1, True)):
            for label in axis.get_ticklabels(which="both"):
                extent = label.get_window_extent(renderer)
                at = (extent.y0 + extent.y1) / 2 if across else (extent.x0 + extent.x1) / 2
                if not low - 1.0 <= at <= high + 1.0:
                    hidden.add(id(label))
    return hidden


def _overlap(a: Any, b: Any) -> float:
    """The smaller side of the intersection of two boxes (pixels; 0 when apart)."""
    width = min(a.x1, b.x1) - max(a.x0, b.x0)
    height = min(a.y1, b.y1) - max(a.y0, b.y0)
    return max(0.0, min(width, height))


def save_figure(fig: Any, path: Path, dpi: int = 100) -> Path:
    """Save ``fig`` as ``path`` (its legibility in the PNG's metadata) and close it."""
    import matplotlib.pyplot as plt

    try:
        metadata = None
        if Path(path).suffix.lower() == ".png":
            smallest, overlaps = legibility(fig)
            metadata = {"upright:min-font-pt": f"{smallest:g}",
                        "upright:overlaps": "; ".join(overlaps) or "none"}
        fig.savefig(path, dpi=dpi, metadata=metadata)
    except OSError as error:
        raise ConfigError(f"{path}: cannot write: {error.strerror or error}") from None
    finally:
        plt.close(fig)
    return Path(path)
