"""``upright demo``: every file, a self-contained report, and an animation true to the run."""

from __future__ import annotations

import base64
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.browser import launch, sync_playwright_or_skip
from upright import Push, Robot, StateFeedback, lqr, simulate
from upright.app.animation import animate, frame_times

EXPECTED = ("report.md", "report.html", "response.png", "alternatives.png", "estimate.png",
            "poles.png", "tradeoff.png", "robot.gif", "robot.mp4", "run.csv", "run.npz",
            "metrics.json", "survival.png", "attraction.png", "robustness.json")


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """One `upright demo` for the tests of this module: its folder and what it printed."""
    folder = tmp_path_factory.mktemp("demo")
    result = subprocess.run([sys.executable, "-m", "upright.app.cli", "demo", "--out", str(folder)],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    return folder, result.stdout


def test_demo_writes_every_file_and_a_self_contained_page(demo: tuple[Path, str]) -> None:
    tmp_path, out = demo
    assert (tmp_path / "robot.mp4").read_bytes()[4:8] == b"ftyp"  # an MP4 container
    for name in EXPECTED:
        assert (tmp_path / name).stat().st_size > 0, name
        assert name in out
    page = (tmp_path / "report.html").read_text()
    images = re.findall(r'src="data:image/(png|gif);base64,([^"]+)"', page)
    assert len(images) == 8
    for kind, data in images:
        raw = base64.b64decode(data)
        assert raw[:4] == (b"\x89PNG" if kind == "png" else b"GIF8")
    assert not re.search(r'(src|href)="(?!data:)', page)  # nothing to fetch
    assert "upright demo" in out and "fell" in out


def test_the_report_tables_keep_their_columns_and_say_why_a_run_fell(
        demo: tuple[Path, str]) -> None:
    """`peak |x|` is one column in report.md and report.html; every run gets a sentence
    computed from it, and one that fell says when and why."""
    import json

    from upright.app.demo_report import table_cells

    folder, _ = demo
    lines = (folder / "report.md").read_text().splitlines()
    tables: list[list[str]] = []  # each run of table lines, its separator left out
    for i, line in enumerate(lines):
        if line.startswith("|") and not set(line) <= set("|-"):
            if i == 0 or not lines[i - 1].startswith("|"):
                tables.append([])
            tables[-1].append(line)
    table, margins = tables  # the runs, then the margins
    header = table_cells(table[0])
    assert "peak |x| (m)" in header and len(header) == 6
    assert all(len(table_cells(row)) == 6 for row in table)
    assert len(margins) == 4 and all(len(table_cells(row)) == 7 for row in margins)
    page = (folder / "report.html").read_text()
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", page)
    assert len(rows) == len(table) + len(margins)
    assert all(len(re.findall("<t[dh][ >]", row)) == 6 for row in rows[:len(table)])
    assert all(len(re.findall("<t[dh][ >]", row)) == 7 for row in rows[len(table):])
    assert "<th>peak |x| (m)</th>" in page  # the header row's cells are headers
    failed = [n for n, row in metrics_rows(folder).items() if row["verdict"] != "up"]
    assert page.count("<tr class='failed'>") == len(failed)  # and a run that failed is marked
    metrics = json.loads((folder / "metrics.json").read_text())
    sentences = [line[2:] for line in lines if line.startswith("- ") and ": " in line
                 and line[2:].split(": ")[0] in metrics]
    assert len(sentences) == len(metrics)
    for name, values in metrics.items():
        said = next(s for s in sentences if s.startswith(f"{name}: "))
        if values["fell"]:
            assert "did not stay up — the body reached the floor" in said
            if values["saturated_fraction"] > 0.05:
                assert "at the actuator's limit" in said
        elif values["verdict"] == "up":
            assert "stayed up" in said
        else:  # up, but not well: the seed's PID on the tilt alone rolls 9.8 m away
            assert "stayed up" not in said and "did not fall but" in said
            assert {"drifted": "drifted", "chatter": "chattered",
                    "limit cycle": "rocking"}[values["verdict"]] in said
    from upright.app.demo_report import FIGURES

    captions = {caption for _, caption in FIGURES}
    figures = [i for i, line in enumerate(lines) if line[3:] in captions]
    assert len(figures) == len(FIGURES)
    for i in figures:  # each figure is said in a sentence of numbers from its runs
        assert lines[i + 2].startswith("- ") and any(c.isdigit() for c in lines[i + 2])
    alternatives = next(lines[i + 2] for i in figures if "alternatives" in lines[i + 4])
    fell = [name for name, values in metrics.items() if values["fell"] and "ideal" in name]
    for name in fell:
        assert f"{name}: did not stay up" in alternatives
    poorly = [name for name, values in metrics.items()  # up, but drifted, rocked, chattered
              if "ideal" in name and not values["fell"] and values["verdict"] != "up"]
    for name in poorly:
        assert f"{name}: did not fall but" in alternatives
    well = len(metrics) - 1 - len(fell) - len(poorly)
    assert f"{well} of {len(metrics) - 1} runs stayed up and settled" in alternatives
    assert "pushed at 5 s" in lines[figures[0] + 2]


def test_the_robustness_section_says_what_its_numbers_are(demo: tuple[Path, str]) -> None:
    """The margins of LQR against LQR + EKF, the Monte Carlo's survival and the largest push:
    the report's sentences are robustness.json's numbers."""
    import json

    folder, _ = demo
    text = (folder / "report.md").read_text()
    numbers = json.loads((folder / "robustness.json").read_text())
    assert [row["loop"] for row in numbers["margins"]] == ["lqr", "sampled", "ekf"]
    lqr, lqg = numbers["margins"][0], numbers["margins"][-1]
    assert lqr["gain_down"] <= 0.5 and lqr["gain_up"] is None and lqr["phase_deg"] >= 60
    assert f"phase {lqg['phase_deg']:.3g}°" in text
    mc = numbers["monte_carlo"]
    assert mc["valid"] == 200 and mc["samples"] == 200
    low, high = mc["survival_ci95"]
    assert low <= mc["survival"] <= high
    assert (f"{mc['survived']} of {mc['valid']} robots stayed up "
            f"({100 * mc['survival']:.1f}%, 95% interval {100 * low:.1f}–{100 * high:.1f}%)"
            in text)
    push = numbers["largest_push"]
    assert f"survives a push of up to {push:.3g} N·s" in text
    grid = numbers["region_of_attraction"]
    assert grid["survived"][4][4] == 1.0  # from upright at rest


def test_the_animation_has_duration_times_fps_frames_and_draws_the_runs_tilt(
        tmp_path: Path) -> None:
    robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
    run = simulate(robot, StateFeedback.from_design(lqr(robot.linearize(), [1, 1, 10, 1], 1)),
                   x0=[0, 0, 0.25, 0], duration=2.0, disturbances=[Push(1.0, 0.4)])
    gif = animate(run, tmp_path / "a.gif", fps=20.0)
    with Image.open(gif) as image:
        assert image.n_frames == 40 == len(frame_times(run, 20.0))
        frames = {}
        for k in (0, 5, 22):
            image.seek(k)
            frames[k] = np.asarray(image.convert("RGB")).astype(int)
    for k, frame in frames.items():
        truth = float(np.interp(k / 20.0, run.t, run.x[:, 2]))
        assert drawn_tilt(frame) == pytest.approx(truth, abs=math.radians(3)), k


def drawn_tilt(frame: np.ndarray) -> float:
    """The body's angle as drawn: the line fitted through its tab:blue (31, 119, 180) pixels."""
    blue = (np.abs(frame - [31, 119, 180]).sum(axis=2) < 40)
    rows, cols = np.nonzero(blue)
    slope = np.polyfit(rows, cols, 1)[0]  # columns per row, rows grow downwards
    return math.atan(slope)  # θ > 0 leans to −x: top to the left, so +slope


def _leaning_runs() -> tuple[object, object]:
    robot = Robot(base_mass=0.5, body_mass=0.5, com_height=0.15)
    gain = StateFeedback.from_design(lqr(robot.linearize(), [1, 1, 10, 1], 1))
    left = simulate(robot, gain, x0=[0, 0, 0.3, 0], duration=1.0, label="left")
    right = simulate(robot, gain, x0=[0, 0, -0.2, 0], duration=1.0, label="right")
    return left, right


def test_the_mp4_has_duration_times_fps_frames_and_draws_the_runs_tilt(tmp_path: Path) -> None:
    import imageio_ffmpeg

    run, _ = _leaning_runs()
    video = animate(run, tmp_path / "a.mp4", fps=20.0)
    decoded = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-i", str(video), "-f",
                              "rawvideo", "-pix_fmt", "rgb24", "-"], capture_output=True,
                             check=True)
    width, height = 480, 272  # 6 in × 3.4 in at 80 dpi
    assert re.search(r"\b20 fps\b", decoded.stderr.decode())
    assert len(decoded.stdout) == 20 * width * height * 3  # 20 frames = 1 s × 20 fps
    assert len(frame_times(run, 20.0)) == 20
    frames = np.frombuffer(decoded.stdout, np.uint8).reshape(20, height, width, 3).astype(int)
    for k in (0, 3, 12):
        truth = float(np.interp(k / 20.0, run.t, run.x[:, 2]))
        # H.264 blurs colours a little; the fitted line still gives the angle
        assert drawn_tilt(frames[k]) == pytest.approx(truth, abs=math.radians(4)), k


