"""Flag helpers shared by the zenoh subcommands (``sim``, ``agent``, ``ctl``, ``record``, ``router``, ...) and the
checks every command runs on its inputs before it starts anything (docs/deploy.md, "Failing well")."""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

from protocol import is_id
from sim_server.core.errors import ConfigError
from sim_server.episode import SEED_MAX, parse_energy

_ENDPOINT_RE = re.compile(r"(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})")
_UNIX_RE = re.compile(r"unixsock-stream/.+")


def endpoint(text: str) -> str:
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


def energy_range(text: str) -> tuple[float, float]:
    """argparse type of ``--energy LO-HI`` [kWh]."""
    try:
        return parse_energy(text)
    except ConfigError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def ident(text: str) -> str:
    """argparse type of a sim / host id."""
    if not is_id(text):
        raise argparse.ArgumentTypeError(f"invalid id {text!r}: use 1-64 letters, digits, '_', '.', '-'")
    return text


def seed_int(text: str) -> int:
    """argparse type of ``--seed`` / ``--day``: an integer in 0..2**63-1 (what msgpack and JSON carry exactly)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 0 <= v <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be in 0..{SEED_MAX} (2**63 - 1), not {text}")
    return v


def nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v >= 0 and v != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, not {text!r}")
    return v


def check_output(path: str | os.PathLike | None, flag: str, *, folder: bool = False) -> Path | None:
    """Check before a run that ``path`` (a file, or with ``folder`` a folder) can be written: its folder exists
    or can be created, and is writable. ValueError naming ``flag`` otherwise. Creates the folder."""
    if path is None:
        return None
    p = Path(path)
    d = p if folder else p.parent
    if not folder and p.is_dir():
        raise ValueError(f"{flag} {p}: is a folder, not a file")
    if folder and p.exists() and not p.is_dir():
        raise ValueError(f"{flag} {p}: exists and is not a folder")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"{flag} {p}: cannot create the folder {d} ({e.strerror or e})") from None
    if not os.access(d, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {p}: the folder {d} is not writable")
    if not folder and p.exists() and not os.access(p, os.W_OK):
        raise ValueError(f"{flag} {p}: the file is not writable")
    return p


def check_scenario(name: str, flag: str = "--scenario") -> str:
    """The scenario reference (``sim_server.episode.scenario_ref``) after checking that it loads; ValueError
    naming ``flag`` otherwise (so that a launcher fails at once, not in the process it starts)."""
    from sim_server.core.scenario import load_scenario, shipped_scenarios
    from sim_server.episode import scenario_ref

    if name not in shipped_scenarios() and not Path(name).is_dir():
        raise ValueError(f"{flag} {name}: no such shipped scenario ({', '.join(shipped_scenarios())}) or folder")
    try:
        load_scenario(name)
    except (ConfigError, OSError, ValueError) as e:
        raise ValueError(f"{flag} {name}: {e}") from None
    return scenario_ref(name)


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v > 0 and v != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number, not {text!r}")
    return v


def add_common_zenoh(p: argparse.ArgumentParser, *, listen: bool, connect: bool, default_mode: str | None) -> None:
    """``--listen`` / ``--connect`` (endpoints, repeatable or comma-separated), ``--zenoh-mode``,
    ``--zenoh-config``, ``--prefix``; the values land where ``protocol.zenoh_config.config_from_args`` looks.
    ``default_mode`` None: decided by :func:`zenoh_mode` (peer when listening, client when only connecting).
    Credentials are never flags: they come from the config file or the environment
    (``AAMCM_ZENOH_USER``, ``AAMCM_ZENOH_PASSWORD_FILE``; docs/deploy.md)."""
    g = p.add_argument_group("zenoh")
    if listen:
        g.add_argument("--listen", action="append", type=endpoint, default=[], metavar="ENDPOINT",
                       help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    if connect:
        g.add_argument("--connect", action="append", type=endpoint, default=[], metavar="ENDPOINT",
                       help="endpoint of the sim server (or a router), e.g. tcp/127.0.0.1:7447 (repeatable)")
    mode_help = default_mode or ("peer when it listens, client when it only connects" if listen else "client")
    g.add_argument("--zenoh-mode", choices=("peer", "client", "router"), default=default_mode,
                   help=f"zenoh session mode (default: {mode_help}; a --zenoh-config file's mode if it has one)")
    g.add_argument("--zenoh-config", metavar="FILE", default=None,
                   help="zenoh JSON5 config file (e.g. a role's config of docker/zenoh/, with its user name); the "
                        "flags above override it; multicast scouting stays off")
    g.add_argument("--prefix", default="aamcm", help="key prefix (default: aamcm)")


def endpoints(values: list[str]) -> list[str]:
    return [e for v in values for e in v.split(",")]


def zenoh_mode(args: argparse.Namespace) -> str | None:
    """The session mode: ``--zenoh-mode`` if given; else the config file's (None) when there is one; else peer
    for a process that listens and client for one that only connects."""
    if args.zenoh_mode:
        return args.zenoh_mode
    if getattr(args, "zenoh_config", None):
        return None
    return "peer" if getattr(args, "listen", None) else "client"


def check_zenoh_config(args: argparse.Namespace) -> None:
    """``--zenoh-config FILE`` exists and reads as a zenoh config, with the environment's credentials (ValueError
    naming the flag otherwise): checked before anything starts."""
    from protocol.zenoh_config import make_config

    f = getattr(args, "zenoh_config", None)
    if f is None:
        return
    if not os.path.isfile(f):
        raise ValueError(f"--zenoh-config {f}: no such file")
    try:
        make_config(mode=None, config_file=f)
    except ValueError as e:
        raise ValueError(f"--zenoh-config {f}: {e}") from None
