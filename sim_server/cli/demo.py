"""``aamcm demo``: the main job on one machine — fly one 3-h window, print the table, write results.json.

By default the sim server and an agent host run as two processes talking zenoh on loopback (free ports,
lockstep, batched frames), exactly as a distributed session would; ``--inprocess`` flies the same episode
with the core in this process instead. Both write ``results.json`` (docs/evaluation.md#the-results-document) and
``flights.json`` (every flight with its metrics and track) under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from sim_server.core.tasks import TASKS

from .common import check_output, check_scenario, seed_int


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="fly one 3-h window of the default scenario and report")
    p.add_argument("--agent", default="heuristic", help="agent kind[:checkpoint] (default: heuristic)")
    p.add_argument("--task", default="T3", choices=TASKS)
    p.add_argument("--seed", type=seed_int, default=0, help="seed, 0..2**63-1")
    p.add_argument("--day", type=seed_int, default=0, help="traffic day, 0..2**63-1")
    p.add_argument("--scenario", default="nyc", help="shipped scenario name or a scenario folder")
    p.add_argument("--zero-population", action="store_true",
                   help="T5: fly ground risk over a zero-population raster (nobody on the ground), for a scenario "
                        "that no population covers; every output says so")
    p.add_argument("--out", default="out/demo", help="output folder")
    p.add_argument("--inprocess", action="store_true", help="run the core in this process (no zenoh)")
    p.add_argument("--timeout", type=float, default=1800.0, help="give up after this many seconds (zenoh path)")


def run(args: argparse.Namespace) -> int:
    from agent_client.agents import available, parse_kind

    kind, _ = parse_kind(args.agent)
    if kind not in available():
        raise ValueError(f"unknown agent kind {kind!r}; available: {', '.join(sorted(available()))}")
    # every input is checked here, before any process starts
    args.scenario = check_scenario(args.scenario)
    _check_population(args)
    out = check_output(args.out, "--out", folder=True)
    return _inprocess(args, kind, out) if args.inprocess else _over_zenoh(args, out)


def _check_population(args: argparse.Namespace) -> dict:
    """The results' ``ground_risk`` block; refuses here, in one line, a T5 scenario that no population covers
    (unless --zero-population)."""
    from plugins.ground_risk import population_summary
    from sim_server.core.scenario import load_scenario
    from sim_server.episode import build_config
    from sim_server.summary import ground_risk_block

    cfg = build_config(args.task, scenario=args.scenario, zero_population=args.zero_population)
    return ground_risk_block(args.task, cfg.to_dict(), population_summary(cfg, load_scenario(args.scenario)))


def _over_zenoh(args: argparse.Namespace, out: Path) -> int:
    from sim_server.launch import endpoint, free_port, start_agent, start_sim, stop
    from sim_server.recording.live import start_recorder
    from sim_server.recording.reader import read_recording
    from sim_server.recording.report import build_report
    from sim_server.summary import terminal_table

    results, flights, session = out / "results.json", out / "flights.json", out / "session.mcap"
    for f in (results, flights, session):
        f.unlink(missing_ok=True)
    port, rec_port = free_port(), free_port()
    sim_id = "demo"
    t0 = time.perf_counter()
    # the recorder listens first and the sim connects to it, so it sees the very first reset event
    recorder = start_recorder(sim_id, session, rec_port, out / "record.log")
    with open(out / "sim.log", "w") as sim_log, open(out / "agent.log", "w") as agent_log:
        sim = start_sim(sim_id, port, "--connect", endpoint(rec_port), "--wait-hosts", "1", "--exit-at-end",
                        "--task", args.task, "--seed", str(args.seed), "--day", str(args.day),
                        "--scenario", args.scenario, "--results", str(results), "--flights", str(flights),
                        *(["--zero-population"] if args.zero_population else []),
                        stdout=sim_log, stderr=subprocess.STDOUT)
        agent = start_agent(sim_id, port, args.agent, host_id="demo-agent", stdout=agent_log, stderr=subprocess.STDOUT)
        print(f"aamcm demo: sim server (pid {sim.pid}) on tcp/127.0.0.1:{port}, agent host {args.agent} "
              f"(pid {agent.pid}), recorder (pid {recorder.pid}); lockstep, one {args.task} window, "
              f"seed {args.seed}, day {args.day}", flush=True)
        try:
            rc = sim.wait(args.timeout)
        except subprocess.TimeoutExpired:
            print(f"aamcm demo: error: the episode did not finish within {args.timeout:g} s", file=sys.stderr)
            return 1
        finally:
            stop(agent)
            stop(sim)
            try:
                recorder.wait(30)  # it ends by itself on the end-of-episode event
            except subprocess.TimeoutExpired:
                pass
            stop(recorder)
    if rc != 0 or not results.exists():
        tail = "".join((out / "sim.log").read_text().splitlines(keepends=True)[-10:])
        print(f"aamcm demo: error: the sim server exited with status {rc}\n{tail}", file=sys.stderr)
        return 1
    doc = json.loads(results.read_text())
    print(terminal_table(doc))
    build_report(read_recording(session), out / "report")
    n = sum(a["flights"] for a in doc["agents"].values())
    print(f"\n{n} flights in {time.perf_counter() - t0:.1f} s (over zenoh, {doc['mode']}); wrote {results}, "
          f"{flights}, the recording {session} and figures under {out / 'report'}; logs in {out}")
    print(f"check it:  aamcm verify {session}   |   aamcm report {session}   |   aamcm export {session} --to geojson")
    return 0


def _inprocess(args: argparse.Namespace, kind: str, out: Path) -> int:
    from agent_client.agents import AgentContext, make_agent
    from agent_client.local import run_local
    from sim_server.core.metrics import flight_records
    from sim_server.core.scenario import load_scenario
    from sim_server.core.simulation import EpisodeSpec, Simulation
    from sim_server.episode import build_config
    from sim_server.summary import results_document, terminal_table

    scenario = load_scenario(args.scenario)
    cfg = build_config(args.task, scenario=args.scenario, zero_population=args.zero_population)
    t0 = time.perf_counter()
    sim = Simulation(cfg, scenario, [EpisodeSpec(args.seed, args.day)])
    agent = make_agent(args.agent, AgentContext(scenario, args.task))
    run_local(sim, agent)
    records = flight_records(sim, with_tracks=True)
    for r in records:
        r["day"] = args.day
    wall = time.perf_counter() - t0
    doc = results_document({kind: records}, task=args.task, days=1, energy_kwh=cfg.energy.initial_kwh,
                           seed=args.seed, wall_time_s=wall, extra={"mode": "inprocess", "scenario": args.scenario,
                                                                    "ground_risk": _check_population(args)})
    (out / "results.json").write_text(json.dumps(doc, indent=1))
    (out / "flights.json").write_text(json.dumps(records))
    print(terminal_table(doc))
    print(f"\n{len(records)} flights in {wall:.1f} s; wrote {out / 'results.json'}")
    return 0
