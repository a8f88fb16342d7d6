"""zenoh session configuration shared by every aamcm process (the only module of ``protocol`` that imports
zenoh).

Rules (docs/protocol.md#10-zenoh-settings): multicast scouting is always off, endpoints are explicit, publishers
of states and actions use ``CongestionControl.BLOCK``. ``make_config`` builds a ``zenoh.Config`` that follows them;
``add_zenoh_args`` adds the shared command-line flags and ``config_from_args`` turns them into a config.

A note on topology, checked on zenoh 1.10 over loopback: peers do not forward data between two other
peers. Two processes that both *connect* to a server peer and listen nowhere never see each other's
publications (an agent's actions would not reach a recorder connected to the same server). Hence a
peer (or router) given no listen endpoint listens on ``tcp/127.0.0.1:0`` (loopback, any free port) so
that gossip can mesh the peers; a ``client`` listens nowhere and is routed by the peer or router it
connects to. Processes that only connect (agents, ``ctl``, recorders) work in either mode.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Sequence

import zenoh

BLOCK = zenoh.CongestionControl.BLOCK
"""Congestion control of every state / frame / action publisher: block rather than drop silently."""

PUBLISHER_QOS: dict = {"congestion_control": BLOCK}
"""Keyword arguments for ``session.declare_publisher(key, **PUBLISHER_QOS)`` / ``session.put``."""

MODES = ("peer", "client", "router")
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Endpoint used in examples and by ``aamcm demo``."""


def _endpoints(value: Sequence[str] | str | None, what: str) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        value = [value]
    out = []
    for e in value:
        if not isinstance(e, str) or not e.strip():
            raise ValueError(f"invalid {what} endpoint {e!r}")
        for part in e.split(","):  # "--connect a,b" is accepted
            if part.strip():
                out.append(part.strip())
    return out


def _insert(cfg: zenoh.Config, key: str, value: object) -> None:
    try:
        cfg.insert_json5(key, json.dumps(value))
    except zenoh.ZError as e:
        raise ValueError(f"zenoh config {key}={value!r} rejected: {e}") from None


def make_config(
    *,
    mode: str | None = "peer",
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | os.PathLike | None = None,
) -> zenoh.Config:
    """A zenoh config with multicast scouting disabled and explicit endpoints.

    ``mode``: ``peer`` | ``client`` | ``router``; None keeps the file's mode (or zenoh's default, peer).
    ``listen`` / ``connect``: endpoints such as ``tcp/127.0.0.1:7447`` (a comma-separated string is
    split). ``config_file``: a zenoh JSON5 config read first with ``zenoh.Config.from_file``; the
    arguments then override it (its endpoints are kept where ``listen`` / ``connect`` are empty).
    Without a file, a peer or router with no ``listen`` listens on ``tcp/127.0.0.1:0`` and a client
    listens nowhere. Whatever the file says, ``scouting/multicast/enabled`` ends up false.
    Raises ValueError for a bad mode, endpoint or file.
    """
    if mode is not None and mode not in MODES:
        raise ValueError(f"zenoh mode must be one of {', '.join(MODES)}, not {mode!r}")
    listen_l = _endpoints(listen, "listen")
    connect_l = _endpoints(connect, "connect")
    if config_file is not None:
        path = os.fspath(config_file)
        if not os.path.isfile(path):
            raise ValueError(f"zenoh config file {path!r} does not exist")
        try:
            cfg = zenoh.Config.from_file(path)
        except zenoh.ZError as e:
            raise ValueError(f"zenoh config file {path!r}: {e}") from None
    else:
        cfg = zenoh.Config()
    if mode is not None:
        _insert(cfg, "mode", mode)
    eff_mode = mode or json.loads(cfg.get_json("mode") or "null") or "peer"
    if listen_l:
        _insert(cfg, "listen/endpoints", listen_l)
    elif config_file is None:
        _insert(cfg, "listen/endpoints", [] if eff_mode == "client" else [LOOPBACK_ANY_PORT])
    if connect_l:
        _insert(cfg, "connect/endpoints", connect_l)
    elif config_file is None:
        _insert(cfg, "connect/endpoints", [])
    _insert(cfg, "scouting/multicast/enabled", False)
    return cfg


def add_zenoh_args(parser: argparse.ArgumentParser, *, mode_alias: bool | None = None) -> argparse.ArgumentParser:
    """Add the shared flags ``--listen``, ``--connect`` (repeatable, or comma-separated),
    ``--zenoh-mode`` (alias ``--mode``) and ``--zenoh-config`` to ``parser`` and return it.

    The parsed values land in ``args.listen``, ``args.connect``, ``args.zenoh_mode`` and
    ``args.zenoh_config``. ``aamcm sim`` already owns ``--mode`` (lockstep|fast|realtime, docs/cli.md#aamcm-sim), so the
    ``--mode`` alias is added only when ``mode_alias`` is true, or when it is None (default) and the
    parser has no ``--mode`` yet: add the stepping ``--mode`` first, or pass ``mode_alias=False``.
    """
    if mode_alias is None:
        mode_alias = "--mode" not in parser._option_string_actions
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    flags = ["--zenoh-mode", "--mode"] if mode_alias else ["--zenoh-mode"]
    g.add_argument(*flags, dest="zenoh_mode", choices=MODES, default=None, help="zenoh session mode (default: peer)")
    g.add_argument(
        "--zenoh-config",
        default=None,
        metavar="FILE",
        help="zenoh JSON5 config file; the flags above override it; multicast scouting stays off",
    )
    return parser


def config_from_args(args: argparse.Namespace, *, default_mode: str = "peer") -> zenoh.Config:
    """``make_config`` from the flags added by :func:`add_zenoh_args`."""
    mode = getattr(args, "zenoh_mode", None)
    cfile = getattr(args, "zenoh_config", None)
    if mode is None and cfile is None:
        mode = default_mode
    return make_config(
        mode=mode,
        listen=getattr(args, "listen", None) or (),
        connect=getattr(args, "connect", None) or (),
        config_file=cfile,
    )


def collect(config: zenoh.Config, key_expr: str, seconds: float) -> list[tuple[str, bytes]]:
    """Open a session with ``config``, subscribe to ``key_expr`` for ``seconds`` and return the samples
    received as ``(key, payload)`` (used by ``python -m protocol.conformance --sim-id``)."""
    got: list[tuple[str, bytes]] = []
    with zenoh.open(config) as session:
        sub = session.declare_subscriber(key_expr, lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
        try:
            time.sleep(seconds)
        finally:
            sub.undeclare()
    return list(got)
