"""docs/view.md: its Python example runs as written, and the files and figure it names exist."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "view.md"


def test_python_example_runs(capsys) -> None:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert blocks
    ns: dict = {"__name__": "__doc_example__"}
    exec(compile(blocks[0], f"{DOC.name}[block 0]", "exec"), ns)
    assert "61 pictures of (640, 640, 3)" in capsys.readouterr().out
    frames = ns["frames"]
    assert any((a != b).any() for a, b in zip(frames, frames[1:], strict=False))


def test_named_files_exist() -> None:
    text = DOC.read_text()
    for rel in re.findall(r"`((?:sim_server|agent_client|tests|benchmarks)/[\w/.]+\.(?:py|md))`", text):
        assert (ROOT / rel).exists(), rel
    for fig in re.findall(r"\]\((figures/[\w.]+)\)", text):
        assert (ROOT / "docs" / fig).exists(), fig
