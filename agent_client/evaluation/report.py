"""Tables of an evaluation: results.csv (one row per agent × terminal state) and results.md."""

from __future__ import annotations

import csv
import io
from typing import Any

from sim_server.core.terminal import TERMINAL_STATES

from .summary import DASH, fmt, population_note, terminal_table, window_label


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


def ground_risk_sentence(doc: dict[str, Any]) -> str:
    """What the P_c rows mean in this document: not modelled, or over which population."""
    gr = doc.get("ground_risk") or {}
    if not gr.get("modelled", True):
        return (f"Ground risk is not modelled in {doc['task']} (no ground-risk plugin): every P_c figure is "
                f"shown as {DASH}, not 0.")
    where = gr.get("description") or "the configured population"
    text = (f"Ground risk over {where}. P_c figures are over the flights that came down (out of energy, loss "
            "of control); an expected casualty event is Σ P_c of those falls (P_c: probability of at least one "
            f"casualty on the ground), per {window_label(doc)} and per flight-hour of all flights. Landed flights' "
            "P_c is "
            "what it would have been if they had fallen there.")
    note = population_note(doc)
    return f"**{note}**\n\n{text}" if note else text


def ground_risk_rows(doc: dict[str, Any]) -> list[str]:
    """The ground-risk rows of the results table (a dash where not modelled)."""
    agents = list(doc["agents"])

    def row(name: str, get) -> str:
        return f"| {name} | " + " | ".join(get(doc["agents"][a]) for a in agents) + " |"

    def falls(a: dict[str, Any]) -> dict[str, Any]:
        return a.get("falls") or {}

    def state(a: dict[str, Any], name: str) -> dict[str, Any]:
        return (falls(a).get("by_state") or {}).get(name) or {}

    landed = "p_casualty_if_it_had_fallen_here"
    return [
        row("falls (out of energy + loss of control)", lambda a: f"{100 * falls(a).get('fraction', 0.0):.1f} % "
            f"({falls(a).get('count', 0)})"),
        row("P_c per fall, mean / max", lambda a: f"{fmt(a['p_casualty']['mean'], '.3f')} / "
            f"{fmt(a['p_casualty']['max'], '.3f')}"),
        row(f"expected casualty events / {window_label(doc)} (Σ P_c of falls)",
            lambda a: fmt(falls(a).get("expected_casualty_events_per_window"), ".2f")),
        row("… of which loss of control / out of energy", lambda a: (
            f"{fmt(state(a, 'loss_of_control').get('expected_casualty_events_per_window'), '.2f')} / "
            f"{fmt(state(a, 'out_of_energy').get('expected_casualty_events_per_window'), '.2f')}")),
        row("expected casualty events / flight-hour", lambda a: fmt(
            falls(a).get("expected_casualty_events_per_flight_hour"), ".4f")),
        row("landed flights: P_c if it had fallen there, mean", lambda a: fmt(
            (a.get("landed") or {}).get(landed, {}).get("mean"), ".3f")),
    ]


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
