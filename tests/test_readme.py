"""The README's first two lines are the commands; its Python examples run."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).parents[1] / "README.md"


def test_the_first_commands_install_and_test() -> None:
    lines = [line for line in README.read_text().splitlines() if line.startswith("python3")]
    assert "upright" in lines[0] and "pip install ." in lines[0]
    assert "pytest" in lines[1] and ".[test]" in lines[1]
    ci = (Path(__file__).parents[1] / ".ci" / "run").read_text()
    assert lines[1] in ci


def test_python_blocks_run() -> None:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) >= 2
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {})


def test_the_quick_start_shows_a_figure_that_exists_and_the_docs_it_links() -> None:
    text = README.read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    links = re.findall(r"\]\((docs/[^)]+\.md)\)", text)
    assert images and links
    for target in images + links:
        assert (README.parent / target).is_file(), target


def test_the_quick_start_commands_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    from .test_docs import run_sh

    quick = re.findall(r"```sh\n(.*?)```", README.read_text(), flags=re.S)
    block = next(b for b in quick if b.startswith("upright init"))
    monkeypatch.chdir(tmp_path)
    run_sh(block, capsys)
    assert (tmp_path / "upright-compare" / "compare.gif").is_file()


def test_the_quick_starts_timing_is_the_benchmarks_result() -> None:
    """The README's first-run and warm demo times are what benchmarks/bench_first_run.py
    measured (benchmarks/results/first_run.json), not typed."""
    import json

    from .doc_tables import first_run_rows, first_run_sentence

    root = Path(__file__).parent.parent
    result = json.loads((root / "benchmarks" / "results" / "first_run.json").read_text())
    readme = (root / "README.md").read_text()
    assert " ".join(first_run_sentence(result).split()) in " ".join(readme.split())
    lines = readme.splitlines()
    for row in first_run_rows(result):
        assert row in lines, row


@pytest.mark.parametrize(("name", "row"), [("batch", "batch_row"), ("gym", "gym_row"),
                                           ("studio", "studio_row")])
def test_the_batch_and_gym_rows_are_the_benchmarks_results(name: str, row: str) -> None:
    """The README's batch and Gymnasium speeds are what bench_batch.py and bench_gym.py wrote
    to benchmarks/results/, not typed."""
    import json

    from . import doc_tables

    root = Path(__file__).parent.parent
    result = json.loads((root / "benchmarks" / "results" / f"{name}.json").read_text())
    assert getattr(doc_tables, row)(result) in (root / "README.md").read_text().splitlines()
