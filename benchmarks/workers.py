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


MATMUL_PATHS = ("aten", "onednn", "onednn-bf16")
"""The kernels a dense layer's product can run on here: ``aten`` is what torch runs for ``a @ b`` in float32 (MKL's
SGEMM in this build), ``onednn`` the same float32 product through oneDNN (``torch.ops.mkldnn._linear_pointwise``,
the op inductor's CPU fusions call), ``onednn-bf16`` the product of bfloat16 copies (torch sends bfloat16 products to
oneDNN; float32 accumulation, 8-bit mantissas in)."""


def matmul_gflops(seconds: float = 1.0, path: str = "aten") -> float | None:
    """This core's rate [GFLOP/s] on a 4,096 × 256 by 256 × 256 matrix product (torch, one thread) on one of
    :data:`MATMUL_PATHS`: what the benchmarks' arithmetic floors divide by. ``None`` when this torch has no such
    kernel (a build without oneDNN)."""
    import torch

    if path not in MATMUL_PATHS:
        raise ValueError(f"unknown matrix-product path {path!r}; expected one of {', '.join(MATMUL_PATHS)}")
    torch.set_num_threads(1)
    a, b = torch.randn(4096, 256), torch.randn(256, 256)
    if path != "aten" and not torch.backends.mkldnn.is_available():
        return None
    if path == "onednn":
        if not hasattr(torch.ops.mkldnn, "_linear_pointwise"):
            return None
        w = b.t().contiguous()  # linear's (out, in) weight: a @ b = a @ wᵀ

        def product() -> Any:
            return torch.ops.mkldnn._linear_pointwise(a, w, None, "none", [], "")
    else:  # torch's own product: MKL in float32, oneDNN for bfloat16 operands
        if path == "onednn-bf16":
            a, b = a.bfloat16(), b.bfloat16()

        def product() -> Any:
            return a @ b
    product()
    n, t0 = 0, time.process_time()
    while time.process_time() - t0 < seconds:
        product()
        n += 1
    return 2 * 4096 * 256 * 256 * n / (time.process_time() - t0) / 1e9


def matmul_rates(seconds: float = 1.0) -> dict[str, float | None]:
    """:func:`matmul_gflops` of every path of :data:`MATMUL_PATHS`, rounded to 0.1 GFLOP/s."""
    rates = {path: matmul_gflops(seconds, path) for path in MATMUL_PATHS}
    return {path: None if r is None else round(r, 1) for path, r in rates.items()}
