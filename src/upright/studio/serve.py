"""``upright studio``: serve the page on a local port (NiceGUI, the ``studio`` extra)."""

from __future__ import annotations

import os
import secrets
import sys
from pathlib import Path
from typing import Any

from upright.errors import ConfigError
from upright.studio.workspace import Workspace

__all__ = ["LOCAL", "serve"]

LOCAL = ("127.0.0.1", "localhost", "::1")


def _nicegui() -> Any:
    try:
        import nicegui
    except ImportError:
        raise ConfigError("upright studio needs NiceGUI, which is not installed: "
                          "pip install 'upright[studio]'") from None
    return nicegui


def _free(host: str, port: int) -> None:
    """Refuse a port another program holds, in one line (uvicorn would print its own
    traceback-like lines and exit)."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as error:
            raise ConfigError(f"--port {port}: cannot listen on {host}:{port} "
                              f"({error.strerror or error}); choose another --port") from None


def serve(config: str | None, *, robot: str = "seed", host: str = "127.0.0.1",
          port: int = 8321, token: str | None = None) -> int:
    """Check the config, then serve the studio until interrupted. A host other than this
    machine's loopback needs a token, which the page then asks for (one is made and printed
    when none is given)."""
    if not 0 <= port <= 65535:
        raise ConfigError(f"--port {port}: expected a TCP port number 0-65535")
    first = Workspace.open(config, robot)  # a config check refuses is refused here, at once
    text, source = first.text(), first.source
    if host not in LOCAL and token is None:
        token = secrets.token_urlsafe(16)
    _nicegui()
    _free(host, port)
    from nicegui import ui

    from upright.studio.page import build

    build(lambda: Workspace(text, source), token=token)
    shown = "localhost" if host in LOCAL else host
    url = f"http://{shown}:{port}/" + ("" if token is None else f"?token={token}")
    print(f"upright studio: {source} at {url} (Ctrl-C stops it)", file=sys.stderr, flush=True)
    # NiceGUI takes a process pytest started for its own screen tests (another port); this
    # is the user's server wherever it was started from
    os.environ.pop("PYTEST_CURRENT_TEST", None)
    ui.run(host=host, port=port, reload=False, show=False, title="upright studio",
           show_welcome_message=False, favicon=Path(__file__).with_name("favicon.svg"))
    return 0