def test_runs_side_by_side_each_in_its_own_panel(tmp_path: Path) -> None:
    left, right = _leaning_runs()
    gif = animate([left, right], tmp_path / "both.gif", fps=10.0)
    with Image.open(gif) as image:
        assert image.n_frames == 10
        image.seek(2)
        frame = np.asarray(image.convert("RGB")).astype(int)
    half = frame.shape[1] // 2
    for run, panel in ((left, frame[:, :half]), (right, frame[:, half:])):
        truth = float(np.interp(0.2, run.t, run.x[:, 2]))
        assert drawn_tilt(panel) == pytest.approx(truth, abs=math.radians(3)), run.label


def test_the_html_report_opens_in_headless_chromium_and_every_image_loads(
        demo: tuple[Path, str]) -> None:
    sync_playwright = sync_playwright_or_skip()
    folder, _ = demo
    errors: list[str] = []
    with sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page()
        page.on("pageerror", lambda error: errors.append(str(error)))
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("requestfailed", lambda request: errors.append(request.url))
        page.set_viewport_size({"width": 1280, "height": 800})  # a laptop's window
        page.goto((folder / "report.html").resolve().as_uri(), wait_until="load")
        images = page.eval_on_selector_all(
            "img", "els => els.map(e => [e.alt, e.complete, e.naturalWidth, e.naturalHeight, "
                   "e.clientWidth, e.closest('figure') ? (e.closest('figure')"
                   ".querySelector('figcaption') || {}).textContent || '' : null])")
        title = page.title()
        headers = page.eval_on_selector_all("table tr:first-child th", "els => els.length")
        summary = page.eval_on_selector_all("p.summary", "els => els.map(e => e.textContent)")
        h1_border = page.eval_on_selector("h1", "e => getComputedStyle(e).borderBottomStyle")
        browser.close()
    assert errors == []
    assert title == "upright demo"
    assert h1_border == "solid"  # the stylesheet applies
    assert headers >= 6  # the tables' first rows are headers
    assert len(summary) == 1 and "stayed up" in summary[0] and "LQR" in summary[0]
    assert len(images) == 8
    from PIL import Image

    from upright.app.figures import MIN_FONT_PT

    for alt, complete, width, height, shown, caption in images:
        assert complete and width > 100 and height > 100, alt
        assert caption is not None and len(caption) > 20, alt  # every figure has a caption
        if alt == "the robot":
            continue  # the GIF: its frames are checked where they are made
        png = next(f for f in folder.glob("*.png") if _alt_of(folder, f) == alt)
        with Image.open(png) as image:
            assert image.size == (width, height), png.name
            info = dict(image.info)
        dpi = info["dpi"][0]
        smallest = float(info["upright:min-font-pt"]) * dpi / 72 * shown / width  # pixels
        assert float(info["upright:min-font-pt"]) >= MIN_FONT_PT, png.name
        assert smallest >= 9.0, (png.name, smallest)  # text of 9 px or more, as the page shows it
        assert info["upright:overlaps"] == "none", (png.name, info["upright:overlaps"])


