"""upright studio in headless Chromium: how long a change takes to reach the page, and a page
left open on a live stream.

1. **A change, measured in the browser**: the R slider stepped by the keyboard, from the key
   to the redrawn view (the state's version changed, then one animation frame), for the seed's
   and the hobby robot's configs; beside it, side by side, the same page's redraw with no
   computation (Unpin A: every plot and the table drawn again) and the computation alone
   (:func:`upright.studio.workspace.evaluate` in this process).
2. **A page left open** ``--soak`` seconds (default 600) following a 50 Hz telemetry log being
   written (the sketch's telemetry rate): the page's JavaScript heap and the server's resident
   memory every 30 s, and the page's frame rate (its animation frames a second).

Writes benchmarks/results/studio.json. ``python benchmarks/bench_studio.py [--soak S]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
from playwright.sync_api import sync_playwright

from upright.app.template import config_template
from upright.runtime.telemetry import TelemetryLog
from upright.studio.workspace import Workspace, evaluate

REDRAWN = """([sel, key]) => new Promise(resolve => {
  const s = document.querySelector('[data-testid="state"]');
  const v0 = s.getAttribute('data-version'), t0 = performance.now();
  const obs = new MutationObserver(() => {
    if (s.getAttribute('data-version') !== v0) { obs.disconnect();
      requestAnimationFrame(() => resolve(performance.now() - t0)); }
  });
  obs.observe(s, {attributes: true});
  const el = document.querySelector(sel);
  if (key) { el.focus(); el.dispatchEvent(new KeyboardEvent('keydown', {key: 'ArrowRight',
      code: 'ArrowRight', keyCode: 39, bubbles: true})); }
  else el.click();
})"""
"""From a key pressed on ``sel`` (or a click on it) to the view's next version drawn (ms)."""
FPS = """() => new Promise(resolve => { const f0 = window.uprightFrames, t0 = performance.now();
  setTimeout(() => resolve(1000 * (window.uprightFrames - f0) / (performance.now() - t0)),
             5000); })"""


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _serve(folder: Path, config: str) -> tuple[subprocess.Popen[bytes], str]:
    port = _port()
    env = {k: v for k, v in os.environ.items() if k != "PYTEST_CURRENT_TEST"}
    process = subprocess.Popen([sys.executable, "-m", "upright_cli", "studio", config,
                                "--port", str(port)], cwd=folder, env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}/"
    for _ in range(600):
        try:
            urllib.request.urlopen(url, timeout=2).close()
            return process, url
        except OSError:
            time.sleep(0.2)
    raise RuntimeError("the studio did not start")


def _browser(p: Any) -> Any:
    return p.chromium.launch(executable_path=os.environ.get("CHROMIUM", "/usr/bin/chromium"),
                             headless=True, args=["--no-sandbox", "--disable-gpu",
                                                  "--enable-precise-memory-info"])


def _open(browser: Any, url: str) -> Any:
    page = browser.new_page(viewport={"width": 1500, "height": 1000})
    page.goto(url)
    page.wait_for_selector('[data-testid="state"][data-version="1"]', state="attached",
                           timeout=600_000)
    return page


def changes(browser: Any, folder: Path, robot: str, steps: int) -> dict[str, Any]:
    (folder / f"{robot}.toml").write_text(config_template(robot))  # type: ignore[arg-type]
    process, url = _serve(folder, f"{robot}.toml")
    try:
        page = _open(browser, url)
        changed, redrawn = [], []
        for _ in range(steps):  # interleaved: a change, then a redraw of the same page
            changed.append(page.evaluate(REDRAWN, ['[data-testid="slider-lqr-R"]', True]))
            time.sleep(0.3)
            redrawn.append(page.evaluate(REDRAWN, ['[data-testid="unpin"]', False]))
            time.sleep(0.3)
        page.close()
    finally:
        process.terminate()
        process.wait()
    space = Workspace(config_template(robot), f"{robot}.toml")  # type: ignore[arg-type]
    evaluate(space.config)
    alone = []
    for k in range(steps):
        config = space.set("lqr.R", float(space.value("lqr.R")) * 10 ** 0.01)
        started = time.perf_counter()
        evaluate(config)
        alone.append(1e3 * (time.perf_counter() - started))
        del k
    return {"change_ms": _stats(changed), "redraw_only_ms": _stats(redrawn),
            "compute_ms": _stats(alone)}


