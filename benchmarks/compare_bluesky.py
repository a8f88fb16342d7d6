"""aamcm's core beside BlueSky 1.1.1, measured in one run on this machine, as ratios.

Both fly 100 aircraft with DT 1 s and no conflict detection; BlueSky runs detached in a fresh
subprocess (its singletons allow one init per process), aamcm runs one T5 episode (observations built
at every decision step) and a batch of 32. Prints one JSON line.

    pip install 'aamcm[bench]'   # bluesky-simulator==1.1.1
    python -m benchmarks.compare_bluesky [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics

from benchmarks.bluesky_reference import measure_bluesky_subprocess
from benchmarks.sim_throughput import measure


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="BlueSky runs (median taken)")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--hours", type=float, default=3.0)
    args = ap.parse_args()
    bs_runs = [measure_bluesky_subprocess(n_aircraft=100, sim_seconds=1800.0, dt=1.0) for _ in range(args.repeat)]
    bluesky = statistics.median(r["aircraft_s_per_s"] for r in bs_runs)
    bluesky_cpu = statistics.median(r["aircraft_s_per_cpu_s"] for r in bs_runs)
    single = measure(1, args.hours)
    batched = measure(args.batch, args.hours)
    print(json.dumps({
        "bluesky_aircraft_s_per_s": round(bluesky),
        "bluesky_version": bs_runs[0]["bluesky_version"],
        "aamcm_single_aircraft_s_per_s": single["aircraft_s_per_s"],
        "aamcm_batched_aircraft_s_per_s": batched["aircraft_s_per_s"],
        "ratio_single_vs_bluesky": round(single["aircraft_s_per_s"] / bluesky, 2),
        "ratio_batched_vs_bluesky": round(batched["aircraft_s_per_s"] / bluesky, 2),
        # per CPU second of each process: what a machine that others share cannot take from the wall-clock rate
        "cpu": {"bluesky": round(bluesky_cpu), "aamcm_single": single["aircraft_s_per_cpu_s"],
                "aamcm_batched": batched["aircraft_s_per_cpu_s"],
                "ratio_single": round(single["aircraft_s_per_cpu_s"] / bluesky_cpu, 2),
                "ratio_batched": round(batched["aircraft_s_per_cpu_s"] / bluesky_cpu, 2)},
        "load_average": round(os.getloadavg()[0], 2),
        "targets": {"single": 1_500_000, "batched": 10_000_000, "ratio_single": 10, "ratio_batched": 60},
    }))


if __name__ == "__main__":
    main()
