"""Every reference to a document resolves: ``docs/<file>.md`` and ``docs/<file>.md#anchor`` in the code and the
documents, and the relative Markdown links between documents, name a file that exists and, with an anchor, a
heading of that file (GitHub's anchors: docs/design.md#where-the-specification-lives). The specification the
code cites is in docs/, so no citation of an outside specification file is left."""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP_DIRS = {".git", ".venv", "venv", "out", "runs", "build", "dist", "__pycache__", ".pytest_cache", ".ruff_cache",
             "node_modules"}
TEXT_SUFFIXES = {".py", ".md", ".toml", ".yml", ".yaml", ".txt", ".cfg", ".json5", ".sh", ".js", ".html"}

# docs/<file>.md, optionally #anchor; an anchor is what GitHub makes of a heading: word characters and hyphens
DOC_REF = re.compile(r"(?<![\w/.-])docs/([\w.-]+\.md)(?:#([\w-]+))?")
# a relative Markdown link to a document or a heading: [text](file.md#anchor), [text](#anchor), [text](../README.md)
MD_LINK = re.compile(r"\]\((?!\w+://)([^()\s#]*\.md)?(?:#([\w-]+))?\)")
OUTSIDE_SPEC = "SPEC" + " §"  # written in two pieces so that this file does not match itself


def repo_files(suffixes: set[str]) -> list[Path]:
    """The repository's text files with these suffixes, outside build outputs and virtual environments."""
    out = []
    for path in ROOT.rglob("*"):
        rel = path.relative_to(ROOT)
        if any(part in SKIP_DIRS or part.endswith(".egg-info") for part in rel.parts[:-1]):
            continue
        if path.is_file() and path.suffix in suffixes:
            out.append(path)
    return sorted(out)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: links reduced to their text, lower case, punctuation dropped (word
    characters, hyphens and spaces kept), spaces turned into hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip())
    text = re.sub(r"[^\w\- ]", "", text.lower())
    return text.replace(" ", "-")


@cache
def anchors(path: Path) -> frozenset[str]:
    """The anchors of a Markdown file's headings (outside fenced code), with GitHub's -1, -2 for repeats, and
    any explicit ``<a id=...>`` / ``<a name=...>``."""
    seen: dict[str, int] = {}
    out: set[str] = set()
    fenced = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith(("```", "~~~")):
            fenced = not fenced
            continue
        if fenced:
            continue
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            base = slug(m.group(1))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
        out.update(re.findall(r"<a\s+(?:id|name)=\"([^\"]+)\"", line))
    return frozenset(out)


def references() -> list[tuple[str, int, Path, str | None]]:
    """(where, line, target file, anchor or None) for every document reference in the repository."""
    refs = []
    for path in repo_files({".py", ".md"}):
        rel = path.relative_to(ROOT).as_posix()
        for i, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            for m in DOC_REF.finditer(line):
                refs.append((rel, i, ROOT / "docs" / m.group(1), m.group(2)))
            if path.suffix == ".md":
                for m in MD_LINK.finditer(line):
                    if m.group(1) is None and m.group(2) is None:
                        continue
                    target = (path.parent / m.group(1)).resolve() if m.group(1) else path
                    refs.append((rel, i, target, m.group(2)))
    return refs


def test_there_are_references_to_check():
    refs = references()
    assert len(refs) > 100
    assert sum(1 for r in refs if r[3]) > 50  # most citations name a section


def test_every_document_reference_resolves():
    broken = []
    for where, line, target, anchor in references():
        if not target.is_file():
            broken.append(f"{where}:{line}: {target.relative_to(ROOT) if target.is_relative_to(ROOT) else target} "
                          "does not exist")
        elif anchor is not None and anchor not in anchors(target):
            broken.append(f"{where}:{line}: {target.relative_to(ROOT)} has no heading with anchor #{anchor}")
    assert not broken, "\n".join(broken)


def test_no_outside_specification_is_cited():
    hits = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
            for p in repo_files(TEXT_SUFFIXES)
            for i, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), 1)
            if OUTSIDE_SPEC in line]
    assert not hits, "cite a docs/ section instead:\n" + "\n".join(hits)


@pytest.mark.parametrize(("heading", "anchor"), [
    ("11. Reward", "11-reward"),
    ("6. Terminal states", "6-terminal-states"),
    ("`aamcm agent`", "aamcm-agent"),
    ("Penalty (δT_population)", "penalty-δt_population"),
    ("Curriculum, evaluation and checkpoints", "curriculum-evaluation-and-checkpoints"),
    ("4. The observation vector (generated)", "4-the-observation-vector-generated"),
    ("### `sacd-a` and `d2mav-a`".lstrip("# "), "sacd-a-and-d2mav-a"),
])
def test_slug_is_githubs(heading, anchor):
    assert slug(heading) == anchor


def test_a_broken_reference_is_caught(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text("# Title\n\n## 2. A section\n\n```\n# not a heading\n```\n## 2. A section\n")
    assert anchors(doc) == {"title", "2-a-section", "2-a-section-1"}
    assert "not-a-heading" not in anchors(doc)
    assert DOC_REF.findall("see docs/model.md#11-reward.") == [("model.md", "11-reward")]
    assert MD_LINK.findall("[m](model.md#9-hazards) and [h](https://x.org/a.md)") == [("model.md", "9-hazards")]
