"""Suite-wide settings: the test helper modules (``tests/<dir>/*kit.py``, ``tests/scenario_example.py``: every
module of the suite that is neither a test module nor a conftest) get pytest's assert rewriting like the test
modules, so that their checks still run, with full messages, under ``python -O`` (a plain ``assert`` in a
helper is stripped there, and every test that relies on it would pass vacuously)."""

from pathlib import Path

import pytest

_HERE = Path(__file__).parent
HELPERS = sorted(
    ".".join(("tests", *p.relative_to(_HERE).with_suffix("").parts))
    for p in _HERE.rglob("*.py")
    if not p.name.startswith(("test_", "conftest", "__init__")) and "__pycache__" not in p.parts
)
pytest.register_assert_rewrite(*HELPERS)