def _stats(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "p90": float(np.percentile(values, 90)),
            "min": min(values), "max": max(values), "n": len(values)}


def _writer(path: Path, seconds: float, stop: threading.Event) -> None:
    """A 50 Hz telemetry log, each row reaching the disk as it is written."""
    columns = ["t", "x_hat[0]", "x_hat[1]", "x_hat[2]", "x_hat[3]", "x_hat[4]",
               "u_applied[0]", "u_applied[1]", "battery", "r[speed]", "r[yaw_rate]"]
    with TelemetryLog(path, columns, {"rate": 50.0}, block_rows=1) as log:
        start = time.monotonic()
        k = 0
        while not stop.is_set() and k / 50.0 < seconds:
            t = k / 50.0
            log.row(np.array([t, 0.3 * t, 0.3, 0.05 * math.sin(3 * t), 0.15 * math.cos(3 * t),
                              0.5 * t, 0.2 * math.sin(t), 0.2 * math.cos(t), 11.1, 0.3, 0.5]))
            k += 1
            time.sleep(max(0.0, start + k / 50.0 - time.monotonic()))


def _rss(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return float(line.split()[1]) / 1024
    return math.nan


def soak(browser: Any, folder: Path, seconds: float) -> dict[str, Any]:
    (folder / "turning.toml").write_text(config_template("turning"))
    process, url = _serve(folder, "turning.toml")
    log = folder / "stream.uplog"
    stop = threading.Event()
    writer = threading.Thread(target=_writer, args=(log, seconds + 60, stop), daemon=True)
    writer.start()
    samples = []
    try:
        page = _open(browser, url)
        page.click('[data-testid="tab-live"]')
        page.fill('[data-testid="live-path"]', str(log))
        page.click('[data-testid="live-follow"]')
        start = time.monotonic()
        while True:
            elapsed = time.monotonic() - start
            heap = page.evaluate("performance.memory.usedJSHeapSize") / 2**20
            fps = page.evaluate(FPS)
            status = page.inner_text('[data-testid="live-status"]')
            samples.append({"s": round(elapsed), "js_heap_mb": heap,
                            "server_rss_mb": _rss(process.pid), "fps": fps,
                            "status": status})
            print(f"{elapsed:6.0f} s: heap {heap:.1f} MB, server {_rss(process.pid):.0f} MB, "
                  f"{fps:.0f} fps · {status}", flush=True)
            if elapsed >= seconds:
                break
            time.sleep(max(0.0, 25.0 - (time.monotonic() - start - elapsed)))
        page.close()
    finally:
        stop.set()
        process.terminate()
        process.wait()
    first, last = samples[1] if len(samples) > 1 else samples[0], samples[-1]
    return {"seconds": seconds, "samples": samples,
            "js_heap_mb": [first["js_heap_mb"], last["js_heap_mb"]],
            "server_rss_mb": [first["server_rss_mb"], last["server_rss_mb"]],
            "fps": _stats([s["fps"] for s in samples])}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--soak", type=float, default=600.0)
    parser.add_argument("--steps", type=int, default=20)
    args = parser.parse_args()
    result: dict[str, Any] = {"cpu_count": os.cpu_count()}
    with tempfile.TemporaryDirectory() as where, sync_playwright() as p:
        folder = Path(where)
        browser = _browser(p)
        for robot in ("seed", "hobby"):
            result[robot] = changes(browser, folder, robot, args.steps)
            r = result[robot]
            print(f"{robot}: a change {r['change_ms']['median']:.0f} ms in the browser "
                  f"(p90 {r['change_ms']['p90']:.0f}); the same redraw without computing "
                  f"{r['redraw_only_ms']['median']:.0f} ms; the computation alone "
                  f"{r['compute_ms']['median']:.0f} ms (medians of {args.steps})", flush=True)
        if args.soak > 0:
            result["soak"] = soak(browser, folder, args.soak)
            s = result["soak"]
            print(f"soak {args.soak:.0f} s: JS heap {s['js_heap_mb'][0]:.1f} → "
                  f"{s['js_heap_mb'][1]:.1f} MB, server {s['server_rss_mb'][0]:.0f} → "
                  f"{s['server_rss_mb'][1]:.0f} MB, {s['fps']['min']:.0f}–"
                  f"{s['fps']['max']:.0f} fps (median {s['fps']['median']:.0f})")
        browser.close()
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "studio.json").write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
