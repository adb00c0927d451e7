"""upright studio in a real browser: ``upright studio`` served in its own process, driven by
Playwright in headless Chromium, every number the page shows held to the library's."""

from __future__ import annotations

import io
import math
import re
import socket
import subprocess
import sys
import time
import tomllib
import urllib.error
import urllib.request
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.browser import launch, sync_playwright_or_skip
from upright.config.parse import load_config, parse_config
from upright.runtime.telemetry import read_log
from upright.studio.workspace import Workspace, evaluate

FIRST_VIEW = 300_000  # ms: a machine's first view may compile the kernels


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Served:
    def __init__(self, folder: Path, *args: str, host: str = "127.0.0.1") -> None:
        self.port = _free_port()
        self.folder = folder
        self.log = (folder / f"studio-{self.port}.err").open("w")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "upright_cli", "studio", *args, "--port", str(self.port),
             "--host", host], cwd=folder, stdout=subprocess.DEVNULL, stderr=self.log)
        self.url = f"http://{host}:{self.port}/"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            assert self.process.poll() is None, self.stderr()
            if "upright studio:" in self.stderr():
                try:
                    urllib.request.urlopen(self.url + self.query(), timeout=5).close()
                    return
                except (urllib.error.URLError, ConnectionError):
                    pass
            time.sleep(0.2)
        raise AssertionError("the studio did not start: " + self.stderr())

    def stderr(self) -> str:
        self.log.flush()
        return (self.folder / f"studio-{self.port}.err").read_text()

    def query(self) -> str:
        found = re.search(r"\?token=\S+", self.stderr())
        return found.group(0) if found else ""

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.process.kill()
        self.log.close()


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    where = tmp_path_factory.mktemp("studio")
    for robot in ("seed", "turning"):
        subprocess.run([sys.executable, "-m", "upright_cli", "init", f"{robot}.toml",
                        "--robot", robot], cwd=where, check=True, capture_output=True)
    return where


@pytest.fixture(scope="module")
def seed(folder: Path) -> Iterator[Served]:
    served = Served(folder, "seed.toml")
    yield served
    served.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    sync_playwright = sync_playwright_or_skip()
    with sync_playwright() as p:
        chromium = launch(p)
        yield chromium
        chromium.close()


class Page:
    """A tab on the studio, its errors and any request that left this machine recorded."""

    def __init__(self, browser: Any, served: Served) -> None:
        self.page = browser.new_page(viewport={"width": 1500, "height": 1000},
                                     accept_downloads=True)
        self.errors: list[str] = []
        self.outside: list[str] = []
        self.page.on("pageerror", lambda error: self.errors.append(str(error)))
        self.page.on("console", lambda m: self.errors.append(m.text)
                     if m.type == "error" else None)
        self.page.on("request", lambda r: self.outside.append(r.url)
                     if not r.url.startswith((served.url, "data:", "blob:")) else None)
        self.page.goto(served.url + served.query())
        self.page.wait_for_selector('[data-testid="state"][data-version="1"]',
                                    state="attached", timeout=FIRST_VIEW)

    def state(self, name: str) -> str:
        return str(self.page.get_attribute('[data-testid="state"]', f"data-{name}"))

    def settled(self, since: str, timeout: float = 60.0) -> str:
        """The view's version once it has moved past ``since`` and then stayed put 1 s."""
        deadline = time.monotonic() + timeout
        while self.state("version") == since:
            assert time.monotonic() < deadline, "the view did not change"
            time.sleep(0.05)
        last, still = self.state("version"), time.monotonic()
        while time.monotonic() - still < 1.0:
            time.sleep(0.1)
            now = self.state("version")
            if now != last:
                last, still = now, time.monotonic()
        return last

    def until(self, testid: str, pattern: str, timeout: float = 60_000,
              shown: tuple[str, ...] = ()) -> None:
        """Wait until the element's text matches the regular expression ``pattern``; if it
        does not in time, fail with its text and ``shown``'s."""
        check = (f"() => new RegExp({pattern!r}).test(document.querySelector("
                 f"'[data-testid=\"{testid}\"]').textContent)")
        try:
            self.page.wait_for_function(check, timeout=timeout)
        except Exception as error:
            texts = [self.page.inner_text(f'[data-testid="{t}"]') for t in (testid, *shown)]
            raise AssertionError(f"{testid} !~ /{pattern}/: " + " | ".join(texts)) from error

    def margin(self, name: str) -> str:
        rows = self.page.eval_on_selector_all(
            '[data-testid="margins"] tbody tr',
            "rows => rows.map(r => Array.from(r.cells).map(c => c.textContent.trim()))")
        return next(r[1] for r in rows if r[0] == name)


