"""Reference throughput of BlueSky 1.1.1, to compare aamcm's numbers against.

BlueSky runs in-process in *detached* mode (``bluesky.init(mode='sim', detached=True)``):
no server, no ZeroMQ node, no sockets. The scenario is ``n_aircraft`` aircraft spread over a
New-York-sized box at 1000-5000 ft and 60-150 kt, each with a route long enough that LNAV stays
engaged for the whole run, conflict detection off (``CDMETHOD OFF``) and a base timestep ``DT``.
The timed part is a bare ``bs.sim.step()`` loop: ``Simulation.step`` never sleeps (the real-time
pacing lives in ``Simulation.update``), so this is BlueSky running as fast as it can.

BlueSky keeps its state in module-level singletons (``bs.traf``, ``bs.sim``, ...), so one process
can be initialised only once: use :func:`measure_bluesky_subprocess` for repeated measurements.

Command line (prints one JSON line on stdout, everything BlueSky says goes to stderr)::

    python -m benchmarks.bluesky_reference --json
    python -m benchmarks.bluesky_reference --repeat 5 --n-aircraft 100 --sim-seconds 600 --dt 1

Needs the benchmark extra: ``pip install 'aamcm[bench]'`` (``bluesky-simulator==1.1.1``).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = [
    "BlueSkyNotInstalledError",
    "INSTALL_HINT",
    "bluesky_version",
    "measure_bluesky",
    "measure_bluesky_subprocess",
]

INSTALL_HINT = "install the benchmark extra: pip install 'aamcm[bench]'"
EXPECTED_VERSION = "1.1.1"
DISTRIBUTION = "bluesky-simulator"

# Exit status of the command line when BlueSky is missing, so the parent can tell it apart.
_EXIT_NOT_INSTALLED = 3

# Scenario: a box around Manhattan, roughly 33 km (N-S) x 34 km (E-W).
NYC_CENTRE = (40.7128, -74.0060)
NYC_HALF_SPAN_DEG = (0.15, 0.20)  # (lat, lon)
ALT_FT = (1000.0, 5000.0)
SPD_KT = (60.0, 150.0)
# The OpenAP rotorcraft closest to an eVTOL (Eurocopter EC135). Its envelope caps speed at
# 71.95 m/s (~140 kt), so the fastest requested speeds get clipped by the performance limits.
DEFAULT_ACTYPE = "EC35"

_KT = 0.514444  # m/s per knot
_R_EARTH = 6_371_000.0


class BlueSkyNotInstalledError(ImportError):
    """BlueSky (PyPI ``bluesky-simulator``) is not importable in the benchmark's interpreter."""

    def __init__(self, detail: str = ""):
        super().__init__(INSTALL_HINT + (f" ({detail})" if detail else ""))


def bluesky_version() -> str:
    """Installed version of ``bluesky-simulator``; raises :class:`BlueSkyNotInstalledError`.

    Checks the distribution, not just ``import bluesky``: NSLS-II's unrelated ``bluesky``
    package (experiment orchestration) uses the same import name.
    """
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        raise BlueSkyNotInstalledError(f"{DISTRIBUTION} is not installed") from None


def _import_bluesky():
    version = bluesky_version()
    try:
        import bluesky
    except ImportError as exc:  # pragma: no cover - broken install
        raise BlueSkyNotInstalledError(f"import bluesky failed: {exc}") from exc
    if not callable(getattr(bluesky, "init", None)):  # pragma: no cover - name clash
        raise BlueSkyNotInstalledError(f"'bluesky' at {bluesky.__file__} is not the BlueSky simulator")
    return bluesky, version


def _haversine_m(lat1, lon1, lat2, lon2) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * _R_EARTH * math.asin(math.sqrt(a))


def _bearing_deg(lat1, lon1, lat2, lon2) -> float:
    p1, p2, dl = math.radians(lat1), math.radians(lat2), math.radians(lon2 - lon1)
    x = math.sin(dl) * math.cos(p2)
    y = math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)
    return math.degrees(math.atan2(x, y)) % 360.0


def _turn_deg(hdg_in: float, hdg_out: float) -> float:
    return abs((hdg_out - hdg_in + 180.0) % 360.0 - 180.0)


