"""Run one ``aamcm`` command in this process, as a shell would see it: exit status, stdout, stderr.

A fresh interpreter per bad-argument case costs the start-up and the imports (numpy, the compiled kernel,
zenoh, sometimes torch) every time; the command's own entry point, ``sim_server.cli.main``, is the same code
the console script runs (``tests/integration/test_fail_well.py`` runs the console script itself). Log records
go to stderr with the format ``main`` configures in a fresh process."""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass

import pytest

from sim_server.cli import main


@dataclass
class CliResult:
    returncode: int
    stdout: str
    stderr: str


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> CliResult:
    """``aamcm ARGV...`` in-process; ``capsys`` is the calling test's fixture (its earlier output is dropped)."""
    capsys.readouterr()
    handler = logging.StreamHandler(sys.stderr)  # sys.stderr is capsys's here
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        rc = main(list(argv))
    except SystemExit as e:  # argparse's own usage errors
        rc = e.code if isinstance(e.code, int) else 1
    finally:
        root.removeHandler(handler)
    out = capsys.readouterr()
    return CliResult(int(rc), out.out, out.err)
