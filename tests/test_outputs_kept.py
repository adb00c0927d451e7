"""Issue 28's refactoring changes no output: a fixed set of commands (tests/golden/
outputs_commands.txt) gives what the code gave before the house's second step
(tests/golden/outputs_before_28.json, written by the tree at 0c63e75^ with
``python -m upright`` in a fresh folder): the same exit codes and text, and every number in
the JSON outputs the same to 1e-9 relative (the compiled kernels may fuse a multiply-add on
another CPU; the same machine gives the same bits)."""

from __future__ import annotations

import json
import math
import shlex
from pathlib import Path
from typing import Any

import pytest

from upright.app.cli import main

GOLDEN = Path(__file__).parent / "golden"


def _same(before: Any, after: Any, path: str) -> list[str]:
    if isinstance(before, dict) and isinstance(after, dict):
        if set(before) != set(after):
            return [f"{path}: keys {sorted(set(before) ^ set(after))}"]
        return [d for k in before for d in _same(before[k], after[k], f"{path}.{k}")]
    if isinstance(before, list) and isinstance(after, list):
        if len(before) != len(after):
            return [f"{path}: {len(before)} items, now {len(after)}"]
        return [d for i, (b, a) in enumerate(zip(before, after, strict=True))
                for d in _same(b, a, f"{path}[{i}]")]
    if isinstance(before, float) and isinstance(after, float) and math.isfinite(before):
        return [] if math.isclose(before, after, rel_tol=1e-9, abs_tol=1e-12) else [
            f"{path}: {before!r}, now {after!r}"]
    return [] if before == after else [f"{path}: {before!r}, now {after!r}"]


@pytest.mark.slow
def test_the_commands_give_what_they_gave_before_the_refactoring(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    before = json.loads((GOLDEN / "outputs_before_28.json").read_text())
    monkeypatch.chdir(tmp_path)
    found: list[str] = []
    lines = (GOLDEN / "outputs_commands.txt").read_text().splitlines()
    assert len(lines) == len(before) - 1 >= 10
    for line in lines:
        code = main(shlex.split(line))
        out = capsys.readouterr().out
        kept = before[line]
        if code != kept["code"]:
            found.append(f"{line}: exit {code}, was {kept['code']}")
        if "--json" in line:
            found += _same(json.loads(kept["stdout"]), json.loads(out), line)
        elif out != kept["stdout"]:  # the lines init and export print
            found.append(f"{line}: {out!r}, was {kept['stdout']!r}")
    found += _same(json.loads(before["design.json"]),
                   json.loads((tmp_path / "exp" / "design.json").read_text()), "design.json")
    assert found == []
