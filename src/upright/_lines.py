"""Reading a text file a user names, line by line and bounded: a line longer than
:data:`MAX_LINE` characters or a file of more than a given number of lines is refused with the
file and the line named, so ``/dev/zero``, a binary file or a runaway log costs a few kilobytes
and one line of error, never the machine's memory."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from upright.errors import ConfigError

MAX_LINE = 4096
"""Characters a line may hold (a CSV row of a few dozen numbers takes a few hundred)."""


def numbered_lines(path: str | Path, *, max_lines: int) -> Iterator[tuple[int, str]]:
    """The lines of ``path`` (UTF-8, a byte-order mark at its start dropped: Excel's "CSV
    UTF-8" writes one), numbered from 1, without their line ending.

    Raises :class:`ConfigError` naming the file: it cannot be read or decoded, a line is longer
    than :data:`MAX_LINE` characters, or it has more than ``max_lines`` lines."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8-sig", newline=None) as f:
            number = 0
            while True:
                line = f.readline(MAX_LINE + 1)
                if not line:
                    return
                number += 1
                if len(line) > MAX_LINE and not line.endswith("\n"):
                    raise ConfigError(f"{path}: line {number} is longer than {MAX_LINE:,} "
                                      "characters: expected a text file of short lines (a "
                                      "CSV)")
                if number > max_lines:
                    raise ConfigError(f"{path}: more than {max_lines:,} lines: expected at "
                                      f"most that many")
                yield number, line.rstrip("\r\n")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, expected a file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file (not UTF-8)") from None
    except OSError as error:
        raise ConfigError(f"{path}: cannot read: {error.strerror or error}") from None
