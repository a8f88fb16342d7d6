"""The import layers of docs/design.md#layers: the import-linter contracts of pyproject.toml hold, every module
of ours has a layer, and an import that points the wrong way breaks them.

import-linter reads the sources (it builds the import graph from the files, importing nothing of ours), so a
copy of the packages in a temporary folder can be broken on purpose without touching the tree.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

pytest.importorskip("importlinter")

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("protocol", "sim_server", "plugins", "agent_client")
LINT = "from importlinter.cli import lint_imports_command; lint_imports_command()"


def _lint(root: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` on the packages and the pyproject.toml under ``root`` (no cache written)."""
    env = {**os.environ, "PYTHONPATH": str(root), "NO_COLOR": "1", "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-c", LINT, "--no-cache", "--no-logo", "--config",
                           str(root / "pyproject.toml")], cwd=root, env=env, capture_output=True, text=True,
                          timeout=120)


def _layer_modules(pyproject: Path) -> set[str]:
    """The modules named by the layers of the contract ``layers``."""
    cfg = tomllib.loads(pyproject.read_text())["tool"]["importlinter"]
    (layers,) = [c["layers"] for c in cfg["contracts"] if c.get("id") == "layers"]
    return {m.strip() for layer in layers for m in layer.replace("|", ":").split(":")}


def unplaced_modules(root: Path) -> list[str]:
    """Modules of our packages under ``root`` that no layer of the contract ``layers`` covers (the module itself or
    a package above it); the package roots themselves hold only re-exports and need none."""
    placed = _layer_modules(root / "pyproject.toml")
    missing = []
    for pkg in PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            if len(parts) < 2 and parts[0] not in placed:
                continue  # a package root: its children are placed one by one
            names = {".".join(parts[:i]) for i in range(1, len(parts) + 1)}
            if not names & placed:
                missing.append(".".join(parts))
    return missing


def _copy_tree(dst: Path) -> Path:
    """The Python sources of our packages and pyproject.toml, copied under ``dst`` (no data files)."""
    def data_files(folder: str, names: list[str]) -> list[str]:
        return [n for n in names if n == "__pycache__" or not (n.endswith(".py") or (Path(folder) / n).is_dir())]

    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=data_files)
    shutil.copy2(ROOT / "pyproject.toml", dst / "pyproject.toml")
    return dst


def test_the_import_contracts_hold() -> None:
    res = _lint(ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "0 broken" in res.stdout


def test_every_module_has_a_layer() -> None:
    missing = unplaced_modules(ROOT)
    assert not missing, f"add to a layer of the 'layers' contract in pyproject.toml: {', '.join(missing)}"


def test_the_design_document_draws_every_module() -> None:
    doc = (ROOT / "docs" / "design.md").read_text()
    section = doc[doc.index("\n## Layers\n"):]
    section = section[:section.index("\n## ", 1)]
    missing = [str(f.relative_to(ROOT)) for pkg in PACKAGES for f in sorted((ROOT / pkg).rglob("*.py"))
               if f"| `{f.relative_to(ROOT)}` |" not in section]
    assert not missing, f"docs/design.md#layers: add to the drawing, each with its one job: {', '.join(missing)}"


def test_an_import_pointing_the_wrong_way_breaks_the_contracts(tmp_path: Path) -> None:
    root = _copy_tree(tmp_path)
    forbidden = {  # file -> the import it gains
        "sim_server/server.py": "import agent_client",  # the shell imports the agents
        "protocol/keys.py": "import sim_server.core.geo",  # the wire imports the core
        "sim_server/core/geo.py": "import sim_server.frames",  # the core imports the shell
        "agent_client/wire.py": "import sim_server.cli.common",  # the agents import the command line
    }
    for rel, line in forbidden.items():
        with open(root / rel, "a") as f:
            f.write(f"\n{line}  # pointing the wrong way\n")
    (root / "sim_server" / "newcomer.py").write_text('"""A module nobody placed."""\n')
    res = _lint(root)
    out = res.stdout + res.stderr
    assert res.returncode != 0, out
    for importer, imported in (("sim_server.server", "agent_client"), ("protocol.keys", "sim_server.core.geo"),
                               ("sim_server.core.geo", "sim_server.frames"),
                               ("agent_client.wire", "sim_server.cli.common")):
        assert f"{importer} -> {imported}" in out, (importer, imported, out)
    assert "sim_server.newcomer" in unplaced_modules(root)
