"""docs/protocol.md matches the code; the protocol package imports neither torch nor zenoh."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from protocol import MESSAGE_TYPES, REASONS, keys
from protocol.doc_tables import features_table, render
from sim_server.core.features import NAMES

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "protocol.md"


def test_generated_tables_up_to_date():
    text = DOC.read_text()
    assert render(text) == text, "run: python -m protocol.doc_tables --update docs/protocol.md"


def test_feature_table_lists_all_128_in_order():
    table = features_table()
    rows = [line for line in table.splitlines()[2:]]
    assert len(rows) == len(NAMES) == 128
    for i, (row, name) in enumerate(zip(rows, NAMES, strict=True)):
        assert row.startswith(f"| {i} | `{name}` |")
    assert table in DOC.read_text()


def test_doc_mentions_every_key_kind_reason_and_kind():
    text = DOC.read_text()
    for r in REASONS:
        assert f"`{r}`" in text
    for k in MESSAGE_TYPES:
        assert f"`{k}`" in text
    for v in keys.VERBS + keys.HOST_VERBS:
        assert f"`{v}`" in text
    for key in (
        "ac/<acid>/state",
        "host/<host>/ac/<acid>/action",
        "/frame",
        "host/<host>/actions",
        "/events",
        "/clock",
        "/applied",
        "/outcome",
        "/errors",
        "ctl/<verb>",
        "host/<host>/events",
        "host/<host>/errors",
        "host/<host>/ctl/claim",
        "host/<host>/ctl/release",
        "host/<host>/ctl/swap",
        "host/<host>/alive",
        "<sim>/server",
    ):
        assert key in text, key


def test_protocol_imports_neither_torch_nor_zenoh():
    code = (
        "import sys, protocol, protocol.conformance, protocol.doc_tables; "
        "bad = [m for m in ('torch', 'zenoh') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": ""})
