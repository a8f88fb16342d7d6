"""docs/cli.md matches the command line: its flag tables are what the parsers render, every subcommand has a
section, and every flag the page lists is one that ``aamcm <command> --help`` prints."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

from sim_server.cli import main
from sim_server.cli.doc_tables import render, subcommand_parsers

DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


def _help(command: str) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    return out.getvalue()


def _sections(text: str) -> dict[str, str]:
    """``{command: the text of its section}`` for every ``## `aamcm COMMAND` `` heading."""
    parts = re.split(r"^## `aamcm (\w+)`\s*$", text, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2], strict=True))


def test_flag_tables_are_up_to_date():
    text = DOC.read_text()
    assert render(text) == text, "run: python -m sim_server.cli.doc_tables --update docs/cli.md"


def test_every_subcommand_has_a_section():
    sections = _sections(DOC.read_text())
    assert set(sections) == set(subcommand_parsers())


@pytest.mark.parametrize("command", sorted(subcommand_parsers()))
def test_every_listed_flag_is_in_help(command):
    section = _sections(DOC.read_text())[command]
    rows = [line for line in section.splitlines() if line.startswith("| `-")]
    listed = {flag for row in rows for flag in re.findall(r"`(--?[\w-]+)`", row.split(" | ")[0])}
    assert listed, f"no flag rows in the section of aamcm {command}"
    shown = set(re.findall(r"(?<![\w-])(--?[a-zA-Z][\w-]*)", _help(command)))
    assert listed <= shown, f"docs/cli.md lists flags that aamcm {command} --help does not: {sorted(listed - shown)}"
    assert shown - listed <= {"-h", "--help"}, f"aamcm {command} --help has flags docs/cli.md lacks: " \
                                                f"{sorted(shown - listed - {'-h', '--help'})}"
