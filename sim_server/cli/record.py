"""``aamcm record``: subscribe to a sim's whole key space and write every sample into an MCAP file."""

from __future__ import annotations

import argparse

from protocol.zenoh_config import add_zenoh_args, check_zenoh_config, config_from_args

from .common import check_output, ident, nonneg_float, zenoh_failure


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record a sim's key space into an MCAP file",
                       description="Subscribe to aamcm/<sim>/** and write every sample (and liveliness change) "
                                   "into FILE.mcap until SIGINT/SIGTERM, --duration or, with --until-end, the "
                                   "end of the episode. Start it before the sim so the reset event is recorded "
                                   "(aamcm verify needs it). A server lost midway (killed, crashed) is waited for; "
                                   "when it comes back its messages form the next segment of the same file. Exit "
                                   "status 1 when it never reached the sim.")
    p.add_argument("--sim-id", required=True, type=ident, help="sim id to record")
    p.add_argument("--out", required=True, metavar="FILE.mcap", help="recording to write (parent folders created)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds (wall clock)")
    p.add_argument("--until-end", action="store_true",
                   help="stop by itself at the sim's end-of-episode event")
    p.add_argument("--timeout", type=nonneg_float, default=0.0, metavar="S",
                   help="give up (exit status 1) when no sim has appeared after S seconds (default 0: wait); also "
                        "how long an endpoint that is not up yet is retried (default 30 s)")
    p.add_argument("--reconnect-timeout", type=nonneg_float, default=0.0, metavar="S",
                   help="stop (exit status 1) when a lost server has not come back after S seconds (default 0: wait)")
    p.add_argument("--chunk-kib", type=int, default=256, metavar="KIB",
                   help="MCAP chunk size: at most this much (and 1 s) is lost if the recorder is killed")
    p.add_argument("--min-free-mb", type=float, default=64.0, metavar="MB",
                   help="refuse to start with less free disk space (default 64 MB)")
    p.add_argument("--health-file", default=None, metavar="FILE",
                   help="touch FILE about once a second while recording (container healthcheck)")
    add_zenoh_args(p)


def run(args: argparse.Namespace) -> int:
    import zenoh

    from protocol import keys as K
    from sim_server.recording.live import record

    K.check_prefix(args.prefix)
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be > 0 s, not {args.duration}")
    if args.chunk_kib < 4:
        raise ValueError(f"--chunk-kib must be >= 4, not {args.chunk_kib}")
    if not (args.connect or args.listen or args.zenoh_config):
        raise ValueError("give --connect ENDPOINT (the sim's endpoint, or a router), --listen or --zenoh-config")
    check_output(args.out, "--out")
    check_output(args.health_file, "--health-file")
    check_zenoh_config(args)

    def cfg() -> zenoh.Config:
        return config_from_args(args)

    try:
        return record(args.sim_id, cfg, args.out, prefix=args.prefix, duration=args.duration,
                      until_end=args.until_end, min_free_bytes=int(args.min_free_mb * 2**20),
                      chunk_size=args.chunk_kib * 1024, timeout=args.timeout or None,
                      reconnect_timeout=args.reconnect_timeout or None, connect_timeout=args.timeout or 30.0,
                      health_file=args.health_file)
    except zenoh.ZError as e:
        return zenoh_failure("record", e)
