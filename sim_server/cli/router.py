"""``aamcm router``: a zenoh session in router mode, the hub every other process connects to (docs/deploy.md).

Where the ``zenohd`` binary is at hand (the official ``eclipse/zenoh`` image in docker/compose.yaml) it is
the router; ``aamcm router`` is the same thing from the Python package, reading the same JSON5 config
(``--zenoh-config docker/zenoh/router.json5``): usrpwd authentication, access-control rules, TLS. zenoh
enforces the access rules in the router that holds them, so in a secured deployment every aamcm process
connects to the router as a client with its own user name, and nothing listens anywhere else.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

from protocol.zenoh_config import add_zenoh_args, check_zenoh_config, config_from_args

from .common import check_output


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("router", help="run a zenoh router (the hub of a secured or multi-machine deployment)",
                       description="Run a zenoh session in router mode, from a zenoh JSON5 config (usrpwd, access "
                                   "control, TLS: docker/zenoh/router.json5, docs/deploy.md) and/or flags. Every "
                                   "other aamcm process connects to it (--connect); --connect here meshes it with "
                                   "another router. Ctrl-C stops it.")
    p.add_argument("--health-file", default=None, metavar="FILE",
                   help="touch FILE about once a second while routing (container healthcheck)")
    add_zenoh_args(p, default_mode="router", prefix=False,
                   connect_help="endpoint of another router to mesh with, e.g. tcp/127.0.0.1:7448 (repeatable)")


def describe(cfg) -> str:
    """What a router config secures, in one line (``usrpwd on (N users), access control on (...), TLS on``)."""
    from protocol.zenoh_config import _get

    parts = []
    users = _get(cfg, "transport/auth/usrpwd/dictionary_file")
    if users:
        try:
            n = sum(1 for line in open(users, encoding="utf-8") if ":" in line)  # noqa: SIM115
            parts.append(f"usrpwd on ({n} users)")
        except OSError:
            parts.append(f"usrpwd on ({users} unreadable)")
    else:
        parts.append("usrpwd off: anonymous sessions are accepted")
    acl = _get(cfg, "access_control")
    if isinstance(acl, dict) and acl.get("enabled"):
        parts.append(f"access control on (default {acl.get('default_permission')}, "
                     f"{len(acl.get('subjects') or [])} subjects, {len(acl.get('rules') or [])} rules)")
    else:
        parts.append("access control off")
    tls = _get(cfg, "transport/link/tls/listen_certificate")
    parts.append("TLS on" if tls else "TLS off")
    return ", ".join(parts)


def run(args: argparse.Namespace) -> int:
    import zenoh

    from protocol.zenoh_config import ConnectFailure, config_endpoints

    if not args.listen and not args.zenoh_config:
        raise ValueError("--listen ENDPOINT (or a --zenoh-config FILE with listen endpoints) is required, "
                         "e.g. --listen tcp/127.0.0.1:7447")
    check_zenoh_config(args)
    check_output(args.health_file, "--health-file")
    cfg = config_from_args(args)
    where = ", ".join(config_endpoints(cfg, "listen")) or "(no listen endpoint)"
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    try:
        session = zenoh.open(cfg)
    except zenoh.ZError as e:
        raise ConnectFailure(f"cannot listen on {where}: {str(e).split(' at /', 1)[0].strip()}") from None
    with session:
        mesh = config_endpoints(cfg, "connect")
        print(f"aamcm router: listening on {where}" + (f", meshed with {', '.join(mesh)}" if mesh else "")
              + f"; {describe(cfg)}", flush=True)
        t_health = 0.0
        while not stop.wait(0.2):
            if args.health_file and time.monotonic() - t_health >= 1.0:
                t_health = time.monotonic()
                try:
                    with open(args.health_file, "w") as f:
                        f.write(json.dumps({"t": time.time()}) + "\n")
                except OSError:
                    args.health_file = None
    print("aamcm router: stopped", flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    from sim_server.cli import main

    sys.exit(main(["router", *sys.argv[1:]]))
