"""The errors upright raises for bad input.

Every error is a :class:`ValueError` subclass whose message is one line that names the field, the
value it had and what was expected, so the command line can print it as it is and exit 2.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ConfigError", "DesignError", "ParameterError", "UprightError"]


class UprightError(ValueError):
    """Base class of every error upright raises for bad input."""


class ParameterError(UprightError):
    """A parameter has a value outside what it may take.

    Attributes
    ----------
    field : str
        The parameter's name (a dotted path where it came from a nested config).
    value : object
        The value it was given.
    expected : str
        What it should have been.
    """

    def __init__(self, field: str, value: Any, expected: str) -> None:
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field} = {_show(value)}: expected {expected}")

    def __reduce__(self) -> tuple[type[ParameterError], tuple[str, Any, str]]:
        return (type(self), (self.field, self.value, self.expected))

    def within(self, prefix: str) -> ParameterError:
        """The same error with its field placed under ``prefix`` (e.g. ``robot``)."""
        return type(self)(f"{prefix}.{self.field}", self.value, self.expected)


class DesignError(UprightError):
    """A model or design request that cannot be met (not controllable, not detectable, ...)."""


class ConfigError(UprightError):
    """A configuration file that cannot be read, parsed or validated.

    Attributes
    ----------
    problems : list of str
        Every problem found, one line each (the message shows the first and how many more).
    """

    def __init__(self, message: str, problems: list[str] | None = None) -> None:
        self.problems = list(problems) if problems else [message]
        super().__init__(message)

    def __reduce__(self) -> tuple[type[ConfigError], tuple[str, list[str]]]:
        return (type(self), (str(self), self.problems))


def _show(value: Any) -> str:
    """Render a value for a one-line message: short, and arrays on one line."""
    try:
        import numpy as np

        if isinstance(value, np.ndarray):
            text = np.array2string(value, precision=6, separator=", ", threshold=20)
        else:
            text = repr(value)
    except Exception:  # pragma: no cover - repr of an exotic object failed
        text = object.__repr__(value)
    text = " ".join(text.split())
    return text if len(text) <= 200 else text[:197] + "..."