def _input(page: Page, testid: str) -> Any:
    return page.page.locator(f'[data-testid="{testid}"]')  # Quasar puts it on the <input>


def test_the_page_shows_the_designs_numbers_offline(browser: Any, seed: Served,
                                                    folder: Path) -> None:
    from upright.robust.loops import loop_margins

    page = Page(browser, seed)
    config = load_config(folder / "seed.toml")
    row = next(r for r in loop_margins(config) if r["loop"] == "ekf")  # design's row
    assert page.margin("gain, up") == f"{row['gain_up']:.3g}"
    assert page.margin("gain, down") == f"{row['gain_down']:.3g}"
    assert page.margin("phase") == f"{row['phase_deg']:.3g}°"
    summary = page.page.inner_text('[data-testid="summary"]')
    assert row["name"] in summary and "K = [-1, -2, 24.6, 3.07]" in summary  # the seed's K
    assert page.errors == [] and page.outside == []  # no CDN: every asset served here
    page.page.close()


def test_moving_the_R_slider_moves_the_poles_and_margins_to_the_librarys(
        browser: Any, seed: Served, folder: Path) -> None:
    page = Page(browser, seed)
    largest, gain_up = float(page.state("largest")), page.margin("gain, up")
    slider = page.page.locator('[data-testid="slider-lqr-R"]')
    slider.focus()
    version = page.state("version")
    for _ in range(60):  # 0.01 a press on log10 R: R from 1 to about 4
        page.page.keyboard.press("ArrowRight")
    page.settled(version)
    R = float(_input(page, "input-lqr-R").input_value())
    assert R == pytest.approx(10 ** 0.6, rel=0.02)
    space = Workspace((folder / "seed.toml").read_text(), "seed.toml")
    view = evaluate(space.set("lqr.R", R))
    expected = max(math.hypot(*p) for p in view.closed_poles)
    assert float(page.state("largest")) == pytest.approx(expected, abs=1e-9)
    assert float(page.state("largest")) != pytest.approx(largest, abs=1e-6)
    assert page.margin("gain, up") == f"{view.margins['gain_up']:.3g}" != gain_up
    page.page.close()


def test_an_invalid_value_shows_checks_message_in_place(browser: Any, seed: Served,
                                                        folder: Path) -> None:
    page = Page(browser, seed)
    version = page.state("version")
    field = _input(page, "input-robot-com_height")
    field.fill("-0.2")
    field.press("Tab")
    error = page.page.locator('[data-testid="error-robot-com_height"]')
    error.wait_for(state="visible", timeout=30_000)
    bad = (folder / "seed.toml").read_text().replace("com_height = 0.15", "com_height = -0.2",
                                                     1)
    (folder / "bad" ).mkdir(exist_ok=True)
    (folder / "bad" / "seed.toml").write_text(bad)
    check = subprocess.run([sys.executable, "-m", "upright_cli", "check", "seed.toml"],
                           cwd=folder / "bad", capture_output=True, text=True, timeout=120)
    assert check.returncode == 2
    assert error.inner_text() == check.stderr.strip().removeprefix("upright: error: ")
    assert page.state("version") == version  # the plots keep the last design that held
    field.fill("0.3")
    field.press("Tab")
    error.wait_for(state="hidden", timeout=30_000)
    page.page.close()


