"""A large fleet in realtime mode: does the clock hold pace, and does every aircraft get its action in time?

Starts real processes on loopback: ``aamcm sim --fleet 1000 --window-h 12 --mode realtime --speed 300`` (task
T3) and one heuristic agent host (batched frames) for ``--seconds`` of wall time, then stops the server and
reads its own figures (nothing else listens, so the measurement does not load the machine further):

- ``pace``: the step period the speed asks for (5 s / speed) over the server's mean step period (1.0 = the
  clock holds); the median and p99 of the period;
- ``late_actions``: aircraft that fell back to ``no_action`` because the host's answer missed the step's
  wall-clock deadline, after the first ``--warmup-steps`` steps (process start, the first frames), and in
  all; from the server's fallback log lines, which name the step.

Prints one JSON line.

    python -m benchmarks.realtime_fleet [--fleet 1000] [--speed 300] [--seconds 60] [--warmup-steps 300]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from sim_server.launch import free_port, start_agent, start_sim, stop  # noqa: E402

_FALLBACK = re.compile(r"step (\d+): no action from host \S+ for (\d+) aircraft")


def _cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc), or None."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def measure(fleet: int, speed: float, seconds: float, warmup_steps: int, window_h: float = 12.0) -> dict:
    port = free_port()
    with tempfile.TemporaryDirectory() as d:
        res_path = Path(d) / "results.json"
        log_path = Path(d) / "sim.log"
        with open(log_path, "w") as log:
            sim = start_sim("rt", port, "--fleet", str(fleet), "--window-h", str(window_h), "--mode", "realtime",
                            "--speed", str(speed), "--wait-hosts", "1", "--task", "T3", "--results", str(res_path),
                            stdout=subprocess.DEVNULL, stderr=log)
            agent = start_agent("rt", port, "heuristic", host_id="rt-h", stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
            try:
                t0 = time.monotonic()
                while time.monotonic() - t0 < seconds and sim.poll() is None:
                    time.sleep(0.5)
                cpu = {"server": _cpu_s(sim.pid), "host": _cpu_s(agent.pid)}
            finally:
                stop(sim)
                stop(agent)
        doc = json.loads(res_path.read_text()) if res_path.exists() else {}
        late = [(int(k), int(n)) for k, n in _FALLBACK.findall(log_path.read_text())]
    timing = doc.get("timing") or {}
    step = timing.get("step_ms") or {}
    target = 5.0 / speed * 1e3
    out: dict = {"fleet": fleet, "speed": speed, "window_h": window_h, "seconds": seconds,
                 "warmup_steps": warmup_steps, "steps": doc.get("steps"),
                 "step_period_target_ms": round(target, 3),
                 "step_period_ms": {k: step.get(k) for k in ("median", "mean", "p99")},
                 "pace": round(target / step["mean"], 4) if step.get("mean") else None,
                 "late_actions": sum(n for k, n in late if k >= warmup_steps),
                 "late_steps": sum(1 for k, _ in late if k >= warmup_steps),
                 "late_actions_including_warmup": sum(n for _, n in late),
                 "exchange_ms": timing.get("exchange_ms"),
                 # CPU time each process used per step (start-up included): what one idle core each would need
                 "cpu_ms_per_step": {k: round(v / doc["steps"] * 1e3, 3) if v is not None and doc.get("steps")
                                     else None for k, v in cpu.items()},
                 "load_average": os.getloadavg()[0],
                 "counters": {k: v for k, v in (doc.get("counters") or {}).items()
                              if k.startswith(("fallback", "actions", "rejected", "steps"))},
                 "errors": doc.get("errors")}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fleet", type=int, default=1000)
    ap.add_argument("--speed", type=float, default=300.0)
    ap.add_argument("--seconds", type=float, default=60.0, help="wall seconds to run")
    ap.add_argument("--warmup-steps", type=int, default=300, help="first steps not counted")
    ap.add_argument("--window-h", type=float, default=12.0)
    args = ap.parse_args()
    print(json.dumps(measure(args.fleet, args.speed, args.seconds, args.warmup_steps, args.window_h)))


if __name__ == "__main__":
    main()
