"""Module paths of upright 0.1 that moved when the package took the loop's layout (issue 11).

``import upright.metrics`` (and the other old paths) still works: a finder on ``sys.meta_path``
gives a module holding the new module's names and warns with a ``DeprecationWarning`` that names
the new path. The old paths will go in a later version.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings
from collections.abc import Sequence

MOVED = {
    "upright.actuators": "upright.actuate.saturation",
    "upright.analysis": "upright.control.analysis",
    "upright.animation": "upright.app.animation",
    "upright.cli": "upright.app.cli",
    "upright.cli_parser": "upright.app.parser",
    "upright.config_real": "upright.config.real",
    "upright.config_runtime": "upright.config.runtime",
    "upright.config_tables": "upright.config.tables",
    "upright.controllers": "upright.control.controllers",
    "upright.demo": "upright.app.demo",
    "upright.design": "upright.control.design",
    "upright.disturbances": "upright.plants.disturbances",
    "upright.estimators": "upright.estimate.filters",
    "upright.kalman": "upright.estimate.kalman",
    "upright.metrics": "upright.sim.metrics",
    "upright.motors": "upright.actuate.motors",
    "upright.pwm": "upright.actuate.pwm",
    "upright.report": "upright.app.report",
    "upright.results": "upright.sim.results",
    "upright.sensing": "upright.sim.sensing",
    "upright.sensors": "upright.sense.sensors",
    "upright.runtime.setup": "upright.app.runtime_setup",
    "upright.template": "upright.app.template",
    "upright.viz": "upright.app.viz",
}
"""Old module path → new module path."""
MOVED_NAMES = frozenset(old.rsplit(".", 1)[1] for old in MOVED)
"""The old modules' names in the package (``metrics`` is also a public function)."""


class MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds the old paths of :data:`MOVED` and loads each as its new module's names."""

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: types.ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType | None:
        return None  # the default module

    def exec_module(self, module: types.ModuleType) -> None:
        new = MOVED[module.__name__]
        warnings.warn(f"{module.__name__} moved to {new}: import it from there (the old path "
                      "will go in a later version)", DeprecationWarning, stacklevel=_caller())
        target = importlib.import_module(new)
        for name, value in vars(target).items():
            if not (name.startswith("__") and name.endswith("__")):
                setattr(module, name, value)
        module.__doc__ = f"Moved to :mod:`{new}`."
        module.__all__ = list(getattr(target, "__all__", ()))  # type: ignore[attr-defined]  # a fresh module object


def _caller() -> int:
    """The stack level of the first frame outside the import machinery and this module."""
    frame = sys._getframe(1)
    level = 1
    while frame is not None and (frame.f_code.co_filename.startswith("<frozen importlib")
                                 or frame.f_code.co_filename == __file__):
        frame = frame.f_back  # type: ignore[assignment]  # None ends the loop
        level += 1
    return level


def install() -> None:
    """Put the finder on ``sys.meta_path`` once."""
    if not any(isinstance(finder, MovedFinder) for finder in sys.meta_path):
        sys.meta_path.append(MovedFinder())