def test_pin_change_the_estimator_compare_save_and_export(browser: Any, seed: Served,
                                                          folder: Path) -> None:
    page = Page(browser, seed)
    before = page.state("version")
    page.page.click('[data-testid="pin"]')
    version = page.settled(before)  # the pin redraws: A beneath B
    page.page.click('[data-testid="input-estimator-kind"]')
    page.page.get_by_role("option", name="complementary", exact=True).click()
    page.settled(version)
    summary = page.page.inner_text('[data-testid="summary"]')
    assert "LQR + complementary at 200 Hz" in summary
    compared = page.page.inner_text('[data-testid="compared"]')
    assert compared.startswith("A: ") and " | B: " in compared
    space = Workspace((folder / "seed.toml").read_text(), "seed.toml")
    a, b = evaluate(space.config), evaluate(space.set("estimator.kind", "complementary"))
    assert a.margins["stable"] and not b.margins["stable"]  # the seed's τ = 1 s filter
    was, now = compared.split(" | ")
    assert f"phase {a.margins['phase_deg']:.3g}°" in was
    assert "unstable" in now and f"peak tilt {b.run['peak_tilt_deg']:.2f}°" in now
    assert page.margin("stability") == "unstable"
    with page.page.expect_download() as saved:
        page.page.click('[data-testid="save-b"]')
    text = Path(saved.value.path()).read_text()
    assert saved.value.suggested_filename == "seed.toml"
    assert 'kind = "complementary"' in text
    assert "R = 1.0   # input weight" in text  # the file's comments kept
    assert parse_config(tomllib.loads(text)).tables.estimator.kind == "complementary"
    with page.page.expect_download() as saved:
        page.page.click('[data-testid="save-a"]')
    assert tomllib.loads(Path(saved.value.path()).read_text())["estimator"]["kind"] == "ekf"
    page.page.click('[data-testid="export-arduino"]')  # the export has no complementary
    refusal = page.page.locator('[data-testid="notice"]')
    page.page.wait_for_function("() => document.querySelector('[data-testid=\"notice\"]')"
                                ".textContent.length > 0", timeout=30_000)
    (folder / "complementary.toml").write_text(text)
    cli = subprocess.run([sys.executable, "-m", "upright_cli", "export", "complementary.toml",
                          "--target", "arduino", "--out", "x"], cwd=folder,
                         capture_output=True, text=True, timeout=120)
    assert cli.returncode == 2
    assert refusal.inner_text().strip() == cli.stderr.strip().removeprefix("upright: error: ")
    version = page.state("version")
    page.page.click('[data-testid="input-estimator-kind"]')
    page.page.get_by_role("option", name="steady_kalman", exact=True).click()
    page.settled(version)
    with page.page.expect_download() as exported:
        page.page.click('[data-testid="export-arduino"]')
    with page.page.expect_download() as saved:
        page.page.click('[data-testid="save-b"]')
    (folder / "steady.toml").write_text(Path(saved.value.path()).read_text())
    cli = subprocess.run([sys.executable, "-m", "upright_cli", "export", "steady.toml",
                          "--target", "arduino", "--out", "steady"], cwd=folder,
                         capture_output=True, text=True, timeout=120)
    assert cli.returncode == 0, cli.stderr
    with zipfile.ZipFile(io.BytesIO(Path(exported.value.path()).read_bytes())) as archive:
        files = {name: archive.read(name) for name in archive.namelist()}
    assert "upright_robot/upright_robot.ino" in files
    for name, content in files.items():  # the command line's export of the file it saved
        assert (folder / "steady" / name).read_bytes() == content, name
    assert page.errors == []
    page.page.close()


def test_the_live_view_drives_the_turning_robot_from_the_pad(browser: Any, seed: Served,
                                                              folder: Path) -> None:
    """From the seed's page, as a new user would: the live view's turning robot started,
    driven forward with the pad; its log records the command and shows it drove."""
    page = Page(browser, seed)
    page.page.click('[data-testid="tab-live"]')
    page.page.click('[data-testid="live-robot"]')
    page.page.get_by_role("option", name="the turning robot (upright init --robot turning)",
                          exact=True).click()
    duration = _input(page, "live-duration")
    duration.fill("8")
    duration.press("Tab")
    page.page.click('[data-testid="live-start"]')
    status = page.page.locator('[data-testid="live-status"]')
    page.page.wait_for_function(
        "() => /rows [1-9]/.test(document.querySelector('[data-testid=\"live-status\"]')"
        ".textContent)", timeout=120_000)
    page.page.click('[data-testid="pad-▲"]')
    page.page.wait_for_function(
        "() => /command \\+0\\.[1-9]/.test(document.querySelector("
        "'[data-testid=\"live-status\"]').textContent)", timeout=30_000)
    page.page.wait_for_function(
        "() => /ended/.test(document.querySelector('[data-testid=\"live-status\"]')"
        ".textContent)", timeout=60_000)
    assert "ran the full 8 s" in status.inner_text()
    source = page.page.inner_text('[data-testid="live-source"]')
    log = read_log(re.search(r"log (\S+\.uplog)", source).group(1))
    from upright.app.template import config_template

    limit = parse_config(tomllib.loads(config_template("turning"))).drive_limits()
    commanded = np.asarray(log.data["r[speed]"])
    assert np.max(commanded) == pytest.approx(limit.max_speed)  # the pad's ▲: full speed
    assert log.meta["command_source"] == "udp"
    late = log.data["t"] > log.data["t"][np.argmax(commanded > 0)] + 3.0
    assert np.mean(log.data["x_hat[1]"][late]) > 0.5 * limit.max_speed  # it drove
    assert page.errors == []
    page.page.close()


