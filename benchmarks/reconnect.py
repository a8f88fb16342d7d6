"""How fast a deployment notices a lost sim server and carries on when it is back (docs/deploy.md, "Faults").

    python -m benchmarks.reconnect [--runs 3] [--direct]

Starts an ``aamcm router`` (or, with ``--direct``, no router: the host and the recorder connect to the sim),
a recorder, one agent host and a sim on loopback; SIGKILLs the sim some steps into its episode, starts it
again, and times (wall clock, from the log lines) how long the host and the recorder take to say the server
is lost, and how long the host takes to claim again once the new server runs. Prints one JSON line:
medians and maxima over ``--runs`` [s].
"""

from __future__ import annotations

import argparse
import json
import signal
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from sim_server import launch


def _wait(log: Path, text: str, timeout: float = 60.0, count: int = 1) -> float:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and log.read_text().count(text) >= count:
            return time.monotonic()
        time.sleep(0.005)
    raise TimeoutError(f"{text!r} not in {log} after {timeout} s")


def one_run(tmp: Path, direct: bool) -> dict[str, float]:
    port = launch.free_port()
    ep = launch.endpoint(port)
    procs: list[subprocess.Popen] = []

    def start(name: str, args: list[str]) -> Path:
        log = tmp / f"{name}.log"
        with open(log, "w") as f:
            procs.append(launch.start(args, stdout=f, stderr=subprocess.STDOUT))
        return log

    episode = ["--window-h", "0.25", "--fleet", "10", "--wait-hosts", "1", "--exit-at-end"]
    sim_args = ["sim", "--sim-id", "b1", *(["--listen", ep] if direct else ["--connect", ep]), *episode]
    try:
        if not direct:
            _wait(start("router", ["router", "--listen", ep]), "listening")
        rec = start("record", ["record", "--sim-id", "b1", "--connect", ep, "--out", str(tmp / "b.mcap"),
                               "--until-end", "--timeout", "60"])
        host = start("host", ["agent", "--sim-id", "b1", "--connect", ep, "--kind", "scripted:delay=0.03",
                              "--host-id", "h1", "--timeout", "60"])
        if not direct:
            _wait(rec, "aamcm record: recording")
        first = start("sim1", sim_args)
        _wait(host, "claimed")
        time.sleep(1.0)  # ~30 steps
        procs[-1].send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        t_host = _wait(host, "lost the sim server")
        t_rec = _wait(rec, "lost the sim server")
        t_start = time.monotonic()
        start("sim2", sim_args)
        t_back = _wait(host, "claimed", count=2)
        _wait(first.parent / "sim2.log", "steps 180", timeout=120)
        return {"host_notices_s": t_host - t_kill, "recorder_notices_s": t_rec - t_kill,
                "claimed_again_after_restart_s": t_back - t_start}
    finally:
        for p in reversed(procs):
            launch.stop(p, timeout=3)


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.reconnect", description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--direct", action="store_true", help="no router: host and recorder connect to the sim")
    a = ap.parse_args()
    runs = []
    for _ in range(a.runs):
        with tempfile.TemporaryDirectory() as d:
            runs.append(one_run(Path(d), a.direct))
    out: dict[str, object] = {"benchmark": "reconnect", "topology": "direct" if a.direct else "router",
                              "runs": a.runs}
    for k in runs[0]:
        v = [r[k] for r in runs]
        out[k] = {"median": round(statistics.median(v), 3), "max": round(max(v), 3)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
