"""zenoh session configuration shared by every aamcm process (the only module of ``protocol`` that imports
zenoh).

Rules (docs/protocol.md#10-zenoh-settings): multicast scouting is always off, endpoints are explicit, publishers
of states and actions use ``CongestionControl.BLOCK``. ``make_config`` builds a ``zenoh.Config`` that follows them;
``add_zenoh_args`` declares the zenoh command-line flags of every aamcm command (the one place they are
written) and ``config_from_args`` turns them into a config.

A note on topology, checked on zenoh 1.10 over loopback: peers do not forward data between two other
peers. Two processes that both *connect* to a server peer and listen nowhere never see each other's
publications (an agent's actions would not reach a recorder connected to the same server). Hence a
peer (or router) given no listen endpoint listens on ``tcp/127.0.0.1:0`` (loopback, any free port) so
that gossip can mesh the peers; a ``client`` listens nowhere and is routed by the peer or router it
connects to. Processes that only connect (agents, ``ctl``, recorders) work in either mode.

Credentials (zenoh's ``usrpwd``, docs/deploy.md) never come from the command line: from the config file
(``transport/auth/usrpwd``) or from the environment, which overrides the file:

- ``AAMCM_ZENOH_USER``: the user name of this process;
- ``AAMCM_ZENOH_PASSWORD_FILE``: a file holding its password (e.g. a docker secret), or
  ``AAMCM_ZENOH_PASSWORD``: the password itself;
- ``AAMCM_ZENOH_USERS_FILE``: a router's ``user:password`` dictionary;
- ``AAMCM_ZENOH_TLS_ROOT_CA``, ``AAMCM_ZENOH_TLS_CERT``, ``AAMCM_ZENOH_TLS_KEY``: TLS files (the CA that
  signed the router's certificate; a router's own certificate and private key).

:func:`explain_open_failure` turns zenoh's "Unable to connect" into one line that says whether nothing
listens at the endpoint or the router there refused the session (wrong or missing credentials, TLS).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import time
from collections.abc import Mapping, Sequence

import zenoh

BLOCK = zenoh.CongestionControl.BLOCK
"""Congestion control of every state / frame / action publisher: block rather than drop silently."""

PUBLISHER_QOS: dict = {"congestion_control": BLOCK}
"""Keyword arguments for ``session.declare_publisher(key, **PUBLISHER_QOS)`` / ``session.put``."""

MODES = ("peer", "client", "router")
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"

CONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2.0}
"""Reconnection pacing of every aamcm session (unless its config file sets ``connect/retry``)."""

ENV_USER = "AAMCM_ZENOH_USER"
ENV_PASSWORD = "AAMCM_ZENOH_PASSWORD"
ENV_PASSWORD_FILE = "AAMCM_ZENOH_PASSWORD_FILE"
ENV_USERS_FILE = "AAMCM_ZENOH_USERS_FILE"
ENV_TLS = {
    "AAMCM_ZENOH_TLS_ROOT_CA": "transport/link/tls/root_ca_certificate",
    "AAMCM_ZENOH_TLS_CERT": "transport/link/tls/listen_certificate",
    "AAMCM_ZENOH_TLS_KEY": "transport/link/tls/listen_private_key",
}
"""TLS files from the environment -> the zenoh config keys they set."""
ENV_VARS = (ENV_USER, ENV_PASSWORD, ENV_PASSWORD_FILE, ENV_USERS_FILE, *ENV_TLS)
"""Environment variables that carry credentials (they override the config file)."""


class ConnectFailure(ValueError, zenoh.ZError):
    """A session could not be opened: nothing listens at the endpoint, or the router there refused it.
    The message is one line naming the endpoint (``aamcm`` commands exit with status 2). It is also a
    ``zenoh.ZError``, so callers that caught zenoh's own error from ``zenoh.open`` still catch it."""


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
        cfg = _from_file(path)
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
    if _get(cfg, "connect/retry") is None:
        # reconnect to a server or router that went away within a second of its return (zenoh's default
        # backs off to 4 s)
        _insert(cfg, "connect/retry", CONNECT_RETRY)
    apply_credentials(cfg, os.environ, source=os.fspath(config_file) if config_file is not None else None)
    return cfg