def test_a_virtual_run_streams_into_the_live_view(browser: Any, folder: Path) -> None:
    served = Served(folder, "turning.toml")
    try:
        page = Page(browser, served)
        page.page.click('[data-testid="tab-live"]')
        page.page.click('[data-testid="live-virtual"]')
        page.page.click('[data-testid="live-start"]')
        page.page.wait_for_function(
            "() => /ended/.test(document.querySelector('[data-testid=\"live-status\"]')"
            ".textContent)", timeout=180_000)
        text = page.page.inner_text('[data-testid="live-status"]')
        assert "ran the full 31 s" in text
        assert int(re.search(r"rows (\d+)", text).group(1)) == 31 * 200
        drawn = page.page.eval_on_selector('[data-testid="live-tilt"] canvas',
                                           "c => c.width * c.height")
        assert drawn > 0
        page.page.close()
    finally:
        served.stop()


def test_another_host_needs_the_printed_token(folder: Path) -> None:
    served = Served(folder, "seed.toml", host="127.0.0.2")  # loopback, but not the default
    try:
        token = served.query()
        assert token.startswith("?token=") and len(token) > 20
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(served.url, timeout=10)
        assert refused.value.code == 403
        refused.value.close()
        with urllib.request.urlopen(served.url + token, timeout=10) as page:
            assert page.status == 200 and b"upright studio" in page.read()
    finally:
        served.stop()


def test_the_quick_monte_carlo_and_roa_map_are_robusts(browser: Any, seed: Served,
                                                       folder: Path) -> None:
    import json

    page = Page(browser, seed)
    study = page.page.locator('[data-testid="study"]')
    page.page.click('[data-testid="monte-carlo"]')
    page.page.wait_for_function("() => /Monte Carlo/.test(document.querySelector("
                                "'[data-testid=\"study\"]').textContent)", timeout=300_000)
    cli = subprocess.run([sys.executable, "-m", "upright_cli", "robust", "seed.toml",
                          "--samples", "200", "--out", "mc", "--json"], cwd=folder,
                         capture_output=True, text=True, timeout=600)
    summary = json.loads(cli.stdout)["summary"]
    assert study.inner_text().startswith(
        f"Monte Carlo: {summary['survived']} of {summary['valid']} robots stayed up "
        f"({100 * summary['survival']:.1f}%")
    page.page.click('[data-testid="roa"]')
    page.page.wait_for_function("() => /region of attraction/.test(document.querySelector("
                                "'[data-testid=\"study\"]').textContent)", timeout=300_000)
    cli = subprocess.run([sys.executable, "-m", "upright_cli", "robust", "seed.toml", "--map",
                          "roa", "--points", "11", "--out", "roa", "--json"], cwd=folder,
                         capture_output=True, text=True, timeout=600)
    share = json.loads(cli.stdout)["fraction_survived"]
    assert study.inner_text().startswith(f"region of attraction: {100 * share:.0f}% ")
    page.page.close()


