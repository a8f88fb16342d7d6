"""``aamcm ctl``: send one control verb to a running sim and print the reply (docs/cli.md#aamcm-ctl)."""

from __future__ import annotations

import argparse
import json
import sys

from protocol.zenoh_config import add_zenoh_args, check_zenoh_config, config_from_args, endpoints
from sim_server.core.tasks import TASKS

from .common import energy_range, ident, seed_int, zenoh_failure

VERBS = ("info", "reset", "step", "pause", "resume", "stack", "claim", "release")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ctl", help="control a running sim (info, reset, step N, pause, resume, stack CMD)",
                       description="Send one control verb to a running sim server and print its reply "
                                   "(JSON for info).")
    p.add_argument("--sim-id", required=True, type=ident)
    p.add_argument("verb", choices=VERBS)
    p.add_argument("rest", nargs="*", help="step: N; stack: the command; claim/release: HOST [PATTERN...]")
    p.add_argument("--seed", type=seed_int, default=None, help="reset: seed, 0..2**63-1")
    p.add_argument("--day", type=seed_int, default=None, help="reset: traffic day, 0..2**63-1")
    p.add_argument("--task", choices=TASKS, default=None, help="reset: task")
    p.add_argument("--energy", type=energy_range, default=None, metavar="LO-HI", help="reset: energy range [kWh]")
    p.add_argument("--scenario", default=None, help="reset: scenario name or folder")
    p.add_argument("--timeout", type=float, default=None, help="reply timeout [s] (default 10; step: more)")
    add_zenoh_args(p, listen=False, default_mode="client")


def _request(args: argparse.Namespace) -> tuple[str, dict]:
    v, rest = args.verb, args.rest
    if v == "step":
        if len(rest) > 1:
            raise ValueError("step takes one argument N")
        try:
            n = int(rest[0]) if rest else 1
        except ValueError:
            raise ValueError(f"step N: N must be an integer, not {rest[0]!r}") from None
        if not 1 <= n <= 1_000_000:
            raise ValueError(f"step N: N must be in 1..1000000, not {n}")
        return v, {"n": n}
    if v == "stack":
        if not rest:
            raise ValueError('stack needs a command, e.g. stack "HDG AC001,270"')
        return v, {"command": " ".join(rest)}
    if v == "reset":
        a = {k: getattr(args, k) for k in ("seed", "day", "task", "scenario") if getattr(args, k) is not None}
        if args.energy is not None:
            a["energy"] = list(args.energy)
        return v, a
    if v in ("claim", "release"):
        if not rest:
            raise ValueError(f"{v} needs HOST [PATTERN...]")
        a = {"host": rest[0]}
        if v == "claim" or rest[1:]:
            a["patterns"] = rest[1:] or ["*"]
        return v, a
    if rest:
        raise ValueError(f"{v} takes no arguments")
    return v, {}


def run(args: argparse.Namespace) -> int:
    import zenoh

    from sim_server.control import ControlClient, ControlError, open_session

    connect = endpoints(args.connect)
    if not connect and not args.zenoh_config:
        raise ValueError("--connect ENDPOINT is required (e.g. tcp/127.0.0.1:7447)")
    verb, req = _request(args)
    check_zenoh_config(args)
    timeout = args.timeout or (10.0 + (req.get("n", 1) * 2.5 if verb == "step" else 0.0))
    try:
        with open_session(lambda: config_from_args(args), min(timeout, 10.0)) as s:
            ctl = ControlClient(s, args.sim_id, prefix=args.prefix)
            ctl.wait_server(timeout=min(timeout, 10.0))
            rep = ctl.request(verb, req, timeout=timeout)
    except ControlError as e:
        print(f"aamcm ctl: error: {e}", file=sys.stderr)
        return 1
    except zenoh.ZError as e:
        return zenoh_failure("ctl", e)
    if not rep.ok:
        print(f"aamcm ctl: {verb}: {rep.error}", file=sys.stderr)
        return 1
    if verb == "info":
        print(json.dumps(rep.data, indent=1))
    else:
        extra = f" {json.dumps(rep.data)}" if rep.data else ""
        print(f"ok {verb}: step {rep.step}, t = {rep.t:.0f} s{extra}")
    return 0
