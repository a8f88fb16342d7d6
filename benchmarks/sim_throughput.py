"""Throughput of the simulation core, in simulated aircraft-seconds per wall-second.

``single_episode_aircraft_s_per_s``: one 3-h T5 episode of the default scenario (fleet 100, about 80
airborne on average), observations built at every decision step, one core. ``batched_aircraft_s_per_s``:
32 such episodes (32 traffic days) stepped together in one set of arrays. Aircraft-seconds count airborne
aircraft only. Prints one JSON line.

    python -m benchmarks.sim_throughput [--batch 32] [--hours 3]
"""

from __future__ import annotations

import argparse
import json
import os
import time

# one core: the figure is per core, and BLAS threads would only add noise
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from sim_server.core.scenario import load_scenario  # noqa: E402
from sim_server.core.simulation import EpisodeSpec, Simulation  # noqa: E402
from sim_server.core.tasks import task_config  # noqa: E402


def measure(batch: int = 1, hours: float = 3.0, task: str = "T5", seed: int = 0) -> dict:
    """Fly ``batch`` episodes of ``hours`` together with no_action everywhere; return the figures."""
    scenario = load_scenario("nyc")
    cfg = task_config(task, **{"traffic.window_h": hours})
    sim = Simulation(cfg, scenario, [EpisodeSpec(seed, day) for day in range(batch)])
    airborne = 0
    t0 = time.perf_counter()
    c0 = time.process_time()
    while not sim.done.all():
        sim.observe()
        airborne += int(sim.state.active.sum())
        sim.step()
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    ac_s = airborne * cfg.decision_dt_s
    # the CPU-time rate is what one idle core would give: on a machine shared with other jobs the wall-clock
    # rate also measures how much of a core the scheduler gave us
    return {"episodes": batch, "wall_s": round(wall, 3), "cpu_s": round(cpu, 3), "aircraft_s": ac_s,
            "mean_airborne_per_episode": round(airborne / sim.k / batch, 1),
            "aircraft_s_per_s": round(ac_s / wall), "aircraft_s_per_cpu_s": round(ac_s / cpu)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--hours", type=float, default=3.0)
    args = ap.parse_args()
    single = measure(1, args.hours)
    batched = measure(args.batch, args.hours)
    print(json.dumps({
        "single_episode_aircraft_s_per_s": single["aircraft_s_per_s"],
        "batched_aircraft_s_per_s": batched["aircraft_s_per_s"],
        "single": single,
        "batched": batched,
        "targets": {"single": 1_500_000, "batched": 10_000_000},
        "reference": "BlueSky 1.1.1: ~156k aircraft-s/s (python -m benchmarks.compare_bluesky measures it)",
    }))


if __name__ == "__main__":
    main()
