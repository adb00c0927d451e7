"""The studio's plots as ECharts options (plain dicts, no browser): the poles, the response,
the loop's Bode and Nyquist curves with its margins and the requirement marked, and the live
view's scrolling plots. Design B is drawn in colour, a pinned A in grey dashes beneath it."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["bode", "live_pose", "live_series", "nyquist", "poles", "response"]

B_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")
A_COLOUR = "#9e9e9e"
GRID = {"left": 55, "right": 50, "top": 30, "bottom": 35}


def _line(name: str, xs: list[Any], ys: list[Any], colour: str, *, dashed: bool = False,
          axis: int = 0, grid: int | None = None) -> dict[str, Any]:
    series: dict[str, Any] = {
        "name": name, "type": "line", "showSymbol": False, "animation": False,
        "data": [[x, y] for x, y in zip(xs, ys, strict=True)], "yAxisIndex": axis,
        "lineStyle": {"color": colour, "width": 1.5, "type": "dashed" if dashed else "solid"},
        "itemStyle": {"color": colour}}
    if grid is not None:
        series["xAxisIndex"] = grid
        series["yAxisIndex"] = grid
    return series


def _circle(n: int = 181) -> list[list[float]]:
    return [[math.cos(2 * math.pi * k / (n - 1)), math.sin(2 * math.pi * k / (n - 1))]
            for k in range(n)]


def _z(pole: list[float], dt: float) -> list[float]:
    """An s-plane pole as the sampled loop's z = e^{s dt}."""
    re, im = pole
    r = math.exp(re * dt)
    return [r * math.cos(im * dt), r * math.sin(im * dt)]


def poles(b: dict[str, Any], a: dict[str, Any] | None = None) -> dict[str, Any]:
    """The z-plane: the loop's closed-loop poles (×) and the open-loop plant's (○, its
    continuous poles mapped by e^{s dt}), inside the unit circle."""
    series: list[dict[str, Any]] = [
        {"name": "unit circle", "type": "line", "data": _circle(), "showSymbol": False,
         "lineStyle": {"color": "#bbb", "width": 1}, "animation": False, "silent": True}]
    for view, colour, tag in ((a, A_COLOUR, "A"), (b, B_COLOURS[0], "B")):
        if view is None:
            continue
        series.append({"name": f"{tag} closed loop", "type": "scatter", "symbol": "path://"
                       "M0,0L10,10M10,0L0,10", "symbolSize": 9, "animation": False,
                       "itemStyle": {"borderColor": colour, "borderWidth": 2, "color": colour},
                       "data": view["closed_poles"]})
        series.append({"name": f"{tag} open loop", "type": "scatter", "symbol": "circle",
                       "symbolSize": 8, "animation": False,
                       "itemStyle": {"color": "transparent", "borderColor": colour,
                                     "borderWidth": 1.5},
                       "data": [_z(p, view["dt"]) for p in view["open_poles"]]})
    return {"animation": False, "grid": GRID, "tooltip": {"trigger": "item"},
            "legend": {"top": 0, "textStyle": {"fontSize": 10}},
            "xAxis": {"type": "value", "min": -1.2, "max": 1.4, "name": "Re z"},
            "yAxis": {"type": "value", "min": -1.2, "max": 1.2, "name": "Im z"},
            "series": series}


def _marks(view: dict[str, Any]) -> list[list[float]]:
    t, sat, u = view["response"]["t"], view["response"]["saturated"], view["response"]["u"]
    return [[t[i], u[i]] for i in range(len(t)) if sat[i]]


