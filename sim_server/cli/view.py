"""``aamcm view``: a live map of a running sim, or a player for a recording, in the browser (docs/view.md)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from protocol.zenoh_config import add_zenoh_args, check_zenoh_config, config_from_args, endpoints

from .common import ident


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="watch a running sim (or play a recording) in the browser",
                       description="Serve a page on http://127.0.0.1:PORT/ that shows a running sim live (with "
                                   "--sim-id and --connect: traffic, hazards, hosts, HOLD/OP/FF/step) or plays "
                                   "a recording (FILE.mcap: slider, play/pause, speed). Works offline; Ctrl-C "
                                   "stops it.")
    p.add_argument("file", nargs="?", metavar="FILE.mcap", help="a recording to play instead of a live sim")
    p.add_argument("--sim-id", type=ident, default=None, help="id of the running sim to show")
    p.add_argument("--port", type=int, default=8765, help="HTTP port on 127.0.0.1 (default 8765; 0 = any free)")
    p.add_argument("--rate", type=float, default=10.0, metavar="HZ",
                   help="display updates per second, at most 10 (default 10)")
    p.add_argument("--speed", type=float, default=60.0, metavar="X",
                   help="recording: initial play speed [sim s per wall s] (default 60)")
    p.add_argument("--play", action="store_true", help="recording: start playing at once")
    add_zenoh_args(p, listen=False, default_mode="client")


def _check(args: argparse.Namespace) -> None:
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port must be in 0..65535, not {args.port}")
    if not 0 < args.rate <= 10.0:
        raise ValueError(f"--rate must be in (0, 10] updates per second, not {args.rate:g}")
    if not 0 < args.speed <= 100_000:
        raise ValueError(f"--speed must be in (0, 100000], not {args.speed:g}")
    if args.file is not None:
        if args.sim_id or args.connect:
            raise ValueError("give either a recording FILE or --sim-id/--connect of a live sim, not both")
    else:
        if not args.sim_id:
            raise ValueError("give a recording FILE.mcap, or --sim-id ID and --connect ENDPOINT of a running sim")
        if not args.connect and not args.zenoh_config:
            raise ValueError("--connect ENDPOINT is required with --sim-id (e.g. tcp/127.0.0.1:7447)")


def run(args: argparse.Namespace) -> int:
    from protocol import keys as K
    from sim_server.view.server import ViewServer

    _check(args)
    K.check_prefix(args.prefix)
    if args.file is not None:
        from sim_server.recording.reader import read_recording
        from sim_server.view.player import RecordingPlayer

        rec = read_recording(args.file)  # RecordingError (exit 2) when unreadable
        if not rec.complete:
            print(f"aamcm view: warning: {rec.stop_reason}", file=sys.stderr)
        source = RecordingPlayer(rec, speed=args.speed)
        if args.play:
            source.command({"play": True})
        what = f"recording {rec.path.name}: {source.count} frames"
    else:
        from sim_server.view.live import LiveSource

        check_zenoh_config(args)
        source = LiveSource(args.sim_id, lambda: config_from_args(args), prefix=args.prefix)
        what = f"sim {args.sim_id} via {', '.join(endpoints(args.connect)) or args.zenoh_config}"
    try:
        server = ViewServer(source, port=args.port, rate_hz=args.rate)
    except OSError as e:
        raise ValueError(f"cannot listen on 127.0.0.1:{args.port}: {e.strerror or e}") from None
    stop = threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        try:
            server.start()
        except Exception as e:  # the zenoh session did not open
            print(f"aamcm view: error: {e}", file=sys.stderr)
            return 1
        print(f"aamcm view: serving {server.url} ({what})", flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        server.close()
        for sig, h in old.items():
            signal.signal(sig, h)
    print("aamcm view: stopped", flush=True)
    return 0
