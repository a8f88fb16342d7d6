"""The flag tables of ``docs/cli.md``, generated from the real argparse parsers of every subcommand.

``python -m sim_server.cli.doc_tables --update docs/cli.md`` rewrites each region between
``<!-- BEGIN cli NAME -->`` and ``<!-- END cli NAME -->`` with the table of ``aamcm NAME``; without
``--update`` it prints the tables. ``tests/test_cli_docs.py`` fails when the document differs from what this
module renders, so a flag added, renamed or removed in a parser shows up as a failing test until the
document is regenerated. Flags whose help is ``argparse.SUPPRESS`` (test-only switches) are left out, as
``--help`` leaves them out.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from protocol.doc_tables import doc_tables_main, fill_marked
from sim_server.cli import _available, _Parser


def subcommand_parsers() -> dict[str, argparse.ArgumentParser]:
    """``{name: parser}`` of every subcommand of this build, built the way ``aamcm`` builds them."""
    root = _Parser(prog="aamcm")
    sub = root.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _available().values():
        mod.add_parser(sub)
    return dict(sub.choices)


def _cell(text: str) -> str:
    """``text`` made safe for one Markdown table cell (one line, pipes escaped)."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _argument(action: argparse.Action) -> str:
    """What follows the flag: its metavar, its choices, or nothing for a switch."""
    if action.nargs == 0:
        return ""
    if action.metavar is not None:
        shown = action.metavar if isinstance(action.metavar, str) else " ".join(action.metavar)
    elif action.choices is not None:
        shown = "{" + ",".join(str(c) for c in action.choices) + "}"
    else:
        shown = action.dest.upper()
    if action.nargs in ("*", argparse.REMAINDER):
        shown = f"[{shown} ...]"
    elif action.nargs == "+":
        shown = f"{shown} [...]"
    elif action.nargs == "?" and not action.option_strings:
        shown = f"[{shown}]"
    return f"`{shown}`"


def _description(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The help text as ``--help`` prints it (``%(default)s`` expanded), with the default added where the
    help does not state it, and *required* for required options."""
    text = parser._get_formatter()._expand_help(action) if action.help else ""
    default = action.default
    unset = default is None or default is False or default is argparse.SUPPRESS or default in ([], ())
    if action.option_strings and not unset and action.nargs != 0 and "default" not in text:
        text = f"{text} (default: {default})".strip()
    if action.option_strings and action.required:
        text = f"**required**. {text}" if text else "**required**"
    return text


def flag_table(parser: argparse.ArgumentParser) -> str:
    """One row per argument of ``parser`` (positionals first, as ``--help`` lists them; ``-h`` left out)."""
    rows = ["| flag | argument | what it does |", "|---|---|---|"]
    actions = [a for a in parser._actions
               if a.help is not argparse.SUPPRESS and not isinstance(a, argparse._HelpAction)]
    actions.sort(key=lambda a: bool(a.option_strings))  # stable: positionals, then options in declared order
    for a in actions:
        if a.option_strings:
            flag, arg = ", ".join(f"`{o}`" for o in a.option_strings), _argument(a)
        else:
            flag, arg = f"{_argument(a)} (positional)", ""
        rows.append(f"| {_cell(flag)} | {_cell(arg)} | {_cell(_description(parser, a))} |")
    return "\n".join(rows)


def _tables() -> dict[str, Any]:
    """The marked regions of docs/cli.md: ``cli <subcommand>`` -> its flag table (built when asked for)."""
    return {f"cli {name}": (lambda parser=parser: flag_table(parser)) for name, parser in subcommand_parsers().items()}


def _missing(key: str) -> str:
    name = key.removeprefix("cli ")
    return (f"docs/cli.md has no section for 'aamcm {name}': add one with the markers "
            f"<!-- BEGIN cli {name} --> and <!-- END cli {name} -->, then run "
            "python -m sim_server.cli.doc_tables --update docs/cli.md")


def render(text: str) -> str:
    """``text`` with the region of every subcommand replaced by its current flag table."""
    return fill_marked(text, _tables(), _missing)


def main(argv: list[str] | None = None) -> int:
    return doc_tables_main(argv, "python -m sim_server.cli.doc_tables", __doc__.split("\n")[0], render, _tables())


if __name__ == "__main__":
    sys.exit(main())
