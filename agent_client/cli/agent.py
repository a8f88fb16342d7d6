"""``aamcm agent``: an agent host process; ``aamcm agent swap``: switch a running host's agent.

The flags: docs/cli.md#aamcm-agent.
"""

from __future__ import annotations

import argparse
import sys

from protocol.zenoh_config import add_zenoh_args, check_zenoh_config, endpoints, zenoh_mode
from sim_server.cli.common import check_output, ident, nonneg_float, zenoh_failure


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("agent", help="run an agent host (or: agent swap)",
                       description="Run an agent host that flies the aircraft it claims with an agent kind; "
                                   "'aamcm agent swap' tells a running host to switch kind.")
    p.add_argument("action", nargs="?", choices=("swap",), help="swap: switch a running host's agent kind")
    p.add_argument("--sim-id", required=True, type=ident)
    p.add_argument("--kind", required=True, metavar="NAME[:CHECKPOINT]", help="agent kind, e.g. nominal, heuristic")
    p.add_argument("--aircraft", default="*", metavar="PATTERN",
                   help="aircraft to claim: shell-style patterns on ids, comma-separated (default: *)")
    p.add_argument("--fallback", default=None, metavar="NAME",
                   help="what the server flies this host's aircraft with when it does not answer in time")
    p.add_argument("--host-id", type=ident, default=None, metavar="NAME", help="host id (default: host-<pid>)")
    p.add_argument("--per-aircraft", action="store_true",
                   help="use ac/<acid>/state and ac/<acid>/action instead of frames and action batches")
    p.add_argument("--timeout", type=nonneg_float, default=30.0,
                   help="how long to wait for the endpoint and the server at start [s] (default 30)")
    p.add_argument("--reconnect-timeout", type=nonneg_float, default=0.0, metavar="S",
                   help="how long to wait for a lost server to come back before exiting [s] (default 0: for ever)")
    p.add_argument("--health-file", default=None, metavar="FILE",
                   help="touch FILE about once a second while flying for a live server (container healthcheck)")
    add_zenoh_args(p, listen=False, default_mode="client")


def run(args: argparse.Namespace) -> int:
    import zenoh

    from agent_client.agents import available, parse_kind
    from sim_server.control import ControlError

    connect = endpoints(args.connect)
    if not connect and not args.zenoh_config:
        raise ValueError("--connect ENDPOINT is required (e.g. tcp/127.0.0.1:7447)")
    kind, _ = parse_kind(args.kind)
    if kind not in available():
        raise ValueError(f"unknown agent kind {kind!r}; available: {', '.join(sorted(available()))}")
    check_output(args.health_file, "--health-file")
    check_zenoh_config(args)
    try:
        if args.action == "swap":
            return _swap(args, connect)
        from agent_client.host import AgentHost, HostOptions

        patterns = [p.strip() for p in args.aircraft.split(",") if p.strip()]
        host = AgentHost(HostOptions(sim_id=args.sim_id, connect=connect, kind=args.kind, patterns=patterns,
                                     host_id=args.host_id, fallback=args.fallback, per_aircraft=args.per_aircraft,
                                     zenoh_mode=zenoh_mode(args), zenoh_config=args.zenoh_config, prefix=args.prefix,
                                     server_timeout=args.timeout, reconnect_timeout=args.reconnect_timeout,
                                     health_file=args.health_file))
        return host.run()
    except zenoh.ZError as e:
        return zenoh_failure("agent", e)
    except ControlError as e:
        print(f"aamcm agent: error: {e} (at {', '.join(connect) or args.zenoh_config})", file=sys.stderr)
        return 1


def _swap(args: argparse.Namespace, connect: list[str]) -> int:
    from agent_client.host import swap_host
    from sim_server.control import ControlError

    if not args.host_id:
        raise ValueError("agent swap needs --host-id NAME")
    try:
        rep = swap_host(args.sim_id, connect, args.host_id, args.kind, zenoh_mode=zenoh_mode(args),
                        zenoh_config=args.zenoh_config, prefix=args.prefix, timeout=min(args.timeout, 10.0))
    except ControlError as e:
        print(f"aamcm agent swap: error: {e}", file=sys.stderr)
        return 1
    if not rep.ok:
        print(f"aamcm agent swap: error: {rep.error}", file=sys.stderr)
        return 1
    d = rep.data
    print(f"host {args.host_id}: {d.get('previous')} -> {d.get('kind')} at step {d.get('step')} "
          f"(t = {float(d.get('t') or 0):.0f} s)")
    return 0
