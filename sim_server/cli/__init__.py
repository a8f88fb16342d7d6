"""The ``aamcm`` command line: one console script, one module per subcommand (docs/cli.md).

Each subcommand module exposes ``add_parser(subparsers)`` and ``run(args) -> int``. Exit status: 0 on
success, 2 on bad usage or bad input (one-line reason on stderr), 1 otherwise.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from sim_server.core.errors import AamcmError

# subcommand -> module; imported only when used, so `aamcm sim` never imports torch
SUBCOMMANDS = {
    "demo": "sim_server.cli.demo",
    "sim": "sim_server.cli.sim",
    "agent": "agent_client.cli.agent",
    "ctl": "sim_server.cli.ctl",
    "record": "sim_server.cli.record",
    "router": "sim_server.cli.router",
    "replay": "sim_server.cli.replay",
    "verify": "sim_server.cli.verify",
    "export": "sim_server.cli.export",
    "report": "sim_server.cli.report",
    "view": "sim_server.cli.view",
    "eval": "agent_client.cli.eval",
    "train": "agent_client.cli.train",
}


def _available() -> dict[str, object]:
    mods = {}
    for name, path in SUBCOMMANDS.items():
        try:
            mods[name] = importlib.import_module(path)
        except ModuleNotFoundError as e:
            if e.name and (e.name == path or path.startswith(e.name + ".")):
                continue  # that subcommand is not built in this version
            raise
    return mods


class _Parser(argparse.ArgumentParser):
    """Bad usage: one line on stderr (``aamcm sim: error: ...``), exit status 2 (docs/cli.md#conventions)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    """The ``aamcm`` argument parser with every subcommand, and the subcommand modules by name (what a test
    uses to check that a command line, e.g. one of docker/compose.yaml, parses)."""
    parser = _Parser(prog="aamcm", description="Contingency-management testbed for AAM traffic.")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    mods = _available()
    for mod in mods.values():
        mod.add_parser(sub)
    return parser, mods


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    parser, mods = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # the command line as given (recorded by train)
    if args.verbose:
        logging.getLogger().setLevel(logging.DEBUG if args.verbose > 1 else logging.INFO)
    if not args.command:
        parser.print_help()
        return 2
    try:
        return int(mods[args.command].run(args) or 0)
    except (AamcmError, ValueError, FileNotFoundError, PermissionError, IsADirectoryError) as e:
        print(f"aamcm {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
