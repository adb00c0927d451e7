"""The demo's report: ``report.md`` and the self-contained ``report.html`` (its figures
embedded), each figure with the sentence that says what it shows, made from the runs'
numbers."""

from __future__ import annotations

import base64
import html
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from upright.sim.metrics import VERDICTS
from upright.sim.results import SimResult

__all__ = ["FIGURES", "FULL_STACK", "demo_pages", "figure_sentences", "report_pages",
           "run_sentences", "table_cells", "tradeoff_sentence"]

FULL_STACK = "full stack (LQR + EKF)"
"""The report's name for the run through the sensors and the EKF."""


FIGURES = (("response.png", "The full stack: tilt, position and command over time"),
           ("estimate.png", "True, measured and estimated tilt"),
           ("alternatives.png", "LQR against PID, cascade PID and pole placement"),
           ("poles.png", "Open- and closed-loop eigenvalues"),
           ("tradeoff.png", "The Q/R trade-off"))


def demo_pages(folder: Path, robot: str, report: Any, full: SimResult,
             rows: dict[str, dict[str, Any]], runs: dict[str, SimResult],
             tradeoff: list[tuple[float, float | None, float]],
             course: Any = None, extra: list[str] | None = None) -> list[Path]:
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
    return report_pages(folder, lines + (extra or []))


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


def report_pages(folder: Path, lines: list[str]) -> list[Path]:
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
