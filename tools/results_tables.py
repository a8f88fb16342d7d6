"""Print the Markdown tables of docs/results.md from the ``results.json`` files of ``aamcm eval`` runs.

The results page joins several runs of the same block (task, energy range, days, seed): the heuristic
baselines in one run, the DRL agents (with ``heuristic`` flown again, so that their paired differences are
taken within one run) in another. ``heuristic`` is deterministic, so its block must be identical in every run
of the same block; this script checks that before it joins them, so a table never mixes two benchmarks.

    python tools/results_tables.py RUN_DIR [RUN_DIR ...]      # each holding results.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from sim_server.core.terminal import LOSS_OF_CONTROL, REACHED_VERTIPORT, TERMINAL_STATES
from sim_server.summary import bootstrap_difference

PAPER = {"nominal": "46.2", "heuristic": "76.1 ± 6.07", "sacd-a": "95.2 ± 1.08", "d2mav-a": "91.6 ± 1.29"}


def pct(iv: dict, digits: int = 1) -> str:
    half = (iv["hi"] - iv["lo"]) / 2
    return f"{100 * iv['mean']:.{digits}f} ± {100 * half:.{digits}f}"


def diff(iv: dict) -> str:
    return f"{100 * iv['mean']:+.1f} [{100 * iv['lo']:+.1f}, {100 * iv['hi']:+.1f}]"


def _day_columns(counts: list[list[int]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-day terminal counts -> per-flight (day, reached, loss of control) columns. The paired bootstrap
    depends on per-day sums only, so this gives exactly what eval computes from its per-flight columns."""
    c = np.asarray(counts, dtype=np.int64)
    days = np.repeat(np.repeat(np.arange(len(c)), c.shape[1]), c.ravel())
    state = np.tile(np.arange(c.shape[1]), len(c)).repeat(c.ravel())
    # the columns of per_day_terminal_counts are the terminal codes, in TERMINAL_STATES order
    return days, np.isin(state, REACHED_VERTIPORT), state == LOSS_OF_CONTROL


def paired(doc_a: dict, a: str, doc_b: dict, b: str) -> tuple[dict, dict]:
    """Paired differences a − b (reached, loss of control) of two agents flown on the same days, possibly in
    two runs of the same block, from their per-day terminal counts (same bootstrap as ``aamcm eval``)."""
    da, ra, la = _day_columns(doc_a["per_day_terminal_counts"][a])
    db, rb, lb = _day_columns(doc_b["per_day_terminal_counts"][b])
    n = int(doc_a.get("n_boot", 1000))
    return bootstrap_difference(ra, da, rb, db, n_boot=n), bootstrap_difference(la, da, lb, db, n_boot=n)


def load_block(dirs: list[Path]) -> tuple[dict, dict, dict, dict]:
    """(header, agents, paired reached diffs, paired LOC diffs) of one block joined from several runs; an
    agent of a run without the baseline is compared with the baseline of the run that has it."""
    docs = [json.loads((d / "results.json").read_text()) for d in dirs]
    key = {(d["task"], tuple(d["energy_kwh"]), d["days"], d["seed"]) for d in docs}
    if len(key) != 1:
        raise SystemExit(f"runs of different blocks cannot be joined: {sorted(key)}")
    agents: dict = {}
    reached: dict = {}
    loc: dict = {}
    for d in docs:
        for name, block in d["agents"].items():
            if name in agents and agents[name]["terminal"] != block["terminal"]:
                raise SystemExit(f"{name} differs between runs of the same block: not the same benchmark")
            agents.setdefault(name, block)
    base = next((d["baseline"] for d in docs if d.get("baseline") in d["agents"] and d["baseline"] == "heuristic"),
                docs[0].get("baseline", "heuristic"))
    for d in docs:  # only the differences against the block's one baseline
        reached.update({k: v for k, v in d.get("comparisons", {}).items() if k.endswith(f" − {base}")})
        loc.update({k: v for k, v in d.get("comparisons_loss_of_control", {}).items() if k.endswith(f" − {base}")})
    home = next((d for d in docs if base in d["agents"]), None)
    if home is not None:
        for d in docs:
            if base in d["agents"]:
                continue
            for name in d["agents"]:
                key = f"{name} − {base}"
                if key not in reached:
                    reached[key], loc[key] = paired(d, name, home, base)
    return docs[0], agents, reached, loc


def block_tables(dirs: list[Path]) -> str:
    head, agents, reached, loc = load_block(dirs)
    order = [a for a in ("nominal", "heuristic", "heuristic-plus", "heuristic-risk", "sacd-a", "d2mav-a")
             if a in agents] + [a for a in agents if a not in PAPER and a not in
                                ("heuristic-plus", "heuristic-risk")]
    lo, hi = head["energy_kwh"]
    wall = ", ".join(f"{json.loads((d / 'results.json').read_text())['wall_time_s']:.0f} s" for d in dirs)
    out = [f"### {head['task']}, {lo:g}–{hi:g} kWh, {head['days']} days (seed {head['seed']}; eval wall time {wall})",
           "", "| | " + " | ".join(f"`{a}`" for a in order) + " |", "|---" * (len(order) + 1) + "|"]
    out.append("| **reached a vertiport** | " + " | ".join(f"**{pct(agents[a]['reached_vertiport'])}**"
                                                        for a in order) + " |")
    for s in TERMINAL_STATES:
        out.append(f"| {s.replace('_', ' ')} | " + " | ".join(pct(agents[a]["terminal"][s]) for a in order) + " |")
    out.append("| flights | " + " | ".join(f"{agents[a]['flights']:,}" for a in order) + " |")
    out.append("| contingency actions / flight | " + " | ".join(f"{agents[a]['actions_per_flight']:.2f}"
                                                            for a in order) + " |")
    if head.get("ground_risk", {}).get("modelled"):
        out.append("| falls: P_c mean | " + " | ".join(_num(agents[a]["falls"]["p_casualty_mean"]) for a in order)
                   + " |")
        out.append("| expected casualty events per 3-h window (falls) | " + " | ".join(
            _num(agents[a]["falls"]["expected_casualty_events_per_window"], 2) for a in order) + " |")
        out.append("| expected casualty events per flight-hour (falls) | " + " | ".join(
            _num(agents[a]["falls"]["expected_casualty_events_per_flight_hour"], 4) for a in order) + " |")
    if head["task"] == "T5" and (lo, hi) == (20, 250):
        out.append("| paper (T5, 20–250 kWh), reached | " + " | ".join(PAPER.get(a, "") for a in order) + " |")
    base = head.get("baseline", "heuristic")
    if reached:
        out += ["", f"Paired differences against `{base}` (points, ±2σ; the same days resampled for both):", "",
                "| difference | reached a vertiport | loss of control |", "|---|---|---|"]
        for k in reached:
            a, _, b = k.partition(" − ")
            out.append(f"| `{a}` − `{b}` | {diff(reached[k])} | {diff(loc[k]) if k in loc else ''} |")
    return "\n".join(out) + "\n"


def _num(x: float | None, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="folders holding results.json of the same block")
    a = p.parse_args(argv)
    for d in a.runs:
        if not (d / "results.json").is_file():
            print(f"results_tables: no results.json in {d}", file=sys.stderr)
            return 2
    print(block_tables(a.runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
