"""One measurement in a fresh one-threaded Python: the benchmarks that compare the code of two trees (now and a
baseline commit) run their own worker mode with the tree on PYTHONPATH and read back its last stdout line, JSON."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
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


def matmul_gflops(seconds: float = 1.0) -> float:
    """This core's float32 rate [GFLOP/s] on a 4,096 × 256 by 256 × 256 matrix product (torch, one thread): the
    best rate the networks' dense layers can reach here, what the benchmarks' arithmetic floors divide by."""
    import torch

    torch.set_num_threads(1)
    a, b = torch.randn(4096, 256), torch.randn(256, 256)
    a @ b
    n, t0 = 0, time.process_time()
    while time.process_time() - t0 < seconds:
        a @ b
        n += 1
    return 2 * 4096 * 256 * 256 * n / (time.process_time() - t0) / 1e9