def _json5_subset(text: str) -> object:
    """JSON with ``//`` and ``/* */`` comments and trailing commas (what our shipped configs use), or None."""
    out, i, n, in_str = [], 0, len(text), False
    while i < n:
        c = text[i]
        if in_str:
            out.append(c)
            if c == "\\" and i + 1 < n:
                out.append(text[i + 1])
                i += 1
            elif c == '"':
                in_str = False
        elif c == '"':
            in_str = True
            out.append(c)
        elif text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            i = n if j < 0 else j + 2
            continue
        else:
            out.append(c)
        i += 1
    try:
        return json.loads(re.sub(r",(\s*[}\]])", r"\1", "".join(out)))
    except ValueError:
        return None


def _from_file(path: str) -> zenoh.Config:
    """``zenoh.Config.from_file``; a file that names a usrpwd user whose password comes from the environment
    (zenoh refuses a user without a password) is read without it, and the user put back afterwards."""
    try:
        return zenoh.Config.from_file(path)
    except zenoh.ZError as e:
        err = str(e).split(" at /", 1)[0]
    try:
        doc = _json5_subset(open(path, encoding="utf-8").read())  # noqa: SIM115
    except OSError as e:
        raise ValueError(f"zenoh config file {path!r}: {e.strerror or e}") from None
    up = doc.get("transport", {}).get("auth", {}).get("usrpwd") if isinstance(doc, dict) else None
    if not (isinstance(up, dict) and up.get("user") and not up.get("password")):
        raise ValueError(f"zenoh config file {path!r}: {err[:300]}")
    user = up.pop("user")
    try:
        cfg = zenoh.Config.from_json5(json.dumps(doc))
    except zenoh.ZError as e:
        raise ValueError(f"zenoh config file {path!r}: {str(e).split(' at /', 1)[0][:300]}") from None
    _insert(cfg, "transport/auth/usrpwd/user", user)
    return cfg


def _get(cfg: zenoh.Config, key: str) -> object:
    try:
        return json.loads(cfg.get_json(key) or "null")
    except (zenoh.ZError, ValueError):
        return None


def apply_credentials(cfg: zenoh.Config, env: Mapping[str, str], *, source: str | None = None) -> None:
    """Put the credentials of ``env`` (:data:`ENV_VARS`) into ``cfg``. Raises ValueError for a password file
    that cannot be read, both a password and a password file, or a user without a password."""
    user = env.get(ENV_USER)
    if user:
        _insert(cfg, "transport/auth/usrpwd/user", user)
    pw_file, pw = env.get(ENV_PASSWORD_FILE), env.get(ENV_PASSWORD)
    if pw_file and pw:
        raise ValueError(f"set {ENV_PASSWORD_FILE} or {ENV_PASSWORD}, not both")
    if pw_file:
        try:
            text = open(pw_file, encoding="utf-8").read()  # noqa: SIM115 - small file, read at once
        except OSError as e:
            raise ValueError(f"{ENV_PASSWORD_FILE}={pw_file}: cannot read it ({e.strerror or e})") from None
        pw = text.strip("\r\n")
        if not pw:
            raise ValueError(f"{ENV_PASSWORD_FILE}={pw_file}: the file is empty")
    if pw:
        _insert(cfg, "transport/auth/usrpwd/password", pw)
    users = env.get(ENV_USERS_FILE)
    if users:
        if not os.path.isfile(users):
            raise ValueError(f"{ENV_USERS_FILE}={users}: no such file")
        _insert(cfg, "transport/auth/usrpwd/dictionary_file", os.path.abspath(users))
    for var, key in ENV_TLS.items():
        f = env.get(var)
        if f:
            if not os.path.isfile(f):
                raise ValueError(f"{var}={f}: no such file")
            _insert(cfg, key, os.path.abspath(f))
    u = _get(cfg, "transport/auth/usrpwd/user")
    if u and not _get(cfg, "transport/auth/usrpwd/password"):
        where = f"{source} names" if source else f"{ENV_USER} names"
        raise ValueError(f"{where} zenoh user {u!r} but no password is given: set {ENV_PASSWORD_FILE} (or "
                         f"{ENV_PASSWORD}) in the environment")