def test_identify_a_swing_from_the_page_and_use_it(browser: Any, folder: Path) -> None:
    """The logs dropped on the page give identify's own numbers; "use these" puts them in
    the design, and the saved file carries them as identify --out writes them."""
    import json

    if not (folder / "hobby.toml").exists():  # another test of this worker may have made it
        subprocess.run([sys.executable, "-m", "upright_cli", "init", "hobby.toml", "--robot",
                        "hobby"], cwd=folder, check=True, capture_output=True)
    for name, extra in (("bare.csv", []), ("loaded.csv", ["--added-mass", "0.2",
                                                          "--added-distance", "0.1"])):
        subprocess.run([sys.executable, "-m", "upright_cli", "run", "hobby.toml", "--sim",
                        "--experiment", "swing", "--log", name, *extra], cwd=folder,
                       check=True, capture_output=True, timeout=300)
    options = ["--added-mass", "0.2", "--added-distance", "0.1"]
    cli = subprocess.run([sys.executable, "-m", "upright_cli", "identify", "swing", "bare.csv",
                          "loaded.csv", *options, "--config", "hobby.toml", "--json",
                          "--out", "identified.toml"], cwd=folder, capture_output=True,
                         text=True, timeout=300)
    assert cli.returncode == 0, cli.stderr
    found = json.loads(cli.stdout)["parameters"]
    served = Served(folder, "hobby.toml")
    try:
        page = Page(browser, served)
        page.page.click('[data-testid="tab-identify"]')
        # the loaded log first: the two places keep them apart whatever order they arrive in
        page.page.set_input_files('[data-testid="id-upload-loaded"] input[type=file]',
                                  str(folder / "loaded.csv"))
        page.page.set_input_files('[data-testid="id-upload"] input[type=file]',
                                  str(folder / "bare.csv"))
        page.until("id-files", "bare.csv, loaded.csv", 60_000)
        page.page.fill('[data-testid="id-added-mass"]', "0.2")
        page.page.fill('[data-testid="id-added-distance"]', "0.1")
        page.page.click('[data-testid="id-run"]')
        page.until("id-message", "^identified", 120_000, ("id-files",))
        rows = page.page.eval_on_selector_all(
            '[data-testid="id-table"] tbody tr',
            "rows => rows.map(r => Array.from(r.cells).map(c => c.textContent.trim()))")
        shown = {r[0]: r for r in rows}
        for name in ("com_height", "body_inertia"):
            value, (low, high) = found[name]["value"], found[name]["ci"]
            assert shown[f"parameters.{name}"][1] == f"{value:.5g}"
            assert shown[f"parameters.{name}"][2] == f"[{low:.4g}, {high:.4g}]"
        assert page.page.eval_on_selector('[data-testid="id-figure"] img',
                                          "i => i.naturalWidth") > 100  # the fit drawn
        version = page.state("version")
        page.page.click('[data-testid="id-use"]')
        page.settled(version)
        page.page.click('[data-testid="tab-design"]')
        with page.page.expect_download() as saved:
            page.page.click('[data-testid="save-b"]')
        text = Path(saved.value.path()).read_text()
        ours = tomllib.loads(text)["wheeled_robot"]
        theirs = tomllib.loads((folder / "identified.toml").read_text())["wheeled_robot"]
        for name in ("com_height", "body_inertia"):
            assert ours[name] == theirs[name]
        assert "# identify swing bare.csv loaded.csv: " in text
        assert page.errors == []
        page.page.close()
    finally:
        served.stop()


@pytest.mark.parametrize(("robot", "key", "testid", "value"), [
    ("turning", "lqr.R[0]", "input-lqr-R-0", 300.0), ("hobby", "lqr.R", "input-lqr-R", 400.0)])
