"""The compiled kernel's start-up: first use (compile) and every later start (the disk cache).

Runs, twice and in fresh processes, a script that imports the core, builds a T5 ``Simulation`` and flies three
steps, with ``NUMBA_CACHE_DIR`` pointing at an empty temporary folder: the first run compiles the kernels and
writes the cache there, the second loads them. Prints one JSON line (wall and CPU seconds of each run, the
cache's size).

    python -m benchmarks.kernel_startup
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PROBE = """
import time
t0 = time.perf_counter()
import numpy as np
from sim_server.core.simulation import EpisodeSpec, Simulation
from sim_server.core.tasks import task_config
t1 = time.perf_counter()
sim = Simulation(task_config("T5"), episodes=[EpisodeSpec(0, 0)])
t2 = time.perf_counter()
rng = np.random.default_rng(0)
for _ in range(3):
    sim.observe()
    sim.step(rng.integers(-1, 7, sim.state.n))
t3 = time.perf_counter()
print(f"{t1 - t0:.3f} {t2 - t1:.3f} {t3 - t2:.3f}")
"""

ROOT = Path(__file__).resolve().parents[1]


def run(cache: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    imp, build, steps = (float(x) for x in out.stdout.split())
    return {"wall_s": round(wall, 2), "cpu_s": round(after.ru_utime + after.ru_stime - before.ru_utime
                                                     - before.ru_stime, 2),
            "import_s": imp, "build_s": build, "first_steps_s": steps}


def main() -> None:
    with tempfile.TemporaryDirectory() as cache:
        first = run(cache)
        cached = run(cache)
        files = list(Path(cache).rglob("*.nb*"))
        size = sum(f.stat().st_size for f in files)
    print(json.dumps({"first_use": first, "cached": cached, "cache_files": len(files),
                      "cache_bytes": size, "load_average": round(os.getloadavg()[0], 2)}))


if __name__ == "__main__":
    main()