def config_user(cfg: zenoh.Config) -> str | None:
    """The usrpwd user name this config logs in with, or None (anonymous)."""
    u = _get(cfg, "transport/auth/usrpwd/user")
    return u if isinstance(u, str) and u else None


def config_endpoints(cfg: zenoh.Config, what: str = "connect") -> list[str]:
    """The ``connect`` (or ``listen``) endpoints of ``cfg`` as a flat list."""
    v = _get(cfg, f"{what}/endpoints")
    if isinstance(v, dict):  # per-mode lists
        v = [e for lst in v.values() if isinstance(lst, list) for e in lst]
    return [e for e in v if isinstance(e, str)] if isinstance(v, list) else []


_HOSTPORT_RE = re.compile(r"^(tcp|tls|quic|udp|ws)/(\[[^\]]+\]|[^:/]+):(\d+)")


def reachable(endpoint: str, timeout: float = 1.0) -> tuple[bool, str]:
    """Whether a TCP connection to ``endpoint`` (``tcp/``, ``tls/``, ``ws/`` HOST:PORT) opens; ``(ok, why)``."""
    m = _HOSTPORT_RE.match(endpoint)
    if m is None or m.group(1) in ("udp", "quic"):
        return True, "not a TCP endpoint"
    host = m.group(2).strip("[]")
    try:
        with socket.create_connection((host, int(m.group(3))), timeout=timeout):
            return True, "open"
    except OSError as e:
        return False, (e.strerror or str(e) or type(e).__name__).lower()


def explain_open_failure(cfg: zenoh.Config, error: BaseException | str, *, waited: float | None = None) -> str:
    """One line on why ``zenoh.open(cfg)`` failed: the endpoints that nothing answers at, or, when a TCP
    connection opens but zenoh still fails, a refused session (credentials, TLS or a full router)."""
    eps = config_endpoints(cfg, "connect")
    text = str(error).split(" at /", 1)[0].strip()
    if not eps:
        return f"zenoh could not open a session: {text}"
    checks = [(e, *reachable(e)) for e in eps]
    dead = [(e, why) for e, ok, why in checks if not ok]
    after = f" after {waited:.0f} s" if waited else ""
    if len(dead) == len(checks):
        e, why = dead[0]
        more = f" (and {len(dead) - 1} more endpoints)" if len(dead) > 1 else ""
        return f"cannot reach {e}{more}: {why}{after}"
    e = next(e for e, ok, _ in checks if ok)
    user = config_user(cfg)
    who = f"user {user!r}" if user else "an anonymous session (no user name)"
    tls = " or its TLS certificate" if e.startswith("tls/") else ""
    return (f"{e}: the zenoh router there refused {who}: wrong or missing credentials{tls} (set "
            f"{ENV_USER} and {ENV_PASSWORD_FILE}, or use the role's --zenoh-config)")


_ENDPOINT_RE = re.compile(r"(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})")
_UNIX_RE = re.compile(r"unixsock-stream/.+")

_DEFAULT_MODE = "zenoh_default_mode"
"""Where :func:`add_zenoh_args` keeps a command's default session mode in the parsed namespace."""


def endpoint_arg(text: str) -> str:
    """argparse type of a zenoh endpoint: ``tcp/127.0.0.1:7447`` (or ``udp``/``tls``/``quic``/``ws`` host:port,
    ``unixsock-stream/PATH``). Several may be given comma-separated."""
    parts = [p.strip() for p in str(text).split(",") if p.strip()]
    if not parts:
        raise argparse.ArgumentTypeError(f"empty endpoint {text!r}")
    for p in parts:
        m = _ENDPOINT_RE.fullmatch(p)
        if m is None and _UNIX_RE.fullmatch(p) is None:
            raise argparse.ArgumentTypeError(
                f"invalid endpoint {p!r}: expected PROTO/HOST:PORT, e.g. tcp/127.0.0.1:7447")
        if m is not None and not 0 < int(m.group(3)) <= 65535:
            raise argparse.ArgumentTypeError(f"invalid endpoint {p!r}: port must be in 1..65535")
    return ",".join(parts)