def test_new_weights_reach_the_running_loop_after_their_margins(
        browser: Any, folder: Path, robot: str, key: str, testid: str, value: float) -> None:
    """Tune R while the robot's run goes on; "send" shows the new design's margins first,
    and only "Send" hands the gains to the loop, which logs taking them."""
    if not (folder / f"{robot}.toml").exists():
        subprocess.run([sys.executable, "-m", "upright_cli", "init", f"{robot}.toml",
                        "--robot", robot], cwd=folder, check=True, capture_output=True)
    served = Served(folder, f"{robot}.toml")
    try:
        page = Page(browser, served)
        page.page.click('[data-testid="tab-live"]')
        page.page.click('[data-testid="live-robot"]')
        page.page.get_by_role("option", name="this page's config", exact=True).click()
        duration = _input(page, "live-duration")
        duration.fill("60")
        duration.press("Tab")
        page.page.click('[data-testid="live-start"]')
        page.page.wait_for_function(
            "() => /rows [1-9]/.test(document.querySelector('[data-testid=\"live-status\"]')"
            ".textContent)", timeout=120_000)
        page.page.click('[data-testid="tab-design"]')
        version = page.state("version")
        field = _input(page, testid)
        field.fill(f"{value:g}")
        field.press("Tab")
        page.settled(version)
        page.page.click('[data-testid="tab-live"]')
        page.page.click('[data-testid="live-gains"]')
        offered = page.page.locator('[data-testid="gains-margins"]')
        offered.wait_for(state="visible", timeout=30_000)
        space = Workspace((folder / f"{robot}.toml").read_text(), f"{robot}.toml")
        config = space.set(key, value)
        view = evaluate(config)
        assert f"{view.margins['gain_up']:.3g}" in offered.inner_text()  # shown first
        source = page.page.inner_text('[data-testid="live-source"]')
        log_path = re.search(r"log (\S+\.uplog)", source).group(1)
        assert not [e for e in read_log(log_path).events if e["kind"] == "gains"]
        page.page.click('[data-testid="gains-send"]')
        page.until("live-retuned", "took the new gains", 30_000, ("live-status",))
        page.page.click('[data-testid="live-stop"]')  # SIGTERM: the run ends, its log whole
        page.page.wait_for_function(
            "() => /ended/.test(document.querySelector('[data-testid=\"live-status\"]')"
            ".textContent)", timeout=60_000)
        log = read_log(log_path)
        taken = [e for e in log.events if e["kind"] == "gains"]
        block = config.controller("lqr")
        while not hasattr(block, "retune"):
            block = block.inner
        assert len(taken) == 1 and taken[0]["K"] == block.K.tolist()
        assert log.status == "signal"
        page.page.close()
    finally:
        served.stop()


def test_the_live_view_attaches_to_the_sketchs_serial_port(browser: Any, seed: Served,
                                                             folder: Path) -> None:
    """A pseudo-terminal plays the exported sketch at 50 Hz: the page attached to it shows
    its rows, their accelerometer tilt, and the end when the port goes away."""
    import os
    import threading
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def sketch() -> None:
        os.write(master, b"t,accel_fwd,accel_up,gyro,encoder,duty,battery\r\n")
        k = 0
        while not stop.is_set():
            theta = math.radians(4.0)
            body = ",".join(f"{v:.6g}" for v in (k / 50, 9.81 * math.sin(theta),
                                                 9.81 * math.cos(theta), 0.0, k, 0.2, 11.4))
            check = 0
            for byte in body.encode():
                check ^= byte
            try:
                os.write(master, f"{body}*{check:02X}\r\n".encode())
            except OSError:
                return
            k += 1
            time.sleep(0.02)

    writer = threading.Thread(target=sketch, daemon=True)
    page = Page(browser, seed)
    page.page.click('[data-testid="tab-live"]')
    page.page.fill('[data-testid="live-serial"]', os.ttyname(slave))
    page.page.click('[data-testid="live-attach"]')
    # the port open first (opening flushes what came before; a real Arduino resets on it
    # and prints its header again)
    page.page.wait_for_function("() => /telemetry on/.test(document.querySelector("
                                "'[data-testid=\"live-source\"]').textContent)",
                                timeout=30_000)
    writer.start()
    try:
        page.until("live-status", "rows [1-9][0-9]", 60_000, ("live-source",))
        status = page.page.inner_text('[data-testid="live-status"]')
        assert "tilt +4.0°" in status
        # the design's gains to the sketch, as its --retune gains line, after their margins
        page.page.click('[data-testid="live-gains"]')
        page.page.locator('[data-testid="gains-margins"]').wait_for(state="visible",
                                                                     timeout=30_000)
        page.page.click('[data-testid="gains-send"]')
        page.until("live-retuned", "^sent 'gains ", 30_000)
        from upright.export import exported_estimator
        from upright.export.record import design_record

        config = Workspace((folder / "seed.toml").read_text(), "seed.toml").config
        K = design_record(config, "lqr", exported_estimator(config, "arduino", None))[
            "controller"]["K"]
        expected = ("gains " + " ".join(f"{k:.6g}" for k in K) + "\n").encode()
        received = b""
        deadline = time.monotonic() + 10
        while not received.endswith(b"\n") and time.monotonic() < deadline:
            import select

            if select.select([master], [], [], 0.1)[0]:
                received += os.read(master, 256)
        assert received == expected
        assert page.errors == []
    finally:
        stop.set()
        writer.join(timeout=5)
        os.close(master)
    page.page.wait_for_function(
        "() => /port went away/.test(document.querySelector("
        "'[data-testid=\"live-status\"]').textContent)", timeout=30_000)
    page.page.close()
    os.close(slave)
