"""The studio's screenshots in docs/images (``python tools/studio_screenshots.py``): the design
view of the seed's robot, a pinned design compared, the live view of a turning run driven from
the pad, and a swing identified; each taken in headless Chromium from a real ``upright
studio``, so the docs show what the page draws."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
from bench_studio import _serve

IMAGES = Path(__file__).parents[1] / "docs" / "images"


def _ready(page: object, version: str = "1") -> None:
    page.wait_for_selector(f'[data-testid="state"][data-version="{version}"]',  # type: ignore[attr-defined]
                           state="attached", timeout=600_000)


def main() -> None:
    IMAGES.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as where, sync_playwright() as p:
        folder = Path(where)
        run = lambda *a: subprocess.run([sys.executable, "-m", "upright_cli", *a],  # noqa: E731
                                        cwd=folder, check=True, capture_output=True)
        for robot in ("seed", "hobby", "turning"):
            run("init", f"{robot}.toml", "--robot", robot)
        run("run", "hobby.toml", "--sim", "--experiment", "swing", "--log", "bare.csv")
        run("run", "hobby.toml", "--sim", "--experiment", "swing", "--log", "loaded.csv",
            "--added-mass", "0.2", "--added-distance", "0.1")
        browser = p.chromium.launch(executable_path=os.environ.get("CHROMIUM",
                                                                   "/usr/bin/chromium"),
                                    headless=True, args=["--no-sandbox"])
        process, url = _serve(folder, "seed.toml")
        try:
            page = browser.new_page(viewport={"width": 1500, "height": 1150})
            page.goto(url)
            _ready(page)
            time.sleep(1.5)
            page.screenshot(path=IMAGES / "studio-design.png")
            page.click('[data-testid="pin"]')
            _ready(page, "2")
            page.click('[data-testid="input-estimator-kind"]')
            page.get_by_role("option", name="steady_kalman", exact=True).click()
            _ready(page, "3")
            slider = page.locator('[data-testid="slider-lqr-R"]')
            slider.focus()
            for _ in range(100):
                page.keyboard.press("ArrowRight")
            time.sleep(3)
            page.screenshot(path=IMAGES / "studio-compare.png")
        finally:
            process.terminate()
        process, url = _serve(folder, "turning.toml")
        try:
            page = browser.new_page(viewport={"width": 1500, "height": 900})
            page.goto(url)
            _ready(page)
            page.click('[data-testid="tab-live"]')
            page.fill('[data-testid="live-duration"]', "20")
            page.click('[data-testid="live-start"]')
            page.wait_for_function("() => /rows [1-9]/.test(document.querySelector("
                                   "'[data-testid=\"live-status\"]').textContent)",
                                   timeout=120_000)
            for button, seconds in (("▲", 3), ("◀", 3), ("▲", 3)):
                page.click(f'[data-testid="pad-{button}"]')
                time.sleep(seconds)
            page.screenshot(path=IMAGES / "studio-live.png")
            page.click('[data-testid="live-stop"]')
        finally:
            process.terminate()
        process, url = _serve(folder, "hobby.toml")
        try:
            page = browser.new_page(viewport={"width": 1500, "height": 1100})
            page.goto(url)
            _ready(page)
            page.click('[data-testid="tab-identify"]')
            page.set_input_files('[data-testid="id-upload"] input[type=file]',
                                 str(folder / "bare.csv"))
            page.set_input_files('[data-testid="id-upload-loaded"] input[type=file]',
                                 str(folder / "loaded.csv"))
            time.sleep(2)
            page.fill('[data-testid="id-added-mass"]', "0.2")
            page.fill('[data-testid="id-added-distance"]', "0.1")
            page.click('[data-testid="id-run"]')
            page.wait_for_function("() => /^identified/.test(document.querySelector("
                                   "'[data-testid=\"id-message\"]').textContent)",
                                   timeout=300_000)
            time.sleep(1)
            page.screenshot(path=IMAGES / "studio-identify.png")
        finally:
            process.terminate()
        browser.close()
    for name in ("design", "compare", "live", "identify"):
        print(IMAGES / f"studio-{name}.png")


if __name__ == "__main__":
    main()