def _scenario_commands(n_aircraft: int, sim_seconds: float, actype: str, seed: int) -> list[str]:
    """BlueSky stack commands creating the traffic: CRE plus ADDWPTs per aircraft.

    Each route is at least 1.5x the distance the aircraft can fly in ``sim_seconds`` (and has at
    least two waypoints), so LNAV never runs out of route during the timed loop. Legs are >= 2 km
    and turn by at most 90 degrees where the box allows: BlueSky's fly-by logic starts a turn
    ``R tan(turn / 2)`` before the waypoint, so near-reversals on short legs make it skip waypoints
    and finish the route early.
    """
    import numpy as np

    rng = np.random.default_rng(seed)
    (clat, clon), (hlat, hlon) = NYC_CENTRE, NYC_HALF_SPAN_DEG

    def point():
        return clat + rng.uniform(-hlat, hlat), clon + rng.uniform(-hlon, hlon)

    cmds = []
    for i in range(n_aircraft):
        acid = f"BM{i:04d}"
        lat, lon = point()
        alt_ft = rng.uniform(*ALT_FT)
        spd_kt = rng.uniform(*SPD_KT)
        wpts: list[tuple[float, float]] = []
        need_m = 1.5 * spd_kt * _KT * sim_seconds
        have_m, prev, hdg_in = 0.0, (lat, lon), None
        while len(wpts) < 2 or have_m < need_m:
            best = None
            for _ in range(200):
                wp = point()
                leg = _haversine_m(*prev, *wp)
                if leg < 2000.0:
                    continue
                turn = 0.0 if hdg_in is None else _turn_deg(hdg_in, _bearing_deg(*prev, *wp))
                if best is None or turn < best[0]:
                    best = (turn, wp, leg)
                if turn <= 90.0:
                    break
            _, wp, leg = best
            if hdg_in is None:
                hdg0 = _bearing_deg(*prev, *wp)
            hdg_in = _bearing_deg(*prev, *wp)
            wpts.append(wp)
            have_m += leg
            prev = wp
        cmds.append(f"CRE {acid} {actype} {lat:.6f} {lon:.6f} {hdg0:.1f} {alt_ft:.0f} {spd_kt:.1f}")
        for wlat, wlon in wpts:
            cmds.append(f"ADDWPT {acid} {wlat:.6f},{wlon:.6f}")
    return cmds


def _write_settings(workdir: Path, plugins: Sequence[str] | None) -> None:
    """Seed ``workdir/settings.cfg`` from BlueSky's default config (so init does not copy it).

    ``plugins=None`` keeps BlueSky's default ``enabled_plugins = ['area', 'datafeed']``; note that
    DATAFEED (ADS-B feed) starts a daemon thread at init and has a per-step preupdate hook.
    """
    from importlib.resources import files

    cfg = workdir / "settings.cfg"
    if cfg.exists():
        return
    text = files("bluesky.resources").joinpath("default.cfg").read_text()
    text += "\n# --- aamcm benchmark overrides ---\n"
    if plugins is not None:
        text += f"enabled_plugins = {[p.upper() for p in plugins]!r}\n"
    cfg.write_text(text)


