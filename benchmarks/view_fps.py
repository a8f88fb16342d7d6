"""Update cost of the viewer page: frames per second it sustains at 100 and 1,000 aircraft, in real Chromium.

    PYTHONPATH=. python benchmarks/view_fps.py [--aircraft 100,1000] [--seconds 5] [--rates 10,60]
                                               [--repeat 3] [--render-aircraft 100]

Prints ONE JSON line. Each (aircraft, rate) runs ``--repeat`` times; the run that drew the most frames is
reported, with every run's ``drawn_fps`` and ``page_ms_total`` beside it (the machine is shared: the best run is
the least disturbed one). A synthetic feed stands in for the sim: ``--aircraft`` aircraft on circles over the
``nyc`` scenario (T5 scene: vertiports, corridors, hazards, population), owned by four hosts; every tick it
builds a protocol ``Frame``, encodes and decodes it (the live source's path), and the viewer's own
:class:`~sim_server.view.server.ViewServer` pushes the update to a page in headless Debian Chromium
(``/usr/bin/chromium``, as the tests drive it) at the offered rate ``--rates`` (10 Hz: the command line's cap;
60 Hz: more than the page can draw, to see what it sustains). Reported per (aircraft, rate):

* ``drawn_fps``: pictures the page drew per second (the page draws once per animation frame, with the latest
  update); ``updates_per_s``: updates it received and applied;
* ``page_ms``: the page's own time per update: JSON parse, apply (trails, positions), draw (canvas calls and
  the raster they cause: the benchmark reads one pixel back after each draw), measured with
  ``performance.now()`` in the page; ``sustainable_fps`` = 1000 / their sum;
* ``server_ms_per_tick``: the Python side per update (frame encode + strict decode + JSON);
  ``kb_per_update``: the JSON pushed per update.

``env_render_ms``: for comparison, one ``render()`` of ``CMParallelEnv(render_mode="rgb_array")`` (matplotlib
Agg, 640 x 640) with ``--render-aircraft`` aircraft of fleet.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from protocol import Frame, decode, encode
from sim_server.core.features import OBS_DIM
from sim_server.episode import build_config
from sim_server.view.feed import Feed
from sim_server.view.server import ViewServer

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
HOSTS = ("h1", "h2", "h3", "")


class SyntheticFeed:
    """A viewer source: ``n`` aircraft circling over the scenario, one new frame per tick."""

    mode = "live"

    def __init__(self, n: int, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.n = n
        self.feed = Feed("live", "bench")
        self.feed.set_scene_from({"config": build_config("T5").to_dict(), "seed": 0, "day": 0}, "bench")
        self.feed.alive = set(HOSTS[:-1])
        c = self.feed.scene["center"]
        self.c_lat, self.c_lon = c
        self.r = rng.uniform(2_000, 25_000, n)  # [m]
        self.phase = rng.uniform(0, 2 * math.pi, n)
        self.omega = 40.0 / self.r * rng.choice([-1.0, 1.0], n)  # 40 m/s on the circle [rad/s]
        self.energy = rng.uniform(20, 250, n)
        self.pc = 10 ** rng.uniform(-8, -2, n)
        self.owners = [HOSTS[i % len(HOSTS)] for i in range(n)]
        self.acids = [f"AC{i:04d}" for i in range(n)]
        self.step = 0
        self.encode_s = 0.0

    def frame(self) -> Frame:
        t = self.step * 5.0
        a = self.phase + self.omega * t
        x, y = self.r * np.cos(a), self.r * np.sin(a)
        lat = self.c_lat + y / 111_320.0
        lon = self.c_lon + x / (111_320.0 * math.cos(math.radians(self.c_lat)))
        hdg = (np.degrees(np.arctan2(-np.sin(a), np.cos(a))) * np.sign(self.omega) + 360) % 360
        n = self.n
        z = np.zeros(n)
        e = np.maximum(self.energy - 0.5 * self.step * 5 / 60, 0)
        return Frame(step=self.step, t=t, acids=self.acids, flights=[f"{a}.0" for a in self.acids],
                     obs=np.zeros((n, OBS_DIM), np.float32), lat=lat, lon=lon, alt_m=z + 600, heading_deg=hdg,
                     tas_mps=z + 40, gs_mps=z + 40, energy_kwh=e, energy_rate_kw=z + 400, p_casualty=self.pc,
                     types=["UAM-A"] * n, origins=["JRA"] * n, destinations=["LGA"] * n, targets=["LGA"] * n,
                     modes=["route"] * n, owners=self.owners, episode=1)

    def start(self) -> None:
        pass

    def tick(self) -> dict[str, Any] | None:
        payload = encode(self.frame(), "bench", check=False)
        self.feed.on_frame(decode(payload, Frame, sim="bench"))
        self.step += 1
        return self.feed.update()

    def snapshot(self) -> dict[str, Any]:
        return self.feed.snapshot()

    def aircraft(self, acid: str) -> dict[str, Any] | None:
        return None

    def command(self, body: dict[str, Any]) -> dict[str, Any]:
        return {"ok": False, "error": "synthetic feed"}

    def close(self) -> None:
        pass


def measure(n: int, rate: float, seconds: float, page) -> dict[str, Any]:
    src = SyntheticFeed(n)
    server = ViewServer(src, port=0, rate_hz=rate)
    server.start()
    try:
        page.goto(server.url)
        ready = f"window.aamcmView && window.aamcmView.frame && window.aamcmView.frame.acid.length === {n}"
        page.wait_for_function(ready, timeout=60_000)
        page.evaluate("window.aamcmView.syncTiming = true")  # draw time includes the canvas raster
        page.wait_for_timeout(1000)  # warm up (JIT, first layout)
        s0 = page.evaluate("JSON.stringify(window.aamcmView.stats)")
        t0, ticks0, tick_s0 = time.perf_counter(), server.ticks, server.tick_s
        page.wait_for_timeout(int(seconds * 1000))
        s1 = page.evaluate("JSON.stringify(window.aamcmView.stats)")
        dt = time.perf_counter() - t0
        ticks, tick_s = server.ticks - ticks0, server.tick_s - tick_s0
        drawn = int(page.evaluate("document.body.dataset.drawn"))
    finally:
        server.close()
    a, b = json.loads(s0), json.loads(s1)
    upd = b["updates"] - a["updates"]
    draws = b["draws"] - a["draws"]
    per = {k: (b[f"{k}Ms"] - a[f"{k}Ms"]) / max(1, upd if k != "draw" else draws) for k in ("parse", "apply", "draw")}
    total = per["parse"] + per["apply"] + per["draw"]
    return {"aircraft": n, "offered_hz": rate, "drawn": drawn, "drawn_fps": round(draws / dt, 1),
            "updates_per_s": round(upd / dt, 1), "page_ms": {k: round(v, 2) for k, v in per.items()},
            "page_ms_total": round(total, 2), "sustainable_fps": round(1000.0 / total, 1) if total > 0 else None,
            "server_ms_per_tick": round(1000 * tick_s / max(1, ticks), 2),
            "kb_per_update": round((b["bytes"] - a["bytes"]) / max(1, upd) / 1024, 1)}


def env_render_ms(fleet: int, repeat: int = 20) -> dict[str, Any]:
    from agent_client.envs import parallel_env

    env = parallel_env("T5", overrides={"traffic.fleet_size": fleet}, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(240):  # 20 minutes: the traffic is up
        env.step({a: 5 for a in env.agents})
    env.render()
    t0 = time.perf_counter()
    for _ in range(repeat):
        env.render()
    ms = (time.perf_counter() - t0) / repeat * 1000
    n = len(env.agents)
    env.close()
    return {"fleet": fleet, "airborne": n, "ms": round(ms, 1)}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--aircraft", default="100,1000")
    p.add_argument("--rates", default="10,60")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--repeat", type=int, default=3, help="runs per (aircraft, rate); the best is summarised")
    p.add_argument("--render-aircraft", type=int, default=100, help="fleet of the env render timing (0: skip)")
    args = p.parse_args(argv)
    if not Path(CHROMIUM).exists():
        raise SystemExit(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    version = subprocess.run([CHROMIUM, "--version"], capture_output=True, text=True).stdout.strip().split("\n")[0]
    results = []
    with tempfile.TemporaryDirectory() as prof, sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(prof, executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True,
                                                    viewport={"width": 1300, "height": 850})
        try:
            page = ctx.new_page()
            for n in [int(x) for x in args.aircraft.split(",")]:
                for rate in [float(x) for x in args.rates.split(",")]:
                    runs = [measure(n, rate, args.seconds, page) for _ in range(args.repeat)]
                    best = max(runs, key=lambda r: r["drawn_fps"])
                    results.append({**best, "drawn_fps_runs": [r["drawn_fps"] for r in runs],
                                    "page_ms_total_runs": [r["page_ms_total"] for r in runs],
                                    "page_ms_total_min": min(r["page_ms_total"] for r in runs)})
        finally:
            ctx.close()
    out: dict[str, Any] = {"bench": "view_fps", "chromium": version, "viewport": [1300, 850],
                           "python": platform.python_version(), "load_1min": round(os.getloadavg()[0], 2),
                           "cpus": os.cpu_count(), "results": results}
    if args.render_aircraft:
        out["env_render_ms"] = env_render_ms(args.render_aircraft)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
