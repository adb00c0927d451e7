"""numba's on-disk cache is told when upright's kernels change (upright._cache): a kernel's
stamp covers every core file it may call, not only its own (numba's own stamp: a cached
full-stack kernel kept the PWM mapper it was compiled with after the mapper's file changed)."""

from __future__ import annotations

import os
from pathlib import Path

from upright._cache import CORE, core_digest


def test_upright_kernels_are_stamped_with_the_core() -> None:
    import upright.plants.integrate as integrate
    import upright.sim._compiled as compiled

    for kernel in (integrate._cartpole_pass, compiled._duty):
        locator = kernel._cache._impl.locator
        assert getattr(type(locator), "upright", False)
        _, core = locator.get_source_stamp()
        assert core == core_digest()


def test_the_digest_follows_every_core_file_and_nothing_else(tmp_path: Path) -> None:
    for package in CORE:
        (tmp_path / package).mkdir()
        (tmp_path / package / "kernel.py").write_text("x = 1\n")
    (tmp_path / "_specialise.py").write_text("")
    (tmp_path / "app").mkdir()
    (tmp_path / "app" / "cli.py").write_text("")
    first = core_digest(tmp_path)
    assert core_digest(tmp_path) == first
    for package in CORE:  # an edit of any core file: a new digest
        path = tmp_path / package / "kernel.py"
        stat = path.stat()
        os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
        changed = core_digest(tmp_path)
        assert changed != first, package
        first = changed
    (tmp_path / "app" / "cli.py").write_text("an edit of the command line")
    assert core_digest(tmp_path) == first  # not a file any kernel is compiled from