def add_zenoh_args(
    parser: argparse.ArgumentParser,
    *,
    listen: bool = True,
    connect: bool = True,
    mode: bool = True,
    config: bool = True,
    prefix: bool = True,
    default_mode: str | None = None,
    listen_help: str = "endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    connect_help: str = "endpoint of the sim server (or a router), e.g. tcp/127.0.0.1:7447 (repeatable)",
) -> argparse._ArgumentGroup:
    """The zenoh flags of every aamcm command, in one ``zenoh`` group of ``parser`` (returned): ``--listen`` and
    ``--connect`` (endpoints, checked; repeatable or comma-separated), ``--zenoh-mode``, ``--zenoh-config`` and
    ``--prefix`` (the key prefix); each can be left out. The values land in ``args.listen``, ``args.connect``,
    ``args.zenoh_mode``, ``args.zenoh_config`` and ``args.prefix``, where :func:`zenoh_mode`,
    :func:`check_zenoh_config` and :func:`config_from_args` read them.

    ``default_mode``: the session mode without ``--zenoh-mode`` and without a config file that sets one; None:
    peer when the process listens, client when it only connects. Credentials are never flags: they come from
    the config file or the environment (``AAMCM_ZENOH_USER``, ``AAMCM_ZENOH_PASSWORD_FILE``; docs/deploy.md).
    """
    g = parser.add_argument_group("zenoh")
    if listen:
        g.add_argument("--listen", action="append", type=endpoint_arg, default=[], metavar="ENDPOINT",
                       help=listen_help)
    if connect:
        g.add_argument("--connect", action="append", type=endpoint_arg, default=[], metavar="ENDPOINT",
                       help=connect_help)
    if mode:
        shown = default_mode or ("peer when it listens, client when it only connects" if listen else "client")
        g.add_argument("--zenoh-mode", choices=MODES, default=None,
                       help=f"zenoh session mode (default: {shown}"
                            + ("; a --zenoh-config file's mode if it has one)" if config else ")"))
        parser.set_defaults(**{_DEFAULT_MODE: default_mode})
    if config:
        g.add_argument("--zenoh-config", metavar="FILE", default=None,
                       help="zenoh JSON5 config file (e.g. a role's config of docker/zenoh/, with its user name); "
                            "the flags above override it; multicast scouting stays off")
    if prefix:
        g.add_argument("--prefix", default="aamcm", help="key prefix (default: aamcm)")
    return g


def endpoints(values: Sequence[str] | None) -> list[str]:
    """The endpoints of repeated, comma-separated ``--listen`` / ``--connect`` values, one per item."""
    return [e for v in values or () for e in v.split(",")]


def zenoh_mode(args: argparse.Namespace) -> str | None:
    """The session mode of parsed :func:`add_zenoh_args` flags: ``--zenoh-mode`` if given; else the config
    file's (None) when there is one; else the command's default; else peer for a process that listens and
    client for one that only connects."""
    if getattr(args, "zenoh_mode", None):
        return args.zenoh_mode
    if getattr(args, "zenoh_config", None):
        return None
    default = getattr(args, _DEFAULT_MODE, None)
    if default:
        return default
    return "peer" if getattr(args, "listen", None) else "client"


def check_zenoh_config(args: argparse.Namespace) -> None:
    """``--zenoh-config FILE`` exists and reads as a zenoh config, with the environment's credentials (ValueError
    naming the flag otherwise): checked before anything starts."""
    f = getattr(args, "zenoh_config", None)
    if f is None:
        return
    if not os.path.isfile(f):
        raise ValueError(f"--zenoh-config {f}: no such file")
    try:
        make_config(mode=None, config_file=f)
    except ValueError as e:
        raise ValueError(f"--zenoh-config {f}: {e}") from None


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    """``make_config`` from the flags added by :func:`add_zenoh_args` (the mode: :func:`zenoh_mode`)."""
    return make_config(
        mode=zenoh_mode(args),
        listen=endpoints(getattr(args, "listen", None)),
        connect=endpoints(getattr(args, "connect", None)),
        config_file=getattr(args, "zenoh_config", None),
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
