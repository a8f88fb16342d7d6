"""Tables of an evaluation: results.csv (one row per agent × terminal state) and results.md."""

from __future__ import annotations

import csv
import io
from typing import Any

from sim_server.core.terminal import TERMINAL_STATES
from sim_server.summary import ground_risk_rows, ground_risk_sentence, terminal_table


def results_csv(doc: dict[str, Any]) -> str:
    """``agent,state,mean,lo,hi`` rows: every terminal state, then ``reached_vertiport``; fractions of flights."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["agent", "state", "mean", "lo", "hi", "flights"])
    for agent, a in doc["agents"].items():
        for name in TERMINAL_STATES:
            iv = a["terminal"][name]
            w.writerow([agent, name, f"{iv['mean']:.6f}", f"{iv['lo']:.6f}", f"{iv['hi']:.6f}", a["flights"]])
        iv = a["reached_vertiport"]
        w.writerow([agent, "reached_vertiport", f"{iv['mean']:.6f}", f"{iv['lo']:.6f}", f"{iv['hi']:.6f}",
                    a["flights"]])
    return buf.getvalue()


def _pm(iv: dict[str, float]) -> str:
    half = 100 * (iv["hi"] - iv["lo"]) / 2
    return f"{100 * iv['mean']:.1f} % ± {half:.1f}"


def results_markdown(doc: dict[str, Any]) -> str:
    """A Markdown report: protocol, one column per agent (mean ± 2σ bootstrapped over days), extras."""
    agents = list(doc["agents"])
    lo, hi = doc["energy_kwh"]
    lines = [
        f"# Evaluation: {doc['task']}, {doc['days']} traffic days, initial energy {lo:g}–{hi:g} kWh",
        "",
        f"Scenario `{doc.get('scenario', 'nyc')}`, seed {doc['seed']}: day *i* is the same traffic day "
        "(`EpisodeSpec(seed, i)`: flights, energies, batteries, wind, no-fly zone) for every agent; the "
        "loss-of-control field is static at the network node the most nominal traffic crosses "
        "(`hazards.placement = busiest`); fleet of "
        f"{doc.get('fleet', 100)} aircraft (≤{doc.get('fleet', 100)} airborne), window "
        f"{doc.get('window_h', 3.0):g} h. Fractions are per flight; ± is 2σ of a bootstrap over the days "
        f"({doc.get('n_boot', 1000)} resamples). Wall time {doc['wall_time_s']:.1f} s with "
        f"{doc.get('workers', '?')} worker(s).",
        "",
        ground_risk_sentence(doc),
        "",
        "| | " + " | ".join(agents) + " |",
        "|---|" + "---|" * len(agents),
    ]
    for name in TERMINAL_STATES:
        lines.append(f"| {name} | " + " | ".join(_pm(doc["agents"][a]["terminal"][name]) for a in agents) + " |")
    lines.append("| **reached a vertiport** | " + " | ".join(f"**{_pm(doc['agents'][a]['reached_vertiport'])}**"
                                                          for a in agents) + " |")
    lines.append("| flights | " + " | ".join(str(doc["agents"][a]["flights"]) for a in agents) + " |")
    lines += ground_risk_rows(doc)
    lines.append("| contingency actions / flight | " + " | ".join(
        f"{doc['agents'][a]['actions_per_flight']:.2f}" for a in agents) + " |")
    lines.append("| time in flight, mean [min] | " + " | ".join(
        f"{doc['agents'][a]['time_in_flight_s'] / 60:.1f}" for a in agents) + " |")
    lines.append("| reward / flight | " + " | ".join(
        f"{doc['agents'][a].get('reward_per_flight', 0.0):.3f}" for a in agents) + " |")
    for field, what in (("comparisons", "reached a vertiport"), ("comparisons_loss_of_control", "loss of control")):
        comps = doc.get(field, {})
        if comps:
            lines += ["", f"Paired differences in *{what}* (same days resampled for both agents, ±2σ):", ""]
            for key, iv in comps.items():
                lines.append(f"- {key}: {100 * iv['mean']:+.1f} points [{100 * iv['lo']:+.1f}, "
                             f"{100 * iv['hi']:+.1f}]")
    lines += ["", "Interval form (mean [lo, hi]):", "", terminal_table(doc), ""]
    return "\n".join(lines)
