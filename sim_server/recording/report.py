"""``aamcm report``: the metrics and figures (docs/recording.md#reports) of a recording, from the recording alone.

Writes under the output folder:

- ``results.json`` — the results document (``aamcm.results/1``, docs/evaluation.md#the-results-document): per agent
  (kind, or host with ``by="host"``) the fraction of flights in each terminal state (mean and ±2σ, bootstrapped over
  episodes when there are several, over flights otherwise), reached-a-vertiport, the ground-risk
  figures where ground risk was modelled (P_c per fall, expected casualty events per window and per
  flight-hour; null where it was not: docs/ground_risk.md), contingency actions and time in flight per
  flight, reward per flight; plus the recording's episodes,
  hosts, agent switches, fallbacks and event counts;
- ``results.md`` — the same as Markdown tables;
- ``track_map.png`` — every recorded track coloured by its terminal state, the vertiports and the
  hazard centres (loss-of-control fields, no-fly zones) of the run;
- ``terminal_states.png`` — the paper's stacked bar of terminal-state fractions per agent.

Only flights that ended while recording count in the fractions; flights still airborne when the
recording stops are reported apart (``airborne_at_end``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from sim_server.core.terminal import TERMINAL_COLOURS, TERMINAL_STATES
from sim_server.summary import (
    ground_risk_block,
    ground_risk_rows,
    ground_risk_sentence,
    results_document,
    terminal_table,
)

from .flights import Episode, episodes, hazards_of, scenario_of
from .reader import Recording

STATE_COLOURS = {**TERMINAL_COLOURS, "airborne": "#1f77b4"}


def flight_groups(eps: list[Episode], by: str = "kind") -> tuple[dict[str, list[dict]], int]:
    """Flight records per agent label, and the number of flights still airborne at the end."""
    groups: dict[str, list[dict]] = {}
    airborne = 0
    for ep in eps:
        for f in ep.flights.values():
            if f.terminal not in TERMINAL_STATES:
                airborne += 1
                continue
            label = f.agent if by == "kind" else (f.host or "unclaimed")
            groups.setdefault(label, []).append(f.record())
    return groups, airborne


def build_report(rec: Recording, out: str | Path, *, by: str = "kind", n_boot: int = 1000,
                 figures: bool = True) -> dict[str, Any]:
    """Write results.json, results.md and the figures of ``rec`` under ``out``; return the document."""
    if by not in ("kind", "host"):
        raise ValueError(f"--by must be kind or host, not {by!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    eps = episodes(rec)
    groups, airborne = flight_groups(eps, by)
    first = next((e for e in eps if e.reset), eps[0] if eps else None)
    reset = first.reset if first else {}
    energy = reset.get("energy") or (reset.get("config") or {}).get("energy", {}).get("initial_kwh") or [0, 0]
    walls = [m.publish_time_ns for m in rec.messages]
    wall = (max(walls) - min(walls)) / 1e9 if walls else 0.0
    n_eps = sum(1 for e in eps if e.index >= 0) or len(eps)
    task = str(reset.get("task", "?"))
    extra = _extra(rec, eps, groups, airborne, by)
    extra["ground_risk"] = ground_risk_block(task, reset.get("config"))  # P_c only where it was modelled
    doc = results_document(
        groups, task=task, days=n_eps, energy_kwh=(float(energy[0]), float(energy[1])),
        seed=int(reset.get("seed", 0) or 0), wall_time_s=wall, n_boot=n_boot, extra=extra)
    for a, recs in groups.items():  # reward: NaN where a terminal event carried none
        vals = [r["reward"] for r in recs if not math.isnan(r["reward"])]
        doc["agents"][a]["reward_per_flight"] = (sum(vals) / len(vals)) if vals else None
    doc = _finite(doc)
    (out / "results.json").write_text(json.dumps(doc, indent=1, allow_nan=False))
    figs: list[str] = []
    if figures:
        figs = _figures(eps, doc, out)
    (out / "results.md").write_text(markdown(doc, figs))
    return doc


def _finite(o: Any) -> Any:
    """``o`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def _extra(rec: Recording, eps: list[Episode], groups: dict, airborne: int, by: str) -> dict[str, Any]:
    sims = sorted({m.key.split("/")[1] for m in rec.messages if m.key.count("/") >= 2})
    hosts: dict[str, dict[str, Any]] = {}
    events: dict[str, int] = {}
    fallbacks: dict[str, int] = {}
    switches = []
    for ep in eps:
        for f in ep.flights.values():
            if f.host:
                h = hosts.setdefault(f.host, {"agents": [], "flights": 0})
                h["flights"] += 1
                if f.agent not in h["agents"]:
                    h["agents"].append(f.agent)
        for k, n in ep.events.items():
            events[k] = events.get(k, 0) + n
        for fb in ep.fallbacks:
            r = str(fb.get("reason", "?"))
            fallbacks[r] = fallbacks.get(r, 0) + max(1, len(fb.get("aircraft") or []))
        switches += [{"episode": ep.index, "step": s["step"], "t": s["t"], "host": s.get("host"),
                      "from": s.get("from"), "to": s.get("to")} for s in ep.switches]
    return {
        "source": str(rec.path),
        "sim": sims[0] if len(sims) == 1 else sims,
        "grouped_by": by,
        "recording": {"complete": rec.complete, "stop_reason": rec.stop_reason, "messages": len(rec.messages)},
        "episodes": [{"index": e.index, "seed": e.reset.get("seed"), "day": e.reset.get("day"),
                      "task": e.reset.get("task"), "scenario": e.reset.get("scenario"),
                      "version": e.reset.get("version"), "frames": e.frames, "last_step": e.last_step,
                      "window_end": e.ended, "flights": len(e.flights)} for e in eps],
        "airborne_at_end": airborne,
        "hosts": hosts,
        "agent_switches": switches,
        "fallbacks": fallbacks,
        "events": events,
    }


def markdown(doc: dict[str, Any], figures: list[str]) -> str:
    ex = doc
    lines = [f"# aamcm report: {Path(str(ex.get('source', ''))).name}", ""]
    recinfo = ex.get("recording", {})
    state = "complete" if recinfo.get("complete") else f"truncated ({recinfo.get('stop_reason')})"
    lines += [f"- source: `{ex.get('source')}` ({recinfo.get('messages')} messages, {state})",
              f"- sim: `{ex.get('sim')}`, task {doc['task']}, seed {doc['seed']}, energy "
              f"{doc['energy_kwh'][0]:g}–{doc['energy_kwh'][1]:g} kWh, {doc['days']} episode(s)",
              f"- flights still airborne when the recording ends (not counted): {ex.get('airborne_at_end', 0)}",
              f"- agents grouped by {ex.get('grouped_by')}", ""]
    if doc["agents"]:
        lines += ["## Terminal states (fraction of flights, mean [−2σ, +2σ])", "", terminal_table(doc), ""]
        agents = list(doc["agents"])
        lines += ["## Per-flight metrics", "", "| metric | " + " | ".join(agents) + " |",
                  "|---|" + "---|" * len(agents)]

        def row(name: str, fn) -> str:
            return f"| {name} | " + " | ".join(fn(doc["agents"][a]) for a in agents) + " |"

        lines.append(row("reward / flight", lambda d: "n/a" if d.get("reward_per_flight") is None
                         else f"{d['reward_per_flight']:.4f}"))
        lines.append(row("time in flight / flight [s]", lambda d: f"{d['time_in_flight_s']:.0f}"))
        lines.append(row("contingency actions / flight", lambda d: f"{d['actions_per_flight']:.2f}"))
        lines += ground_risk_rows(doc)
        lines += ["", ground_risk_sentence(doc), ""]
    else:
        lines += ["No flight ended while recording.", ""]
    eps = ex.get("episodes", [])
    if eps:
        lines += ["## Episodes", "", "| episode | seed | day | task | scenario | software | frames | last step | "
                  "window end | flights |", "|---|---|---|---|---|---|---|---|---|---|"]
        for e in eps:
            lines.append(f"| {e['index']} | {e['seed']} | {e['day']} | {e['task']} | {e['scenario']} | "
                         f"{e.get('version')} | {e['frames']} | {e['last_step']} | "
                         f"{'yes' if e['window_end'] else 'no'} | {e['flights']} |")
        lines.append("")
    if ex.get("hosts"):
        lines += ["## Agent hosts", "", "| host | agent kinds | flights |", "|---|---|---|"]
        for h, d in ex["hosts"].items():
            lines.append(f"| {h} | {', '.join(d['agents'])} | {d['flights']} |")
        lines.append("")
    sw = ex.get("agent_switches") or []
    fb = ex.get("fallbacks") or {}
    lines += ["## Live swaps and fallbacks", ""]
    if sw:
        lines += [f"- t = {s['t']:.0f} s (step {s['step']}): host `{s['host']}` switched {s['from']} → {s['to']}"
                  for s in sw]
    else:
        lines.append("- no agent switch recorded")
    lines.append("- fallbacks: " + (", ".join(f"{k} {v}" for k, v in sorted(fb.items())) or "none"))
    lines.append("")
    if figures:
        lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures] + [""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- figures


def _figures(eps: list[Episode], doc: dict[str, Any], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    if _track_map(eps, out / "track_map.png", plt):
        written.append("track_map.png")
    if doc["agents"]:
        _terminal_bars(doc, out / "terminal_states.png", plt)
        written.append("terminal_states.png")
    return written


def _track_map(eps: list[Episode], path: Path, plt) -> bool:
    import numpy as np

    if not any(f.track.lat for e in eps for f in e.flights.values()):
        return False
    scenarios: dict = {}
    fig, ax = plt.subplots(figsize=(9, 9))
    lats: list[float] = []
    used: set[str] = set()
    for ep in eps:
        for f in ep.flights.values():
            tr = f.track
            if not tr.lat:
                continue
            lat, lon = list(tr.lat), list(tr.lon)
            if f.end_lat is not None and f.end_lon is not None:
                lat.append(f.end_lat)
                lon.append(f.end_lon)
            state = f.terminal or "airborne"
            used.add(state)
            ax.plot(lon, lat, color=STATE_COLOURS.get(state, "k"), lw=0.6, alpha=0.7)
            if f.terminal in ("loss_of_control", "no_fly", "out_of_energy"):
                ax.plot(lon[-1], lat[-1], "x", color=STATE_COLOURS[state], ms=5)
            lats += lat
    lat0 = float(np.mean(lats))
    first = next((e for e in eps if e.reset), None)
    sc = scenario_of(first, scenarios) if first else None
    if sc is not None:
        vl = sc.vertiport_latlon
        ax.plot(vl[:, 1], vl[:, 0], "^", color="k", ms=5, label="vertiport")
        for vid, (la, lo) in zip(sc.vertiport_ids, vl.tolist(), strict=True):
            ax.annotate(vid, (lo, la), fontsize=6, xytext=(2, 2), textcoords="offset points")
    m_per_deg = 111_320.0
    drawn = set()
    for ep in eps:
        hz, polys = hazards_of(ep, scenarios)
        for h in hz:
            colour = "#d62728" if h["kind"] == "loss_of_control" else "#9467bd"
            key = (h["kind"], round(h["lat"], 5), round(h["lon"], 5))
            if key in drawn:
                continue
            drawn.add(key)
            for r_m, alpha, fill in ((float(h.get("sigma_m", 269.0)), 0.35, True), (1000.0, 0.9, False)):
                dlat = r_m / m_per_deg
                ell = matplotlib_ellipse(h["lon"], h["lat"], 2 * dlat / math.cos(math.radians(lat0)), 2 * dlat,
                                         colour, alpha, fill)
                ax.add_patch(ell)
            ax.plot(h["lon"], h["lat"], "+", color=colour, ms=9)
        for p in polys:
            ax.fill(p[:, 1], p[:, 0], color="#9467bd", alpha=0.3)
    for state in [s for s in (*TERMINAL_STATES, "airborne") if s in used]:
        ax.plot([], [], color=STATE_COLOURS[state], label=state)
    ax.plot([], [], "o", mfc="none", color="#d62728", label="loss-of-control field (σ, 1 km)")
    ax.plot([], [], "o", mfc="none", color="#9467bd", label="no-fly zone (σ, 1 km)")
    ax.set_aspect(1.0 / math.cos(math.radians(lat0)))
    ax.set_xlabel("longitude [deg]")
    ax.set_ylabel("latitude [deg]")
    ax.set_title("Recorded tracks by terminal state, with the hazard centres")
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def matplotlib_ellipse(x: float, y: float, w: float, h: float, colour: str, alpha: float, fill: bool):
    from matplotlib.patches import Ellipse

    if fill:
        return Ellipse((x, y), w, h, facecolor=colour, edgecolor="none", alpha=alpha)
    return Ellipse((x, y), w, h, facecolor="none", edgecolor=colour, ls="--", lw=1.0, alpha=alpha)


def _terminal_bars(doc: dict[str, Any], path: Path, plt) -> None:
    agents = list(doc["agents"])
    fig, ax = plt.subplots(figsize=(8, 1.2 + 0.6 * len(agents)))
    left = [0.0] * len(agents)
    for state in TERMINAL_STATES:
        vals = [100 * doc["agents"][a]["terminal"][state]["mean"] for a in agents]
        ax.barh(agents, vals, left=left, color=STATE_COLOURS[state], label=state)
        for i, v in enumerate(vals):
            if v >= 6:
                ax.text(left[i] + v / 2, i, f"{v:.0f}", ha="center", va="center", fontsize=7)
        left = [a + b for a, b in zip(left, vals, strict=True)]
    for i, a in enumerate(agents):
        r = doc["agents"][a]["reached_vertiport"]
        ax.text(101, i, f"reached {100 * r['mean']:.1f} % [{100 * r['lo']:.1f}, {100 * r['hi']:.1f}]"
                f" (n={doc['agents'][a]['flights']})", va="center", fontsize=7)
    ax.set_xlim(0, 100)
    ax.set_xlabel("flights [%]")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.02), ncol=4, fontsize=7, frameon=False,
              title="Terminal states per agent", title_fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