def metrics_rows(folder: Path) -> dict[str, dict[str, object]]:
    import json

    rows: dict[str, dict[str, object]] = json.loads((folder / "metrics.json").read_text())
    return rows


def _alt_of(folder: Path, png: Path) -> str:
    """The alt text report.md gives the figure ``png``."""
    for line in (folder / "report.md").read_text().splitlines():
        if line.endswith(f"]({png.name})"):
            return line[2:line.index("](")]
    return ""


def test_the_docs_name_the_figures_the_demo_writes(demo: tuple[Path, str]) -> None:
    """Issue 25: the README and docs/cli.md said "five figures" where the demo writes seven.
    They now name them, and the names are the demo's own files."""
    import re

    folder, _ = demo
    written = {p.name for p in folder.glob("*.png")}
    root = Path(__file__).parents[1]
    for doc, start in (("README.md", "## Quick start"), ("docs/cli.md", "Designs the LQR")):
        text = (root / doc).read_text()
        paragraph = text[text.index(start):].split("\n\n")[1 if doc == "README.md" else 0]
        assert set(re.findall(r"`([a-z_]+\.png)`", paragraph)) == written, doc


def test_the_tradeoff_sentence_gives_the_robots_own_command_unit() -> None:
    """Issue 25: the hobby robot's trade-off sentence gave its wheel torque in newtons. The
    rows are the demo's own measurement of each robot."""
    from upright.app.demo import _tradeoff
    from upright.app.demo_report import tradeoff_sentence
    from upright.config import parse_config

    for data, what, unit in (({}, "force", " N from"), ({"wheeled_robot": {}}, "torque",
                                                        " N·m from")):
        config = parse_config(data)
        rows = _tradeoff(config)
        sentence = tradeoff_sentence(config.robot, rows)
        assert f"peak {what} from {rows[0][2]:.3g} to {rows[-1][2]:.3g}{unit}" in sentence
