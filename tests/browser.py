"""Headless Chromium for the browser tests: the system's (``.ci/run`` installs it), driven by
Playwright; a failure, not a skip, where ``UPRIGHT_REQUIRE_BROWSER=1`` (CI) and it is missing."""

from __future__ import annotations

import os
import shutil
from typing import Any

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
REQUIRED = os.environ.get("UPRIGHT_REQUIRE_BROWSER") == "1"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def sync_playwright_or_skip() -> Any:
    """Playwright's ``sync_playwright``, where it and Chromium are here."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    if CHROMIUM is None or sync_playwright is None:
        if REQUIRED:
            pytest.fail("UPRIGHT_REQUIRE_BROWSER=1 but Chromium or playwright is missing")
        pytest.skip("needs the system's Chromium and playwright (apt install chromium)")
    return sync_playwright


def launch(p: Any) -> Any:
    """The headless browser, with what makes it quiet and offline-friendly."""
    return p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