def measure_bluesky(
    n_aircraft: int = 100,
    sim_seconds: float = 600.0,
    dt: float = 1.0,
    *,
    actype: str = DEFAULT_ACTYPE,
    seed: int = 0,
    plugins: Sequence[str] | None = (),
    workdir: str | os.PathLike | None = None,
    chatter="stderr",
) -> dict:
    """Run BlueSky in this process, detached, and time ``sim_seconds`` of fast-time stepping.

    Can be called once per process (BlueSky's singletons cannot be re-initialised); use
    :func:`measure_bluesky_subprocess` otherwise.

    Arguments:
        n_aircraft: aircraft created before the timed loop.
        sim_seconds: simulated seconds to run; ``round(sim_seconds / dt)`` steps are timed.
        dt: BlueSky base timestep (``DT`` command). FMS, performance and ASAS timers keep their
            default 1 s intervals.
        actype: aircraft type for OpenAP (default EC35, a rotorcraft).
        seed: seed of the scenario generator.
        plugins: BlueSky plugins to enable (default none); ``None`` = BlueSky's defaults.
        workdir: BlueSky working dir (settings.cfg, navdata cache, output). Default: a fresh
            temporary dir, removed afterwards (BlueSky then re-parses its navdata, ~7 s, untimed).
            Give a persistent dir to reuse the navdata cache.
        chatter: a text stream for BlueSky's prints; ``"stderr"`` (default) is ``sys.stderr`` at
            call time, ``None`` discards them.

    Returns a dict with ``bluesky_version, n_aircraft, sim_seconds, wall_s, steps_per_s,
    aircraft_s_per_s`` (aircraft x simulated seconds per wall second) plus diagnostics
    ``dt, steps, actype, plugins, init_s, setup_s, lnav_active_frac, python, machine``.
    """
    if n_aircraft < 1 or sim_seconds <= 0 or dt <= 0:
        raise ValueError("n_aircraft >= 1, sim_seconds > 0 and dt > 0 are required")
    bs, version = _import_bluesky()
    if getattr(bs, "sim", None) is not None:
        raise RuntimeError("BlueSky is already initialised in this process; use measure_bluesky_subprocess()")
    n_steps = max(1, int(round(sim_seconds / dt)))

    own_tmp = workdir is None
    wd = Path(tempfile.mkdtemp(prefix="aamcm-bluesky-")) if own_tmp else Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    if chatter == "stderr":
        chatter = sys.stderr
    sink = open(os.devnull, "w") if chatter is None else chatter
    try:
        with contextlib.redirect_stdout(sink):
            _write_settings(wd, plugins)
            t0 = time.perf_counter()
            bs.init(mode="sim", detached=True, workdir=str(wd))
            init_s = time.perf_counter() - t0

            from bluesky import stack
            from bluesky.traffic.asas import ConflictDetection

            # Detached mode drops echoes (Node.send is a no-op), which would hide command
            # errors; keep them so a failed setup can say why.
            echoes: list[str] = []

            def _send(topic, data="", to_group=b""):
                if topic in ("ECHO", b"ECHO") and isinstance(data, dict):
                    echoes.append(str(data.get("text", "")))

            bs.net.send = _send

            t0 = time.perf_counter()
            stack.stack(f"DT {dt!r}")
            stack.stack("CDMETHOD OFF")
            for cmd in _scenario_commands(n_aircraft, sim_seconds, actype, seed):
                stack.stack(cmd)
            bs.sim.step()  # state INIT: processes the stack, does not advance time
            bs.sim.fastforward()  # state OP (ffmode only matters to the paced sim.update())
            setup_s = time.perf_counter() - t0

            problems = []
            if bs.traf.ntraf != n_aircraft:
                problems.append(f"{bs.traf.ntraf} aircraft created, wanted {n_aircraft}")
            elif not bs.traf.swlnav.all():
                problems.append(f"LNAV engaged on {int(bs.traf.swlnav.sum())}/{n_aircraft} aircraft")
            if ConflictDetection.selected() is not ConflictDetection:
                problems.append(f"conflict detection is {ConflictDetection.selected().__name__}")
            if bs.sim.state != bs.OP or bs.sim.simt != 0.0:
                problems.append(f"sim state {bs.sim.state}, simt {bs.sim.simt} after setup")
            if problems:
                said = "\n".join(echoes[-20:])
                raise RuntimeError(f"BlueSky setup failed: {'; '.join(problems)}\nBlueSky said:\n{said}")

            step = bs.sim.step
            t0 = time.perf_counter()
            c0 = time.process_time()
            for _ in range(n_steps):
                step()
            wall_s = time.perf_counter() - t0
            cpu_s = time.process_time() - c0

            sim_run = float(bs.sim.simt)
            if not math.isclose(sim_run, n_steps * dt, rel_tol=1e-9, abs_tol=1e-6):
                raise RuntimeError(f"BlueSky advanced {sim_run} s, expected {n_steps * dt} s (DT ignored?)")
            if abs(bs.sim.simdt - dt) > 1e-9:
                raise RuntimeError(f"BlueSky simdt is {bs.sim.simdt}, expected {dt}")
            lnav_frac = float(bs.traf.swlnav.mean())
            ntraf_end = int(bs.traf.ntraf)
    finally:
        if chatter is None:
            sink.close()
        if own_tmp:
            shutil.rmtree(wd, ignore_errors=True)

    if ntraf_end != n_aircraft:
        raise RuntimeError(f"{n_aircraft - ntraf_end} aircraft were deleted during the run")
    return {
        "bluesky_version": version,
        "n_aircraft": n_aircraft,
        "sim_seconds": sim_run,
        "wall_s": wall_s,
        "steps_per_s": n_steps / wall_s,
        "aircraft_s_per_s": n_aircraft * sim_run / wall_s,
        "cpu_s": cpu_s,
        "aircraft_s_per_cpu_s": n_aircraft * sim_run / cpu_s,
        "dt": dt,
        "steps": n_steps,
        "actype": actype,
        "plugins": None if plugins is None else [p.upper() for p in plugins],
        "init_s": init_s,
        "setup_s": setup_s,
        "lnav_active_frac": lnav_frac,
        "python": platform.python_version(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cpus",
    }


def _cli_args(n_aircraft, sim_seconds, dt, actype, seed, plugins, workdir) -> list[str]:
    args = [
        "--n-aircraft",
        str(n_aircraft),
        "--sim-seconds",
        repr(float(sim_seconds)),
        "--dt",
        repr(float(dt)),
        "--actype",
        actype,
        "--seed",
        str(seed),
    ]
    args += ["--plugins", "default" if plugins is None else ",".join(plugins)]
    if workdir is not None:
        args += ["--workdir", str(workdir)]
    return args


def measure_bluesky_subprocess(
    n_aircraft: int = 100,
    sim_seconds: float = 600.0,
    dt: float = 1.0,
    *,
    actype: str = DEFAULT_ACTYPE,
    seed: int = 0,
    plugins: Sequence[str] | None = (),
    workdir: str | os.PathLike | None = None,
    python: str | None = None,
    timeout: float = 900.0,
) -> dict:
    """:func:`measure_bluesky` in a fresh ``python -m benchmarks.bluesky_reference --json`` process.

    BlueSky's output goes to the child's stderr, which is captured and only shown if the child
    fails. Raises :class:`BlueSkyNotInstalledError` if the interpreter lacks BlueSky.
    """
    python = python or sys.executable
    if os.path.realpath(python) == os.path.realpath(sys.executable):
        bluesky_version()  # fail fast, with the install hint
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(root), env.get("PYTHONPATH")]))
    cmd = [
        python,
        "-m",
        "benchmarks.bluesky_reference",
        "--json",
        *_cli_args(n_aircraft, sim_seconds, dt, actype, seed, plugins, workdir),
    ]
    proc = subprocess.run(
        cmd, cwd=root, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=timeout
    )
    if proc.returncode == _EXIT_NOT_INSTALLED:
        raise BlueSkyNotInstalledError(f"in {python}")
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = "\n".join(proc.stderr.splitlines()[-30:])
        raise RuntimeError(f"{' '.join(cmd)} failed with exit status {proc.returncode}:\n{tail}")
    return json.loads(lines[-1])


