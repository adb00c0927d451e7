"""The public API is what ``__all__`` says, the package is typed, every docstring example runs."""

from __future__ import annotations

import doctest
import importlib
import pkgutil
import types
from pathlib import Path

import pytest

import upright


def test_all_is_the_public_api() -> None:
    public = {name for name in dir(upright) if not name.startswith("_")
              and not isinstance(getattr(upright, name), types.ModuleType)}
    assert set(upright.__all__) - {"__version__"} == public
    for name in upright.__all__:
        assert getattr(upright, name) is not None
    assert len(set(upright.__all__)) == len(upright.__all__)


def test_package_is_typed() -> None:
    assert (Path(upright.__file__).parent / "py.typed").is_file()


def test_every_error_is_a_value_error() -> None:
    for error in (upright.UprightError, upright.ParameterError, upright.DesignError,
                  upright.ConfigError):
        assert issubclass(error, ValueError)


MODULES = sorted(info.name for info in pkgutil.walk_packages(upright.__path__, "upright.")
                 if not info.name.endswith("__main__"))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0


@pytest.mark.parametrize("old", sorted(__import__("upright._moved").
                                       _moved.MOVED))
def test_the_old_module_paths_import_and_name_the_new_one(old: str) -> None:
    """Every module path of 0.1 still imports, warns with the new path, and holds the same
    objects as the new module."""
    import sys

    from upright._moved import MOVED

    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"^{old} moved to {MOVED[old]}"):
        module = importlib.import_module(old)
    new = importlib.import_module(MOVED[old])
    names = getattr(new, "__all__", None) or [n for n in vars(new) if not n.startswith("_")]
    assert names and all(getattr(module, name) is getattr(new, name) for name in names)


def test_the_package_is_laid_out_by_loop_stage() -> None:
    root = Path(upright.__file__).parent
    packages = {p.name for p in root.iterdir() if (p / "__init__.py").is_file()}
    assert {"plants", "sense", "estimate", "control", "actuate", "sim", "runtime", "drivers",
            "export", "config", "app"} <= packages
    flat = {p.stem for p in root.glob("*.py")}
    assert flat <= {"__init__", "__main__", "_cache", "_checks", "_codes", "_json", "_lines",
                    "_moved", "_outputs", "_specialise",
                    "_version", "errors", "interfaces", "presets"}


def test_an_old_module_path_does_not_hide_the_function_of_its_name() -> None:
    """upright.metrics was a module and is a function: importing the old module path keeps
    ``upright.metrics`` the function, as in 0.1."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        importlib.import_module("upright.metrics")
    assert callable(upright.metrics) and not isinstance(upright.metrics, types.ModuleType)
