"""argparse types shared by the subcommands and the checks every command runs on its inputs before it starts
anything (docs/deploy.md, "Failing well"). The zenoh flags are declared by
:func:`protocol.zenoh_config.add_zenoh_args`."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from protocol import is_id
from sim_server.core.errors import ConfigError
from sim_server.episode import SEED_MAX, parse_energy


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
    """argparse type of a finite number >= 0."""
    return _number(text, lambda v: v >= 0, "a number >= 0")


def _number(text: str, ok, must: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (ok(v) and v != float("inf")):  # nan fails ok()
        raise argparse.ArgumentTypeError(f"must be {must}, not {text!r}")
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
    """argparse type of a finite number > 0."""
    return _number(text, lambda v: v > 0, "a positive number")


def zenoh_failure(command: str, e: BaseException) -> int:
    """Say in one line on stderr that zenoh failed in ``aamcm COMMAND``; exit status 1. A
    :class:`~protocol.zenoh_config.ConnectFailure` (also a ValueError: one line naming the endpoint) is raised
    again, for the CLI to print with exit status 2."""
    if isinstance(e, ValueError):
        raise e
    print(f"aamcm {command}: error: zenoh: {str(e).split(' at /', 1)[0]}", file=sys.stderr)
    return 1
