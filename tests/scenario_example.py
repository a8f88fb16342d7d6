"""The 3-vertiport user scenario of docs/scenario.md ("Example (`my_city/`)"), written out from the doc itself,
so that the tests fly the example the documentation shows."""

from __future__ import annotations

from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "scenario.md"


def example_files() -> dict[str, str]:
    """File name -> text of the side-by-side example block (vertiports.csv, nodes.csv, edges.csv)."""
    text = DOC.read_text(encoding="utf-8")
    start = text.index("Example (`my_city/`):")
    block = text[text.index("```", start) + 3:]
    block = block[block.index("\n") + 1: block.index("```")]
    lines = [ln.split() for ln in block.splitlines() if ln.strip()]
    names = lines[0]
    rows: dict[str, list[str]] = {n: [] for n in names}
    for cols in lines[1:]:
        for name, cell in zip(names, cols, strict=False):
            rows[name].append(cell)
    return {n: "\n".join(r) + "\n" for n, r in rows.items()}


def write_example(folder: Path) -> Path:
    """Write the example scenario into ``folder`` (created) and return it."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in example_files().items():
        (folder / name).write_text(text, encoding="utf-8")
    return folder