def _main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.bluesky_reference", description=__doc__.split("\n")[0]
    )
    p.add_argument("--json", action="store_true", help="print exactly one JSON line on stdout")
    p.add_argument("--n-aircraft", type=int, default=100)
    p.add_argument("--sim-seconds", type=float, default=600.0)
    p.add_argument("--dt", type=float, default=1.0)
    p.add_argument("--actype", default=DEFAULT_ACTYPE)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plugins", default="", help="comma list of BlueSky plugins; 'default' = BlueSky's own")
    p.add_argument("--workdir", default=None, help="persistent BlueSky workdir (reuses the navdata cache)")
    p.add_argument("--repeat", type=int, default=1, help="N runs, each in a fresh subprocess")
    p.add_argument("--quiet", action="store_true", help="discard BlueSky's output (default: stderr)")
    a = p.parse_args(argv)
    plugins = [s.strip() for s in a.plugins.split(",") if s.strip()]
    if a.plugins.strip().lower() == "default":
        plugins = None
    kw = dict(actype=a.actype, seed=a.seed, plugins=plugins, workdir=a.workdir)

    try:
        bluesky_version()
    except BlueSkyNotInstalledError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return _EXIT_NOT_INSTALLED

    if a.repeat > 1:
        runs = []
        for _ in range(a.repeat):
            r = measure_bluesky_subprocess(a.n_aircraft, a.sim_seconds, a.dt, **kw)
            runs.append(r)
            print(json.dumps(r), flush=True)
        sps = [r["steps_per_s"] for r in runs]
        summary = {
            "runs": len(runs),
            "steps_per_s_median": statistics.median(sps),
            "steps_per_s_min": min(sps),
            "steps_per_s_max": max(sps),
            "aircraft_s_per_s_median": statistics.median(r["aircraft_s_per_s"] for r in runs),
        }
        if a.json:
            print(json.dumps({"summary": summary}))
        else:
            print(
                f"median {summary['steps_per_s_median']:.0f} steps/s"
                f" (min {min(sps):.0f}, max {max(sps):.0f}),"
                f" {summary['aircraft_s_per_s_median']:.0f} aircraft-s/s over {len(runs)} runs"
            )
        return 0

    # BlueSky prints freely (and a C extension could write to fd 1 too): point fd 1 at stderr
    # (or /dev/null) for the run and give it back only for the result line.
    saved = os.dup(1)
    sys.stdout.flush()
    target = os.open(os.devnull, os.O_WRONLY) if a.quiet else os.dup(2)
    os.dup2(target, 1)
    os.close(target)
    try:
        result = measure_bluesky(a.n_aircraft, a.sim_seconds, a.dt, chatter=sys.stdout, **kw)
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
    stray = [t.name for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    if stray:  # would keep the interpreter alive after main returns
        print(f"warning: non-daemon threads still running: {stray}", file=sys.stderr)
    if a.json:
        print(json.dumps(result), flush=True)
    else:
        print(json.dumps(result, indent=2))
        print(
            f"BlueSky {result['bluesky_version']}: {result['steps_per_s']:.0f} steps/s, "
            f"{result['aircraft_s_per_s']:.0f} aircraft-s/s",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    sys.exit(_main())
