"""Every code block in docs/ runs: Python blocks in order in one namespace per page; sh blocks
line by line through the CLI in one empty folder per page (a line ending in `# exits 2` must exit
2, every other line 0)."""

from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

import pytest

from upright.app.cli import main

DOCS = Path(__file__).parents[1] / "docs"
PAGES = sorted(DOCS.glob("*.md"))


def blocks(page: Path, language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", page.read_text(), flags=re.S)


def test_the_docs_have_a_tutorial_a_how_to_and_the_conventions() -> None:
    assert {page.name for page in PAGES} >= {"tutorial.md", "cli.md", "conventions.md"}
    how_to = (DOCS / "cli.md").read_text()
    for command in ("init", "check", "design", "simulate", "compare", "animate", "demo", "run",
                    "export"):
        assert f"`upright {command}`" in how_to, command
    tutorial = (DOCS / "tutorial.md").read_text()
    order = ["The model", "unstable", "PID", "LQR", "Estimation", "real robot", "On the robot"]
    places = [tutorial.index(heading) for heading in order]
    assert places == sorted(places)  # the seed's order


@pytest.mark.parametrize("page", [p for p in PAGES if blocks(p, "python")], ids=lambda p: p.name)
def test_python_blocks_run(page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from upright.config.controllers import KINDS as CONTROLLERS
    from upright.config.estimators import KINDS as ESTIMATORS

    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    # a page that adds a block (adding-a-block.md) adds it for itself
    registered = [(kinds, dict(kinds)) for kinds in (ESTIMATORS, CONTROLLERS)]
    try:
        for i, block in enumerate(blocks(page, "python")):
            exec(compile(block, f"{page.name}[{i}]", "exec"), namespace)
    finally:
        for kinds, rows in registered:
            kinds.clear()
            kinds.update(rows)


@pytest.mark.parametrize("page", [p for p in PAGES if blocks(p, "sh")], ids=lambda p: p.name)
def test_sh_blocks_run(page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                       capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    for block in blocks(page, "sh"):
        run_sh(block, capsys)


def run_sh(block: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Each line of a sh block, in the current folder: `upright ...` through the CLI (a
    trailing `# comment` is a comment; `# exits 2` says it must fail), others by the shell."""
    for line in block.strip().splitlines():
        command, _, comment = line.partition("  # ")
        expected = 2 if comment.strip() == "exits 2" else 0
        words = shlex.split(command)
        if words[:2] == ["upright", "pil"]:
            from .test_pil import MISSING

            if MISSING:  # test_pil raises at import when UPRIGHT_REQUIRE_PIL says they must be
                pytest.skip(f"`upright pil` needs {', '.join(MISSING)} (apt install gcc-avr "
                            "avr-libc arduino-core-avr simavr libsimavr-dev)")
        if words[0] == "upright":
            code = main(words[1:])
        else:  # a helper line (printf ... > file): run by the shell
            code = subprocess.run(command, shell=True, check=False).returncode
        _, err = capsys.readouterr()
        assert code == expected, f"{line}: exit {code}\n{err}"


@pytest.mark.parametrize("robot", ["seed", "hobby", "turning"])
def test_every_key_of_the_init_config_says_what_it_is(robot: str) -> None:
    from upright.app.template import config_template

    keys = [line for line in config_template(robot).splitlines()  # type: ignore[arg-type]
            if re.match(r"^(# )?\w+ = ", line)]
    assert len(keys) > 60
    unexplained = [line for line in keys if not re.search(r"   # \S", line)]
    assert unexplained == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_image_a_page_shows_is_there(page: Path) -> None:
    from PIL import Image

    for name in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", page.read_text()):
        path = page.parent / name
        assert path.is_file(), f"{page.name}: {name}"
        with Image.open(path) as image:
            assert min(image.size) >= 200, f"{page.name}: {name} is {image.size}"
