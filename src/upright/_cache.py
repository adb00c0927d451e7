"""numba's on-disk cache, told when upright's kernels change.

numba keys a cached function by its own source file's modification time and size, not by the
files of the functions it calls and links in: the full-stack kernel (``sim/_compiled.py``)
cached before an edit of the PWM mapper (``actuate/pwm.py``) kept the old mapper, and the
compiled engine ran it while the Python engine ran the new one (measured: the mapper's
friction ramp changed, the compiled hobby run still flipped its duty 346 times at rest, the
Python run none). Here every upright file's stamp is that file's and, with it, a digest of
every source file of the core the kernels are compiled from (the packages below): an edit of
any of them recompiles every upright kernel once; an edit elsewhere (the CLI, the config)
recompiles nothing.

It subclasses numba's cache locators (``numba.core.caching``, not a public API): if numba
changes them, :func:`install` leaves numba's own in place (the cache then works as numba's
does)."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

__all__ = ["CORE", "cached", "core_digest", "install"]

ROOT = Path(__file__).resolve().parent
CORE = ("sim", "plants", "actuate", "control", "estimate", "sense", "identify")
"""The packages whose functions numba compiles (and the ones they call)."""

_digest: str | None = None


def core_digest(root: Path = ROOT) -> str:
    """A digest of the core's source files: their paths, sizes and modification times."""
    h = hashlib.sha256()
    files = sorted([*(p for package in CORE for p in (root / package).rglob("*.py")),
                    root / "_specialise.py"])
    for path in files:
        try:
            st = path.stat()
        except OSError:
            continue
        h.update(f"{path.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _core() -> str:
    global _digest
    if _digest is None:
        _digest = core_digest()
    return _digest


def cached(dispatcher: Any) -> bool:
    """Whether the on-disk cache holds a current compile of ``dispatcher`` (any signature),
    without compiling it; True when that cannot be told (numba's layout is its own)."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:
        return True


def install() -> None:
    """Put upright's locators in front of numba's (once)."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - numba is a dependency
        return
    classes = caching.CacheImpl._locator_classes
    if any(getattr(k, "upright", False) for k in classes):
        return
    try:
        bases = (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator,
                 caching.UserWideCacheLocator)
    except AttributeError:  # another numba: its own stamps
        return

    def stamped(base: Any) -> Any:
        class Locator(base):  # type: ignore[misc]  # a base chosen at run time
            upright = True

            @classmethod
            def from_function(cls, py_func: Any, py_file: str) -> Any:
                try:
                    inside = Path(py_file).resolve().is_relative_to(ROOT)
                except (OSError, ValueError):
                    inside = False
                if not inside:
                    return None  # not upright's: numba's own locators
                return super().from_function(py_func, py_file)

            def get_source_stamp(self) -> Any:
                return (super().get_source_stamp(), _core())

        Locator.__name__ = Locator.__qualname__ = f"Upright{base.__name__}"
        return Locator

    classes[:0] = [stamped(base) for base in bases]  # each answers where numba's would


install()  # imported by every module that caches a kernel, before its decorators run
