"""Tables of ``docs/protocol.md`` generated from the code, so the document cannot drift from it.

``python -m protocol.doc_tables`` prints the tables; ``python -m protocol.doc_tables --update
docs/protocol.md`` rewrites the regions between ``<!-- BEGIN name -->`` and ``<!-- END name -->``
markers (``features``, ``messages``, ``reasons``). ``tests/protocol/test_docs.py`` checks that the document is up
to date.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import re
import sys
import types
import typing
from pathlib import Path
from typing import Any

import msgspec

from . import messages
from .features import FEATURES
from .validation import REASON_HELP, REASONS

MESSAGE_ORDER = (
    "OwnshipState",
    "Frame",
    "Outcome",
    "Action",
    "Reroute",
    "ActionBatch",
    "Event",
    "Clock",
    "ControlRequest",
    "ControlReply",
    "ErrorReport",
)

_ARRAY_TYPES: dict[tuple[str, str], str] = {
    ("OwnshipState", "obs"): "array `<f4` [128]",
    ("Frame", "obs"): "array `<f4` [N, 128]",
    ("Frame", "route_len"): "array `<i4` [N]",
    ("Frame", "route_latlon"): "array `<f8` [M, 2]",
    ("Outcome", "reward"): "array `<f8` [N]",
    ("Outcome", "terms"): "array `<f8` [N, 6]",
    ("Outcome", "final_obs"): "array `<f4` [M, 128]",
}
"""The shape of each array field, in words (the dtype comes from the schema); other arrays are [N]."""


def _field_infos(cls: type) -> dict[str, msgspec.structs.FieldInfo]:
    return {f.name: f for f in msgspec.structs.fields(cls) if f.name not in ("v", "sim")}


def wire_name(cls: type, name: str) -> str:
    """The key of field ``name`` of ``cls`` on the wire (from the schema: an Event's kind is ``event``)."""
    return _field_infos(cls)[name].encode_name


def wire_optional(cls: type, name: str) -> bool:
    """Whether a sender may leave field ``name`` out (from the schema: it has a default that is not a
    'required on the wire' marker)."""
    f = _field_infos(cls)[name]
    if f.default is not msgspec.NODEFAULT:
        return True
    return f.default_factory is not msgspec.NODEFAULT and f.default_factory not in messages.WIRE_REQUIRED_DEFAULTS


def _render(cls_name: str, name: str, tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _render(cls_name, name, typing.get_args(tp)[0])
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        base = _render(cls_name, name, args[0]) if len(args) == 1 else " \\| ".join(
            _render(cls_name, name, a) for a in args)
        if len(args) < len(typing.get_args(tp)):
            return "float \\| nil" if base.startswith("float") else base + " \\| nil"
        return base
    if tp in messages.ARRAY_DTYPES:
        return _ARRAY_TYPES.get((cls_name, name), f"array `{messages.ARRAY_DTYPES[tp]}` [N]")
    if tp is str or origin is typing.Literal:
        return "str"
    if tp is int:
        return "int"
    if tp is float:
        return "float (int accepted)"
    if tp is bool:
        return "bool"
    if origin is dict:
        return "map, str keys"
    if origin is list:
        (item,) = typing.get_args(tp)
        if typing.get_origin(item) is typing.Annotated:
            item = typing.get_args(item)[0]
        if item is str:
            return "array of str [N]"
        if typing.get_origin(item) is tuple:
            return "array of [lat, lon] (float)"
        if isinstance(item, type) and issubclass(item, msgspec.Struct):
            return "array of maps {" + ", ".join(f.encode_name for f in msgspec.structs.fields(item)) + "}"
    if isinstance(tp, type) and issubclass(tp, msgspec.Struct):
        return f"map {tp.__name__}"
    return str(tp)


def message_fields() -> dict[str, list[tuple[str, str, str]]]:
    """class name -> [(field, annotation, docstring)] read from the source of :mod:`protocol.messages`."""
    tree = ast.parse(inspect.getsource(messages))
    out: dict[str, list[tuple[str, str, str]]] = {}
    for node in tree.body:
        if not isinstance(node, ast.ClassDef):
            continue
        rows: list[tuple[str, str, str]] = []
        body = node.body
        for i, st in enumerate(body):
            if isinstance(st, ast.AnnAssign) and isinstance(st.target, ast.Name):
                ann = ast.unparse(st.annotation)
                if ann.startswith("ClassVar"):
                    continue
                doc = ""
                nxt = body[i + 1] if i + 1 < len(body) else None
                if (
                    isinstance(nxt, ast.Expr)
                    and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)
                ):
                    doc = " ".join(nxt.value.value.split())
                rows.append((st.target.id, ann, doc))
        out[node.name] = rows
    return out


def messages_table() -> str:
    """One Markdown table per message type: wire field, type, required, meaning and unit."""
    fl = message_fields()
    parts = []
    for cls_name in MESSAGE_ORDER:
        cls = getattr(messages, cls_name)
        kind = getattr(cls, "KIND", None)
        head = f"#### `{cls_name}`" + (f" — kind `{kind}`" if kind else " — nested map")
        doc = " ".join((cls.__doc__ or "").split("\n\n")[0].split())
        lines = [head, "", doc, "", "| field | wire type | required | meaning [unit] |", "|---|---|---|---|"]
        infos = _field_infos(cls)
        for name, _ann, fdoc in fl[cls_name]:
            req = "optional" if wire_optional(cls, name) else "yes"
            wtype = _render(cls_name, name, infos[name].type)
            lines.append(f"| `{wire_name(cls, name)}` | {wtype} | {req} | {fdoc.replace('|', chr(92) + '|')} |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def features_table() -> str:
    """The 128 observation features: index, name, unit, learning scale, meaning."""
    lines = ["| # | name | unit | scale | meaning |", "|---:|---|---|---:|---|"]
    for i, f in enumerate(FEATURES):
        lines.append(f"| {i} | `{f.name}` | {f.unit} | {f.scale:g} | {f.description} |")
    return "\n".join(lines)


def reasons_table() -> str:
    """The rejection reasons and what each means."""
    lines = ["| reason | meaning |", "|---|---|"]
    for r in REASONS:
        lines.append(f"| `{r}` | {REASON_HELP[r]} |")
    return "\n".join(lines)


TABLES = {"features": features_table, "messages": messages_table, "reasons": reasons_table}


def fill_marked(text: str, tables: dict[str, Any], missing: Any = None) -> str:
    """``text`` with the region between ``<!-- BEGIN KEY -->`` and ``<!-- END KEY -->`` of every ``tables`` key
    replaced by that entry's table (a string, or a callable returning one). ``missing(key)`` words the error for
    a region that is not there. Shared by every generated doc table (protocol.md, cli.md)."""
    for key, table in tables.items():
        pat = re.compile(rf"(<!-- BEGIN {re.escape(key)} -->\n).*?(<!-- END {re.escape(key)} -->)", re.S)
        if not pat.search(text):
            raise ValueError(missing(key) if missing
                             else f"marker <!-- BEGIN {key} --> ... <!-- END {key} --> not found")
        body = table() if callable(table) else table
        text = pat.sub(lambda m, body=body: m.group(1) + body + "\n" + m.group(2), text)
    return text


def doc_tables_main(argv: list[str] | None, prog: str, description: str, render_fn: Any,
                    tables: dict[str, Any]) -> int:
    """``--update FILE`` rewrites the marked regions of FILE with ``render_fn``; without it, print the regions."""
    ap = argparse.ArgumentParser(prog=prog, description=description)
    ap.add_argument("--update", metavar="FILE", help="rewrite the marked regions of FILE in place")
    args = ap.parse_args(argv)
    if args.update:
        p = Path(args.update)
        p.write_text(render_fn(p.read_text()))
        print(f"updated {p}")
        return 0
    for key, table in tables.items():
        print(f"<!-- BEGIN {key} -->\n{table() if callable(table) else table}\n<!-- END {key} -->\n")
    return 0


def render(text: str) -> str:
    """``text`` with every marked region replaced by its current table."""
    return fill_marked(text, TABLES)


def main(argv: list[str] | None = None) -> int:
    return doc_tables_main(argv, "python -m protocol.doc_tables", __doc__.split("\n")[0], render, TABLES)


if __name__ == "__main__":
    sys.exit(main())
