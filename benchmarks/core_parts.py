"""Where one decision step of the core goes: CPU time per part, one episode and a batch of 32 (task T5).

Wraps the parts of a ``Simulation`` (physics substeps, observation, rewards, flights ending, spawning, the
flight log, each plugin's ``update``) with CPU-time accumulators after 300 warm-up steps and flies 1,000
steps with an observation every step. The parts nest (flights end inside the substeps and the plugins), so
they do not add up to the total. Works on any version of the core (it skips the parts a version lacks).
Prints one JSON line [µs per step].

    python -m benchmarks.core_parts [--batch 32] [--steps 1000]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import defaultdict

os.environ.setdefault("OMP_NUM_THREADS", "1")

from sim_server.core.simulation import EpisodeSpec, Simulation  # noqa: E402
from sim_server.core.tasks import task_config  # noqa: E402

PARTS = ("apply_actions", "_substeps", "_physics", "_rewards", "_spawn_due", "_spawned", "_after_spawn",
         "_record_track", "terminate", "_build_obs")


def measure(batch: int, steps: int) -> dict:
    sim = Simulation(task_config("T5"), episodes=[EpisodeSpec(0, d) for d in range(batch)])
    for _ in range(300):
        sim.step()
    acc: dict[str, float] = defaultdict(float)

    def timed(label, f):
        def w(*a, **k):
            c = time.process_time()
            try:
                return f(*a, **k)
            finally:
                acc[label] += time.process_time() - c
        return w

    for name in PARTS:
        if hasattr(sim, name):
            setattr(sim, name, timed(name, getattr(sim, name)))
    sim.log.add = timed("log.add", sim.log.add)
    for p in sim.plugins:
        if p.update is not None:
            object.__setattr__(p, "update", timed(f"update {p.name}", p.update))
    airborne = 0
    c0 = time.process_time()
    for _ in range(steps):
        sim.observe()
        airborne += int(sim.state.active.sum())
        sim.step()
    total = time.process_time() - c0
    return {"episodes": batch, "airborne_mean": round(airborne / steps, 1),
            "step_us": round(total / steps * 1e6, 1),
            "parts_us": {k: round(v / steps * 1e6, 1) for k, v in sorted(acc.items(), key=lambda x: -x[1])}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--steps", type=int, default=1000)
    args = ap.parse_args()
    print(json.dumps({"single": measure(1, args.steps), "batched": measure(args.batch, args.steps),
                      "load_average": round(os.getloadavg()[0], 2)}))


if __name__ == "__main__":
    main()
