"""The README's Python examples run as written (so the README cannot drift from the code)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_starts_with_the_two_commands() -> None:
    text = README.read_text()
    first_block = re.search(r"```sh\n(.*?)```", text, re.S)
    assert first_block is not None
    assert [line.split()[:2] for line in first_block.group(1).strip().splitlines()] == [
        ["make", "demo"], ["make", "test"]]  # fmt: skip


@pytest.mark.slow
def test_readme_python_examples_run(capsys) -> None:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert blocks
    for code in blocks:
        exec(compile(code, str(README), "exec"), {"__name__": "readme"})
    assert "('original', 'upright')" in capsys.readouterr().out


def _shell_commands() -> list[tuple[int, str]]:
    """(line, command) of every ``asrl ...`` line in the README's non-Python code blocks."""
    found, fence, pending = [], None, ""
    for n, line in enumerate(README.read_text().splitlines(), 1):
        if line.startswith("```"):
            fence = line[3:].strip() if fence is None else None
            continue
        command = (pending + " " + line.split(" #")[0].strip()).strip()
        if command.endswith("\\"):  # continued on the next line
            pending = command[:-1]
            continue
        pending = ""
        if fence not in (None, "python") and re.match(r"asrl\s", command):
            found.append((n, command))
    return found


def test_readme_shell_commands_parse(capsys) -> None:
    import shlex

    from asrl.cli import build_parser

    commands = _shell_commands()
    assert len(commands) >= 10
    bad = []
    for n, command in commands:
        try:
            build_parser().parse_args(shlex.split(command)[1:])
        except SystemExit:
            bad.append(f"line {n}: {command}: {capsys.readouterr().err.strip()}")
    assert not bad, "\n".join(bad)