def response(b: dict[str, Any], a: dict[str, Any] | None = None) -> dict[str, Any]:
    """Tilt (deg) and position (m) through the scenario's push, the command on the right axis,
    the instants it was saturated marked."""
    series: list[dict[str, Any]] = []
    for view, dashed, tag in ((a, True, "A"), (b, False, "B")):
        if view is None:
            continue
        r = view["response"]
        colours = (A_COLOUR,) * 3 if dashed else B_COLOURS[:3]
        series.append(_line(f"{tag} tilt (deg)", r["t"], r["tilt_deg"], colours[0],
                            dashed=dashed))
        series.append(_line(f"{tag} position (cm)", r["t"],
                            [None if v is None else 100 * v for v in r["x"]], colours[1],
                            dashed=dashed))
        unit = "duty" if view["run"]["input"] == "duty" else "N"
        series.append(_line(f"{tag} command ({unit})", r["t"], r["u"], colours[2],
                            dashed=dashed, axis=1))
        series.append({"name": f"{tag} saturated", "type": "scatter", "yAxisIndex": 1,
                       "symbolSize": 3, "animation": False, "data": _marks(view),
                       "itemStyle": {"color": "#ff7f0e" if not dashed else A_COLOUR}})
    return {"animation": False, "grid": GRID, "tooltip": {"trigger": "axis"},
            "legend": {"top": 0, "textStyle": {"fontSize": 10}},
            "xAxis": {"type": "value", "name": "t (s)"},
            "yAxis": [{"type": "value", "name": "deg, cm"},
                      {"type": "value", "name": "command", "splitLine": {"show": False}}],
            "series": series}


