"""``aamcm sim``: the simulator server process (docs/cli.md#aamcm-sim; docs/protocol.md, docs/session.md)."""

from __future__ import annotations

import argparse

from protocol.zenoh_config import add_zenoh_args, check_zenoh_config, endpoints, zenoh_mode
from sim_server.core.tasks import TASKS
from sim_server.episode import PLACEMENTS

from .common import (
    check_output,
    check_scenario,
    energy_range,
    ident,
    nonneg_float,
    positive_float,
    seed_int,
    zenoh_failure,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="run the simulator server on zenoh",
                       description="Run the simulator: publish frames/states/clock/events on zenoh, take actions "
                                   "from agent hosts, serve control queries. Ctrl-C stops it with a summary.")
    p.add_argument("--sim-id", required=True, type=ident, help="id of this sim in the key space")
    p.add_argument("--mode", choices=("lockstep", "fast", "realtime"), default="lockstep",
                   help="stepping: lockstep waits for every controlled aircraft (default), fast never waits, "
                        "realtime is paced to the wall clock x --speed")
    p.add_argument("--speed", type=positive_float, default=1.0, help="realtime: sim seconds per wall second")
    p.add_argument("--task", choices=TASKS, default="T3", help="curriculum task (default T3)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed, 0..2**63-1")
    p.add_argument("--day", type=seed_int, default=0, help="traffic day, 0..2**63-1")
    p.add_argument("--energy", type=energy_range, default=None, metavar="LO-HI",
                   help="initial energy range [kWh], e.g. 20-250 (default: the task's)")
    p.add_argument("--scenario", default="nyc", metavar="NAME|PATH", help="shipped scenario or a folder")
    p.add_argument("--placement", choices=PLACEMENTS, default="busiest",
                   help="hazard placement: busiest (the paper's evaluation, default) or random_node (training)")
    p.add_argument("--window-h", type=positive_float, default=None, metavar="H",
                   help="episode window [h] (default 3; shorter for tests)")
    p.add_argument("--fleet", type=int, default=None, metavar="N", help="fleet size (default 100)")
    p.add_argument("--zero-population", action="store_true",
                   help="T5: fly ground risk over a zero-population raster (nobody on the ground), for a scenario "
                        "that no population covers; results and logs say so")
    p.add_argument("--lockstep-timeout", type=positive_float, default=2.0, metavar="S",
                   help="lockstep: longest wait for a controlled aircraft's action [s] (default 2)")
    p.add_argument("--fallback", default="no_action", metavar="NAME",
                   help="what flies an aircraft without an action: no_action (default) or an agent kind, "
                        "run by the server (e.g. heuristic)")
    p.add_argument("--wait-hosts", type=int, default=0, metavar="N",
                   help="before the first step, wait until N agent hosts are present and have claimed")
    p.add_argument("--wait-hosts-timeout", type=nonneg_float, default=60.0, metavar="S",
                   help="--wait-hosts waits at most S seconds, then starts anyway (default 60; 0: for ever)")
    p.add_argument("--start-paused", action="store_true", help="hold before the first step (resume with ctl)")
    p.add_argument("--exit-at-end", action="store_true", help="exit when the window ends (default: wait for reset)")
    p.add_argument("--results", default=None, metavar="FILE", help="write results.json of the episode here")
    p.add_argument("--flights", default=None, metavar="FILE",
                   help="write every finished flight (metrics and lat/lon track) as JSON here")
    p.add_argument("--per-aircraft", action=argparse.BooleanOptionalAction, default=True,
                   help="publish ac/<acid>/state too, to keys someone subscribes to (default on)")
    p.add_argument("--record", default=None, metavar="FILE", help="record every message to an MCAP file")
    p.add_argument("--health-file", default=None, metavar="FILE",
                   help="touch FILE about once a second while serving (for a container healthcheck)")
    add_zenoh_args(p)


def run(args: argparse.Namespace) -> int:
    import zenoh

    from agent_client.local import server_fallback
    from sim_server.server import ServerOptions, SimServer

    listen, connect = endpoints(args.listen), endpoints(args.connect)
    if not listen and not connect and not args.zenoh_config:
        raise ValueError("--listen ENDPOINT (or --connect to a router) is required, e.g. --listen tcp/127.0.0.1:7447")
    if args.fleet is not None and not 1 <= args.fleet <= 4096:
        raise ValueError(f"--fleet must be in 1..4096, not {args.fleet}")
    if args.wait_hosts < 0:
        raise ValueError(f"--wait-hosts must be >= 0, not {args.wait_hosts}")
    # every input is checked before the server starts: a bad one costs no episode
    for flag in ("results", "flights", "record", "health_file"):
        check_output(getattr(args, flag), "--" + flag.replace("_", "-"))
    check_scenario(args.scenario)
    check_zenoh_config(args)
    opts = ServerOptions(
        sim_id=args.sim_id, listen=listen, connect=connect, zenoh_mode=zenoh_mode(args),
        zenoh_config=args.zenoh_config, prefix=args.prefix, mode=args.mode, speed=args.speed, task=args.task,
        seed=args.seed, day=args.day, energy=args.energy, scenario=args.scenario, placement=args.placement,
        window_h=args.window_h, fleet=args.fleet, lockstep_timeout=args.lockstep_timeout, fallback=args.fallback,
        exit_at_end=args.exit_at_end, results=args.results, flights=args.flights, start_paused=args.start_paused,
        wait_hosts=args.wait_hosts, wait_hosts_timeout=args.wait_hosts_timeout, per_aircraft=args.per_aircraft,
        record=args.record, health_file=args.health_file, zero_population=args.zero_population)
    server = SimServer(opts, fallback_agents=server_fallback)  # the command line wires the agents in
    try:
        return server.run()
    except zenoh.ZError as e:
        return zenoh_failure("sim", e)
