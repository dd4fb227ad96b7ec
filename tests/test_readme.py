"""The README's and the docs pages' code blocks run as written (so they cannot drift from the
code): every ```python block runs (in a temporary working folder), or, when it starts with
``# (not run: <why>)``, compiles; every ``asrl ...`` line of the other blocks parses with the
CLI's own parser."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").rglob("*.md"))]
NOT_RUN = "# (not run:"


def _name(page: Path) -> str:
    return str(page.relative_to(ROOT))


def _python_blocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(), re.S)


def test_readme_starts_with_the_two_commands() -> None:
    text = README.read_text()
    first_block = re.search(r"```sh\n(.*?)```", text, re.S)
    assert first_block is not None
    assert [line.split()[:2] for line in first_block.group(1).strip().splitlines()] == [
        ["make", "demo"], ["make", "test"]]  # fmt: skip


def test_the_readme_is_a_front_door() -> None:
    """Short, and nothing in it tied to a date or a host (those live on the benchmark pages)."""
    text = README.read_text()
    assert len(text.splitlines()) <= 220
    assert not re.search(r"20\d\d-\d\d-\d\d", text), "a date in the README"
    assert not re.search(r"EPYC|Xeon|this (machine|host)", text), "a host in the README"


@pytest.mark.parametrize("page", PAGES, ids=_name)
def test_python_blocks_that_are_not_run_compile(page: Path) -> None:
    for i, code in enumerate(_python_blocks(page)):
        compile(code, f"{_name(page)}[{i}]", "exec")


@pytest.mark.slow
@pytest.mark.parametrize("page", [p for p in PAGES if any(not b.startswith(NOT_RUN)
                                                          for b in _python_blocks(p))],
                         ids=_name)  # fmt: skip
def test_python_blocks_run(page: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    for i, code in enumerate(_python_blocks(page)):
        if code.startswith(NOT_RUN):
            continue
        exec(compile(code, f"{_name(page)}[{i}]", "exec"), {"__name__": "docs"})
    if page == README:
        assert "('original', 'upright')" in capsys.readouterr().out


def _shell_commands(page: Path) -> list[tuple[int, str]]:
    """(line, command) of every ``asrl ...`` line in the page's non-Python code blocks."""
    found, fence, pending = [], None, ""
    for n, line in enumerate(page.read_text().splitlines(), 1):
        if line.strip().startswith("```"):
            fence = line.strip()[3:].strip() if fence is None else None
            continue
        command = (pending + " " + line.split(" #")[0].strip()).strip()
        if command.endswith("\\"):  # continued on the next line
            pending = command[:-1]
            continue
        pending = ""
        command = command.removeprefix("$ ")
        if fence not in (None, "python") and re.match(r"asrl\s", command):
            found.append((n, command))
    return found


def test_shell_commands_parse(capsys) -> None:
    from asrl.cli import build_parser

    commands = [(page, n, c) for page in PAGES for n, c in _shell_commands(page)]
    assert len(commands) >= 10
    assert len(_shell_commands(README)) >= 5
    bad = []
    for page, n, command in commands:
        try:
            build_parser().parse_args(shlex.split(command)[1:])
        except SystemExit:
            bad.append(f"{_name(page)}:{n}: {command}: {capsys.readouterr().err.strip()}")
    assert not bad, "\n".join(bad)