def bode(b: dict[str, Any], a: dict[str, Any] | None = None) -> dict[str, Any]:
    """|L| (dB) and ∠L (deg) of the loop the robot runs, broken at the plant input; 0 dB,
    the requirement's ±6 dB and −180° ± its phase marked."""
    series: list[dict[str, Any]] = []
    req = b["requirement"]
    gain_db = 20 * math.log10(req["gain"])
    for view, dashed, tag in ((a, True, "A"), (b, False, "B")):
        if view is None:
            continue
        f = [w / (2 * math.pi) for w in view["bode"]["w"]]
        colour = A_COLOUR if dashed else B_COLOURS[0]
        series.append(_line(f"{tag} |L| (dB)", f, view["bode"]["mag_db"], colour,
                            dashed=dashed, grid=0))
        series.append(_line(f"{tag} ∠L (deg)", f, view["bode"]["phase_deg"], colour,
                            dashed=dashed, grid=1))
    series[-2]["markLine"] = {"silent": True, "symbol": "none", "data": [
        {"yAxis": 0, "lineStyle": {"color": "#555"}, "label": {"formatter": "0 dB"}},
        {"yAxis": gain_db, "lineStyle": {"color": "#e377c2", "type": "dotted"},
         "label": {"formatter": f"+{gain_db:.0f} dB"}},
        {"yAxis": -gain_db, "lineStyle": {"color": "#e377c2", "type": "dotted"},
         "label": {"formatter": f"−{gain_db:.0f} dB"}}]}
    phases = [p for p in b["bode"]["phase_deg"] if p is not None]
    turn = -180.0 + 360.0 * round(((phases[len(phases) // 2] if phases else -180.0) + 180.0)
                                  / 360.0)
    series[-1]["markLine"] = {"silent": True, "symbol": "none", "data": [
        {"yAxis": turn, "lineStyle": {"color": "#555"}, "label": {"formatter": f"{turn:.0f}°"}},
        {"yAxis": turn + req["phase"], "lineStyle": {"color": "#e377c2", "type": "dotted"}},
        {"yAxis": turn - req["phase"], "lineStyle": {"color": "#e377c2", "type": "dotted"}}]}
    return {"animation": False, "tooltip": {"trigger": "axis"},
            "legend": {"top": 0, "textStyle": {"fontSize": 10}},
            "grid": [{"left": 55, "right": 20, "top": 30, "height": "33%"},
                     {"left": 55, "right": 20, "top": "58%", "bottom": 35}],
            "xAxis": [{"type": "log", "gridIndex": 0, "axisLabel": {"show": False}},
                      {"type": "log", "gridIndex": 1, "name": "Hz"}],
            "yAxis": [{"type": "value", "gridIndex": 0, "name": "dB", "scale": True},
                      {"type": "value", "gridIndex": 1, "name": "deg", "scale": True}],
            "series": series}


def nyquist(b: dict[str, Any], a: dict[str, Any] | None = None) -> dict[str, Any]:
    """L on the complex plane near −1: the critical point, where the gain margins cut the
    real axis (−1/f), the requirement's gains (−1/2, −2) and the disk margin's excluded disk."""
    series: list[dict[str, Any]] = []
    for view, dashed, tag in ((a, True, "A"), (b, False, "B")):
        if view is None:
            continue
        colour = A_COLOUR if dashed else B_COLOURS[0]
        n = view["nyquist"]
        series.append(_line(f"{tag} L", n["re"], n["im"], colour, dashed=dashed))
        series.append(_line(f"{tag} L (mirror)", n["re"], [None if v is None else -v
                                                           for v in n["im"]], colour,
                            dashed=True))
        m = view["margins"]
        alpha = m.get("disk_alpha")
        if alpha is not None and alpha < 2:
            lo, hi = -(2 + alpha) / (2 - alpha), -(2 - alpha) / (2 + alpha)
            centre, radius = (lo + hi) / 2, (hi - lo) / 2
            series.append({"name": f"{tag} disk margin", "type": "line", "showSymbol": False,
                           "animation": False, "silent": True,
                           "lineStyle": {"color": colour, "type": "dotted"},
                           "data": [[centre + radius * x, radius * y] for x, y in _circle()]})
        cuts = [[-1.0 / g, 0.0] for g in (m.get("gain_down"), m.get("gain_up")) if g]
        series.append({"name": f"{tag} gain margins", "type": "scatter", "symbolSize": 8,
                       "animation": False, "data": cuts,
                       "itemStyle": {"color": colour}})
    g = b["requirement"]["gain"]
    series.append({"name": "−1 and the requirement", "type": "scatter", "animation": False,
                   "data": [[-1.0, 0.0], [-1.0 / g, 0.0], [-g, 0.0]],
                   "symbol": "diamond", "symbolSize": 9, "itemStyle": {"color": "#e377c2"}})
    return {"animation": False, "grid": GRID, "tooltip": {"trigger": "item"},
            "legend": {"top": 0, "textStyle": {"fontSize": 10}},
            "xAxis": {"type": "value", "min": -4, "max": 2, "name": "Re L"},
            "yAxis": {"type": "value", "min": -3, "max": 3, "name": "Im L"},
            "series": series}


def live_series(data: dict[str, list[Any]], names: dict[str, str],
                title: str) -> dict[str, Any]:
    """A scrolling plot of the live window's columns ``names`` ({column: label})."""
    t = data.get("t", [])
    series = [_line(label, t, data[column], B_COLOURS[i % len(B_COLOURS)])
              for i, (column, label) in enumerate(names.items()) if column in data]
    return {"animation": False, "grid": GRID, "title": {"text": title, "textStyle":
                                                         {"fontSize": 12}},
            "legend": {"top": 0, "right": 0, "textStyle": {"fontSize": 10}},
            "xAxis": {"type": "value", "name": "t (s)", "scale": True},
            "yAxis": {"type": "value", "scale": True}, "series": series}


def live_pose(track: list[list[float]], heading: float) -> dict[str, Any]:
    """The robot from the top: its dead-reckoned track and where it points."""
    here = track[-1] if track else [0.0, 0.0]
    tip = [here[0] + 0.15 * math.cos(heading), here[1] + 0.15 * math.sin(heading)]
    return {"animation": False, "grid": GRID,
            "title": {"text": "from the top (m)", "textStyle": {"fontSize": 12}},
            "xAxis": {"type": "value", "scale": True}, "yAxis": {"type": "value",
                                                                 "scale": True},
            "series": [_line("track", [p[0] for p in track], [p[1] for p in track],
                             B_COLOURS[0]),
                       _line("heading", [here[0], tip[0]], [here[1], tip[1]], B_COLOURS[1])]}
