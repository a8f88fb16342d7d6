"""Setup costs of the ground-risk model: building the ballistic table, and one batched impact lookup.

``build_s``: the median wall time of ``--repeat`` builds of ``BallisticTable(BallisticConfig())`` (the RK4
integration of every initial speed down to h_max, done once per process when the first T5 simulation is
constructed; ``tests/plugins/test_ballistic.py`` checks that it is built only once). ``lookup_us_per_aircraft``:
one vectorised ``lookup`` of 100 aircraft (a fleet), per aircraft. The table's build used to be checked by a
wall-clock threshold in the tests (< 0.5 s); it is measured here instead. Prints one JSON line.

    python -m benchmarks.ballistic_table [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from plugins.ballistic import BallisticConfig, BallisticTable  # noqa: E402


def measure(repeat: int = 5, n_lookup: int = 100, lookups: int = 2000) -> dict:
    """Build the default table ``repeat`` times and time ``lookups`` lookups of ``n_lookup`` aircraft."""
    builds = []
    table = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        table = BallisticTable(BallisticConfig())
        builds.append(time.perf_counter() - t0)
    rng = np.random.default_rng(0)
    alt = rng.uniform(300.0, 1600.0, n_lookup)
    speed = rng.uniform(2.5, 90.0, n_lookup)
    t0 = time.perf_counter()
    for _ in range(lookups):
        table.lookup(alt, speed)
    per = (time.perf_counter() - t0) / (lookups * n_lookup)
    return {"build_s": round(statistics.median(builds), 4), "build_s_min": round(min(builds), 4),
            "repeat": repeat, "table_shape": list(table.distance.shape),
            "lookup_us_per_aircraft": round(per * 1e6, 3), "lookup_batch": n_lookup}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print(json.dumps(measure(args.repeat)))


if __name__ == "__main__":
    main()
