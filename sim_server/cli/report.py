"""``aamcm report``: the metrics table and figures of a recording, from the recording alone.

What it writes: docs/recording.md#reports.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="metrics table and figures from a recording",
                       description="Terminal-state fractions per agent (mean, ±2σ bootstrapped), reward, contingency "
                                   "actions, time in flight and P_c per flight, a track map with the hazard centres "
                                   "and the terminal-state bar chart, written as results.json, results.md and PNGs.")
    p.add_argument("file", metavar="FILE", help="recording (.mcap)")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default: FILE without .mcap + _report)")
    p.add_argument("--by", choices=("kind", "host"), default="kind",
                   help="group flights by agent kind (default) or by agent host")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def run(args: argparse.Namespace) -> int:
    from sim_server.recording.reader import read_recording
    from sim_server.recording.report import build_report
    from sim_server.summary import terminal_table

    rec = read_recording(args.file)
    if not rec.complete:
        print(f"aamcm report: warning: {rec.stop_reason}", file=sys.stderr)
    out = Path(args.out) if args.out else Path(args.file).with_name(Path(args.file).stem + "_report")
    doc = build_report(rec, out, by=args.by, figures=not args.no_figures)
    if doc["agents"]:
        print(terminal_table(doc))
    else:
        print("no flight ended while recording")
    print(f"\nwrote {out / 'results.json'}, {out / 'results.md'}" + ("" if args.no_figures else " and figures"))
    return 0
