"""Optional hardware packages: imported only when a driver is used, with a clear error when the
extra is not installed."""

from __future__ import annotations

import importlib
from types import ModuleType

from upright.errors import UprightError

__all__ = ["DriverMissingError", "require"]


class DriverMissingError(UprightError):
    """A hardware driver's package is not installed."""


def require(module: str, part: str, *, extra: str = "hardware",
            package: str | None = None) -> ModuleType:
    """Import ``module`` or say which ``pip install`` gives it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise DriverMissingError(
            f"the {part} driver needs the {package or module.split('.')[0]} package, which is "
            f"not installed: pip install 'upright[{extra}]'") from None
