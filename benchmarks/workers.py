"""One measurement in a fresh one-threaded Python: the benchmarks that compare the code of two trees (now and a
baseline commit) run their own worker mode with the tree on PYTHONPATH and read back its last stdout line, JSON."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any


def run_json_worker(script: str | Path, argv: list[str], pythonpath: Path, what: str) -> dict[str, Any]:
    """``python SCRIPT ARGV...`` with ``pythonpath`` first and one BLAS/OpenMP thread; the parsed last line of its
    stdout. A failed worker ends the benchmark with its stderr (``what`` names it)."""
    env = {**os.environ, "PYTHONPATH": str(pythonpath), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, str(Path(script).resolve()), *argv], env=env, capture_output=True,
                         text=True, check=False)
    if res.returncode:
        raise SystemExit(f"benchmark worker for {what} failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])
