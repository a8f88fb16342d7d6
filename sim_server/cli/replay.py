"""``aamcm replay``: publish a recording back onto zenoh at its original pace × speed."""

from __future__ import annotations

import argparse

from protocol.zenoh_config import add_zenoh_args, check_zenoh_config, config_from_args

from .common import zenoh_failure


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="publish a recording back onto zenoh",
                       description="Republish the messages of a recording in their recorded order and pace "
                                   "(--speed 2: twice as fast; 0: as fast as possible), so that viewers and agents "
                                   "under test can run against it. Control queries are answered read-only "
                                   "(info, claim); the recorded queries and liveliness records are not replayed.")
    p.add_argument("file", metavar="FILE", help="recording (.mcap)")
    p.add_argument("--speed", type=float, default=1.0, help="pace factor (default 1; 0 = as fast as possible)")
    p.add_argument("--sim-id", dest="new_sim", default=None, metavar="NEW",
                   help="publish under this sim id instead of the recorded one")
    p.add_argument("--only", default=None, metavar="KINDS",
                   help="comma-separated channel kinds to publish (frame,state,clock,events,applied,actions,"
                        "action,errors); default: all")
    p.add_argument("--wait", type=float, default=5.0, metavar="S",
                   help="wait up to S seconds for a frame subscriber before starting (default 5)")
    p.add_argument("--wait-hosts", type=int, default=0, metavar="N",
                   help="also wait (up to --wait) for N agent hosts to claim aircraft: agents under test")
    p.add_argument("--no-ctl", action="store_true", help="do not serve the read-only control queryable and token")
    add_zenoh_args(p, default_mode="peer", listen_help="endpoint to listen on (default tcp/127.0.0.1:7447 when no "
                   "--connect or --zenoh-config is given; repeatable)",
                   connect_help="endpoint to connect to (a recorder, a router), e.g. tcp/127.0.0.1:7447 (repeatable)")


def run(args: argparse.Namespace) -> int:
    import zenoh

    from protocol import keys as K
    from sim_server.recording.live import replay
    from sim_server.recording.reader import read_recording

    K.check_prefix(args.prefix)
    if args.new_sim is not None:
        K.check_id(args.new_sim, "sim id")
    if args.wait_hosts < 0 or not args.wait >= 0:
        raise ValueError("--wait and --wait-hosts must be >= 0")
    kinds = [k.strip() for k in args.only.split(",") if k.strip()] if args.only else None
    check_zenoh_config(args)
    rec = read_recording(args.file)
    if not (args.connect or args.listen or args.zenoh_config):
        args.listen = ["tcp/127.0.0.1:7447"]
    cfg = config_from_args(args)
    try:
        return replay(rec, cfg, speed=args.speed, new_sim=args.new_sim, prefix=args.prefix, kinds=kinds,
                      wait_s=args.wait, wait_hosts=args.wait_hosts, serve_ctl=not args.no_ctl)
    except zenoh.ZError as e:
        return zenoh_failure("replay", e)
