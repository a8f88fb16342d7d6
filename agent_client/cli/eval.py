"""``aamcm eval``: the paper's evaluation protocol (docs/evaluation.md#the-protocol) for several agents, in parallel.

Day *i* of a run is ``EpisodeSpec(seed, i)`` for every agent: the same traffic day (flights, initial
energies, batteries, wind, the no-fly zone), with the loss-of-control field static where the most nominal
traffic crosses (``hazards.placement = busiest``) and a fleet of 100 (≤100 airborne). The days of each
agent are cut into chunks; a worker process (``multiprocessing``, ``spawn``) flies one chunk as ONE
batched :class:`~sim_server.core.simulation.Simulation` of several episodes (the core steps a batch of
episodes together, much faster than one at a time; episodes never interact, so the chunking changes no
number). Writes under ``--out``: ``results.json`` (docs/evaluation.md#the-results-document), ``results.csv``,
``results.md``, ``terminal_states.png`` and ``tracks_day0.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from protocol.vocabulary import TURN_DEG
from sim_server.core.days import evaluation_days
from sim_server.core.tasks import TASKS
from sim_server.episode import add_turns_option

MAX_CHUNK_DAYS = 25  # episodes per batched simulation (memory ~ chunk × fleet slots; speed flattens beyond)
PROGRESS_EVERY = 60  # decision steps between progress reports of a worker


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluate agents over N traffic days (the paper's protocol)",
                       description="Fly N traffic days with each agent (same days for all), bootstrap the "
                                   "terminal-state fractions over the days and write results.json, "
                                   "results.csv, results.md and figures under --out.")
    p.add_argument("--agents", default="nominal,heuristic,heuristic-plus", metavar="A,B,...",
                   help="agent kinds[:checkpoint/options], comma-separated (default: %(default)s)")
    p.add_argument("--task", default="T3", metavar="T1..T5", help="curriculum task (default: %(default)s)")
    p.add_argument("--days", default="100", metavar="N", help="traffic days (default: %(default)s)")
    p.add_argument("--energy", default="20-250", metavar="LO-HI", help="initial energy range [kWh] (default: "
                                                                         "%(default)s)")
    p.add_argument("--workers", default=None, metavar="W", help="worker processes (default: the CPU count)")
    p.add_argument("--seed", default="0", metavar="S", help="run seed shared by all agents (default: %(default)s)")
    p.add_argument("--baseline", default=None, metavar="AGENT",
                   help="agent the paired differences are taken against (default: heuristic if flown, else the "
                        "first agent)")
    p.add_argument("--out", default="out/eval", metavar="DIR", help="output folder (default: %(default)s)")
    p.add_argument("--scenario", default="nyc", metavar="NAME|PATH", help="scenario (default: %(default)s)")
    add_turns_option(p, "; every agent flies it, and a DRL checkpoint trained with another set is refused")
    p.add_argument("--zero-population", action="store_true",
                   help="T5: fly ground risk over a zero-population raster (nobody on the ground, every P_c 0), "
                        "for a scenario that no population covers; every output says so")
    # hidden: for tests and quick looks
    p.add_argument("--window-h", default=None, help=argparse.SUPPRESS)
    p.add_argument("--chunk", default=None, help=argparse.SUPPRESS)
    p.add_argument("--no-progress", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--no-figures", action="store_true", help=argparse.SUPPRESS)


# ---------------------------------------------------------------------------------------------- arguments
def _int(text: Any, what: str, minimum: int) -> int:
    try:
        v = int(str(text).strip())
    except ValueError:
        raise ValueError(f"{what} must be an integer, not {text!r}") from None
    if v < minimum:
        raise ValueError(f"{what} must be >= {minimum}, got {v}")
    return v


def split_agents(text: str) -> list[str]:
    """``"nominal,heuristic:risk=sum,p_floor=1e-4"`` -> ["nominal", "heuristic:risk=sum,p_floor=1e-4"]: a piece
    with ``=`` but no ``:`` continues the options of the agent before it."""
    out: list[str] = []
    for piece in str(text).split(","):
        piece = piece.strip()
        if not piece:
            continue
        if out and "=" in piece and ":" not in piece and ":" in out[-1]:
            out[-1] += "," + piece
        else:
            out.append(piece)
    return out


def parse_args(args: argparse.Namespace) -> dict[str, Any]:
    """Check every argument; a bad one raises ValueError with a one-line reason (exit status 2)."""
    from agent_client.agents import AgentContext, available, make_agent, parse_kind
    from plugins.ground_risk import population_summary
    from sim_server.core.scenario import load_scenario
    from sim_server.episode import build_config, parse_energy, parse_turns
    from sim_server.summary import ground_risk_block

    task = str(args.task).upper()
    if task not in TASKS:
        raise ValueError(f"unknown task {args.task!r}; expected one of {', '.join(TASKS)}")
    days = _int(args.days, "--days", 1)
    workers = _int(args.workers if args.workers is not None else (os.cpu_count() or 1), "--workers", 1)
    seed = _int(args.seed, "--seed", 0)
    energy = parse_energy(args.energy)
    window_h = None
    if args.window_h is not None:
        try:
            window_h = float(args.window_h)
        except ValueError:
            raise ValueError(f"--window-h must be a number, not {args.window_h!r}") from None
        if not 0 < window_h <= 24:
            raise ValueError(f"--window-h must be in (0, 24], got {window_h}")
    chunk = _int(args.chunk, "--chunk", 1) if args.chunk is not None else None
    turns = parse_turns(getattr(args, "turns", None))
    agents = split_agents(args.agents)
    if not agents:
        raise ValueError("--agents is empty")
    if len(set(agents)) != len(agents):
        raise ValueError(f"--agents names an agent twice: {args.agents!r}")
    kinds = available()
    scenario = load_scenario(args.scenario)
    for spec in agents:
        kind, _ = parse_kind(spec)
        if kind not in kinds:
            raise ValueError(f"unknown agent kind {kind!r}; available: {', '.join(sorted(kinds))}")
        agent = make_agent(spec, AgentContext(scenario, task))  # options and checkpoints fail here, not in a worker
        check_held_out(spec, getattr(agent, "trained_on", []), evaluation_days(days, seed))
        check_turns(spec, getattr(agent, "trained_turns", None), turns)
    zero = bool(getattr(args, "zero_population", False))
    cfg = build_config(task, scenario=args.scenario, zero_population=zero, overrides={"turn_deg": turns})
    population = population_summary(cfg, scenario)  # refuses, here, a T5 scenario that no population covers
    if getattr(args, "baseline", None) is not None:
        baseline = args.baseline.strip()
        if baseline not in agents:
            raise ValueError(f"--baseline {baseline!r} is not one of --agents ({', '.join(agents)})")
    else:
        baseline = "heuristic" if "heuristic" in agents else agents[0]
    return {"task": task, "days": days, "workers": workers, "seed": seed, "energy": energy, "window_h": window_h,
            "chunk": chunk, "agents": agents, "baseline": baseline, "scenario": args.scenario, "out": Path(args.out),
            "zero_population": zero, "turn_deg": turns,
            "ground_risk": ground_risk_block(task, cfg.to_dict(), population)}


def check_held_out(spec: str, trained_on: list, flown: Any) -> None:
    """Refuse an agent whose checkpoint was trained or selected on any of the days this evaluation flies."""
    for r in trained_on:
        if r.overlaps(flown):
            raise ValueError(f"{spec}: its checkpoint was trained on {r}, which overlaps the evaluation's {flown}; "
                             f"evaluate on other days (--seed) or retrain on the training stream")


def check_turns(spec: str, trained: tuple[float, ...] | None, flown: tuple[float, ...]) -> None:
    """Refuse a policy trained with another action set (``aamcm train --turns``) than the one flown: its action
    indices would mean other turns."""
    if trained is not None and tuple(trained) != tuple(flown):
        had, flies = (",".join(f"{d:g}" for d in t) for t in (trained, flown))
        raise ValueError(f"{spec}: its checkpoint was trained with turns {had} deg, not the {flies} this evaluation "
                         f"flies; evaluate it with --turns={had}")


def chunk_days(days: int, n_agents: int, workers: int, chunk: int | None = None) -> int:
    """Days per batched simulation: enough chunks to keep every worker busy (≥2 per worker), ≤25 days."""
    if chunk is None:
        chunk = math.ceil(days * n_agents / (2 * workers))
    return max(1, min(chunk, MAX_CHUNK_DAYS, days))


# ---------------------------------------------------------------------------------------------- workers
_QUEUE = None


def _init_worker(queue) -> None:
    global _QUEUE
    _QUEUE = queue


def run_chunk(job: dict[str, Any], progress=None) -> dict[str, Any]:
    """Fly ``job["days"]`` with agent ``job["agent"]`` as one batched simulation; per-flight columns back."""
    from agent_client.agents import AgentContext, NominalAgent, make_agent
    from agent_client.local import run_local
    from sim_server.core.scenario import load_scenario
    from sim_server.core.simulation import EpisodeSpec, Simulation
    from sim_server.episode import build_config

    days = list(job["days"])
    tracks = 0 in days
    scenario = load_scenario(job["scenario"])
    cfg = build_config(job["task"], scenario=job["scenario"], energy=job["energy"], placement="busiest",
                       window_h=job["window_h"],
                       overrides={"record_tracks": tracks, "turn_deg": job.get("turn_deg", TURN_DEG)},
                       zero_population=job.get("zero_population", False))
    sim = Simulation(cfg, scenario, [EpisodeSpec(job["seed"], d) for d in days])
    agent = make_agent(job["agent"], AgentContext(scenario, job["task"]))
    check_turns(job["agent"], getattr(agent, "trained_turns", None), cfg.turn_deg)  # every caller, not only eval
    horizon = max(1, sim.horizon_k)
    report = progress or (lambda x: _QUEUE.put(x) if _QUEUE is not None else None)
    last = [0]

    def on_step(s) -> None:
        if s.k - last[0] >= PROGRESS_EVERY or s.k >= horizon:
            report(len(days) * (s.k - last[0]) / horizon)
            last[0] = s.k

    if type(agent) is NominalAgent:
        # never acts: step the core without building observations (the same numbers as run_local, faster)
        while not sim.done.all():
            sim.step(None)
            on_step(sim)
    else:
        run_local(sim, agent, on_step=on_step)
    c = sim.log.columns()
    ep = c["episode"].astype(np.int64)
    out: dict[str, Any] = {
        "agent": job["agent"],
        "index": job["index"],
        "terminal": c["terminal"].astype(np.int8),
        "day": np.asarray(days, dtype=np.int64)[ep] if len(ep) else np.zeros(0, dtype=np.int64),
        "p_casualty": c["p_casualty"].astype(float),
        "actions": c["actions"].astype(np.int32),
        "time_in_flight_s": (c["t_end"] - c["t_spawn"]).astype(float),
        "reward": c["reward"].astype(float),
        "fleet": cfg.traffic.fleet_size,
        "window_h": cfg.traffic.window_h,
    }
    if tracks:
        b = days.index(0)
        sel = np.flatnonzero(ep == b)
        all_tracks = sim.log.tracks()
        out["tracks"] = [(all_tracks[i].astype(np.float32), int(c["terminal"][i])) for i in sel]
        hz = sim.hazards
        from sim_server.core.hazards import KIND_NAMES

        out["hazards"] = [{"x": float(hz.xy[b, h, 0]), "y": float(hz.xy[b, h, 1]), "sigma": float(hz.sigma[b, h]),
                           "kind": KIND_NAMES[int(hz.kind[b, h])]} for h in np.flatnonzero(hz.on[b])]
    return out


def _run_jobs(jobs: list[dict[str, Any]], workers: int, total: float, show: bool) -> list[dict[str, Any]]:
    from tqdm import tqdm

    bar = tqdm(total=total, unit="day", desc="eval", disable=not show, dynamic_ncols=True,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} agent-days [{elapsed}<{remaining}]")
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    try:
        if workers == 1 or len(jobs) == 1:
            for j in jobs:
                results[j["index"]] = run_chunk(j, progress=bar.update)
        else:
            import multiprocessing as mp
            import queue as queue_mod

            ctx = mp.get_context("spawn")
            q = ctx.Queue()
            with ctx.Pool(min(workers, len(jobs)), initializer=_init_worker, initargs=(q,)) as pool:
                pending = [pool.apply_async(run_chunk, (j,)) for j in jobs]
                while True:
                    try:
                        bar.update(q.get(timeout=0.25))
                    except queue_mod.Empty:
                        pass
                    if all(p.ready() for p in pending):
                        break
                for p in pending:
                    r = p.get()  # re-raises a worker's exception here
                    results[r["index"]] = r
                while True:  # what is left in the queue
                    try:
                        bar.update(q.get_nowait())
                    except queue_mod.Empty:
                        break
    finally:
        bar.n = min(bar.n, total)
        bar.close()
    return [r for r in results if r is not None]


# ---------------------------------------------------------------------------------------------- main
def evaluate(opts: dict[str, Any], show_progress: bool = True, figures: bool = True) -> dict[str, Any]:
    """Run the evaluation described by ``opts`` (see :func:`parse_args`) and write its files."""
    from agent_client.agents import parse_kind
    from agent_client.evaluation.report import results_csv, results_markdown
    from sim_server.core.terminal import REACHED_VERTIPORT, TERMINAL_STATES
    from sim_server.summary import COLUMN_KEYS, bootstrap_difference, results_document

    t0 = time.perf_counter()
    out: Path = opts["out"]
    out.mkdir(parents=True, exist_ok=True)
    days, agents = opts["days"], opts["agents"]
    chunk = chunk_days(days, len(agents), opts["workers"], opts["chunk"])
    jobs = []
    for agent in agents:
        for start in range(0, days, chunk):
            jobs.append({"index": len(jobs), "agent": agent, "days": list(range(start, min(days, start + chunk))),
                         "task": opts["task"], "energy": opts["energy"], "seed": opts["seed"],
                         "scenario": opts["scenario"], "window_h": opts["window_h"],
                         "zero_population": opts.get("zero_population", False),
                         "turn_deg": opts.get("turn_deg", TURN_DEG)})
    # longest first (an agent that acts costs several times the nominal one), so the workers finish together
    jobs.sort(key=lambda j: (parse_kind(j["agent"])[0] == "nominal", j["index"]))
    results = _run_jobs(jobs, opts["workers"], float(days * len(agents)), show_progress)
    cols: dict[str, dict[str, np.ndarray]] = {}
    tracks: dict[str, list] = {}
    hazards: list = []
    fleet, window_h = 100, 3.0
    for agent in agents:
        mine = sorted((r for r in results if r["agent"] == agent), key=lambda r: r["index"])
        cat = {k: np.concatenate([r[k] for r in mine]) for k in COLUMN_KEYS}
        order = np.argsort(cat["day"], kind="stable")  # a canonical order: by day, then as they ended
        cols[agent] = {k: v[order] for k, v in cat.items()}
        for r in mine:
            fleet, window_h = r["fleet"], r["window_h"]
            if "tracks" in r:
                tracks[agent] = r["tracks"]
                hazards = r["hazards"]
    wall = time.perf_counter() - t0
    per_day = {}
    for agent, c in cols.items():
        counts = np.zeros((days, len(TERMINAL_STATES)), dtype=np.int64)
        np.add.at(counts, (c["day"], c["terminal"].astype(np.int64)), 1)
        per_day[agent] = counts.tolist()
    comparisons, comparisons_loc = {}, {}
    base = opts["baseline"]
    loc = TERMINAL_STATES.index("loss_of_control")
    for agent in agents:
        if agent == base:
            continue
        ra = np.isin(cols[agent]["terminal"], REACHED_VERTIPORT)
        rb = np.isin(cols[base]["terminal"], REACHED_VERTIPORT)
        comparisons[f"{agent} − {base}"] = bootstrap_difference(ra, cols[agent]["day"], rb, cols[base]["day"])
        comparisons_loc[f"{agent} − {base}"] = bootstrap_difference(
            cols[agent]["terminal"] == loc, cols[agent]["day"], cols[base]["terminal"] == loc, cols[base]["day"])
    extra = {"scenario": opts["scenario"], "workers": opts["workers"], "chunk_days": chunk, "fleet": fleet,
             "window_h": window_h, "hazard_placement": "busiest", "n_boot": 1000, "baseline": base,
             "comparisons": comparisons, "comparisons_loss_of_control": comparisons_loc,
             "per_day_terminal_counts": per_day, "day0_hazards": hazards,
             "turn_deg": list(opts.get("turn_deg", TURN_DEG))}
    if "ground_risk" in opts:
        extra["ground_risk"] = opts["ground_risk"]
    doc = results_document(cols, task=opts["task"], days=days, energy_kwh=opts["energy"], seed=opts["seed"],
                           wall_time_s=wall, extra=extra)
    (out / "results.json").write_text(json.dumps(doc, indent=1))
    (out / "results.csv").write_text(results_csv(doc))
    (out / "results.md").write_text(results_markdown(doc))
    if figures:
        from agent_client.evaluation.figures import ground_risk_figure, terminal_states_figure, track_map
        from sim_server.core.scenario import load_scenario

        terminal_states_figure(doc, out / "terminal_states.png")
        ground_risk_figure(doc, out / "ground_risk.png")  # only where ground risk was modelled (T5)
        if tracks:
            lo, hi = opts["energy"]
            track_map(load_scenario(opts["scenario"]), hazards, tracks, out / "tracks_day0.png",
                      title=f"{opts['task']}, day 0 (seed {opts['seed']}), {lo:g}–{hi:g} kWh: tracks by terminal "
                            "state over the hazard field")
    return doc


def run(args: argparse.Namespace) -> int:
    from sim_server.summary import terminal_table

    opts = parse_args(args)
    doc = evaluate(opts, show_progress=not args.no_progress, figures=not args.no_figures)
    print(terminal_table(doc))
    flights = sum(a["flights"] for a in doc["agents"].values())
    print(f"\n{len(opts['agents'])} agents × {opts['days']} days, {flights} flights in {doc['wall_time_s']:.1f} s "
          f"({opts['workers']} workers); wrote {opts['out']}/results.json, results.csv, results.md"
          + ("" if args.no_figures else ", terminal_states.png, tracks_day0.png"
             + (", ground_risk.png" if doc["ground_risk"].get("modelled") else "")))
    return 0
