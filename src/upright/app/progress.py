"""The spinner a long command shows on stderr while it works, saying which step it is at (on
a terminal; the steps go to ``-v``'s detail either way)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

__all__ = ["steps"]


@contextlib.contextmanager
def steps(first: str, *, quiet: bool, detail: Callable[[str], None]
          ) -> Iterator[Callable[[str], None]]:
    """``step(message)`` moves the spinner on; ``quiet`` (``--json``) shows none, nor does a
    stderr that is not a terminal (a pipe or a log gets the command's lines alone)."""
    from rich.console import Console
    from rich.progress import Progress, SpinnerColumn, TextColumn

    console = Console(stderr=True)
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), console=console,
                  transient=True, disable=quiet or not console.is_terminal) as bar:
        task = bar.add_task(first, total=None)
        detail(first)

        def step(message: str) -> None:
            bar.update(task, description=message)
            detail(message)

        yield step
