"""Evaluation figures (matplotlib, Agg backend): the paper's stacked terminal-state bars and track maps.

- :func:`terminal_states_figure`: one bar per agent, the terminal-state fractions stacked, with the
  bootstrapped ±2σ interval of "reached a vertiport" as an error bar on top of the reached segments.
- :func:`track_map`: per agent, one traffic day's tracks coloured by terminal state over the corridor
  network, the vertiports and the hazard field P_H drawn as a colour map; a second row zooms on the
  loss-of-control field.
- :func:`ground_risk_figure`: only where ground risk was modelled (T5): per agent, the expected casualty
  events per 3-h window of the falls (by fall state) and the mean P_c per fall, beside the P_c landed flights
  would have had if they had fallen where they landed. Nothing is drawn (no file) where it was not.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim_server.core.terminal import REACHED_VERTIPORT, TERMINAL_STATES

COLOURS = {
    "destination": "#2ca02c",
    "alternate_vertiport": "#1f77b4",
    "departure_vertiport": "#17becf",
    "loss_of_control": "#d62728",
    "no_fly": "#ff7f0e",
    "out_of_energy": "#2b2b2b",
    "window_end": "#b0b0b0",
}
LABELS = {
    "destination": "destination",
    "alternate_vertiport": "alternate vertiport",
    "departure_vertiport": "departure vertiport",
    "loss_of_control": "loss of control",
    "no_fly": "no-fly violation",
    "out_of_energy": "out of energy",
    "window_end": "airborne at window end",
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def terminal_states_figure(doc: dict[str, Any], path: str | Path) -> Path:
    """The stacked-bar comparison of ``doc`` (a results.json document) written to ``path`` (PNG)."""
    plt = _plt()
    agents = list(doc["agents"])
    order = [TERMINAL_STATES[i] for i in REACHED_VERTIPORT] + [s for i, s in enumerate(TERMINAL_STATES)
                                                               if i not in REACHED_VERTIPORT]
    fig, ax = plt.subplots(figsize=(2.0 + 1.6 * len(agents), 5.0))
    x = np.arange(len(agents))
    bottom = np.zeros(len(agents))
    for name in order:
        vals = np.array([100 * doc["agents"][a]["terminal"][name]["mean"] for a in agents])
        ax.bar(x, vals, 0.6, bottom=bottom, color=COLOURS[name], label=LABELS[name], edgecolor="white", lw=0.5)
        for xi, b, val in zip(x, bottom, vals, strict=True):
            if val >= 4:
                ax.text(xi, b + val / 2, f"{val:.1f}", ha="center", va="center", fontsize=8,
                        color="white" if name not in ("window_end",) else "black")
        bottom += vals
    reached = [doc["agents"][a]["reached_vertiport"] for a in agents]
    m = np.array([100 * r["mean"] for r in reached])
    err = np.array([[100 * (r["mean"] - r["lo"]) for r in reached], [100 * (r["hi"] - r["mean"]) for r in reached]])
    ax.errorbar(x, m, yerr=err, fmt="none", ecolor="black", capsize=6, lw=1.5, label="reached a vertiport ±2σ")
    for xi, mi in zip(x, m, strict=True):
        ax.text(xi + 0.33, mi, f"{mi:.1f} %", va="center", fontsize=8)
    ax.set_xticks(x)
    ax.set_xticklabels(agents)
    ax.set_ylim(0, 100)
    ax.set_ylabel("flights [%]")
    lo, hi = doc.get("energy_kwh", ["?", "?"])
    ax.set_title(f"{doc.get('task', '')}: terminal states, {doc.get('days', '?')} days, "
                 f"{lo:g}–{hi:g} kWh", fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.1, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def hazard_grid(hazards: Sequence[dict[str, Any]], extent: tuple[float, float, float, float], cell_m: float
                ) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """P_H = max over ``hazards`` ({x, y, sigma}) on a grid of ``cell_m`` over ``extent`` (x0, x1, y0, y1)."""
    x0, x1, y0, y1 = extent
    xs = np.arange(x0, x1, cell_m) + cell_m / 2
    ys = np.arange(y0, y1, cell_m) + cell_m / 2
    grid = np.zeros((len(ys), len(xs)))
    for h in hazards:
        gx = np.exp(-((xs - h["x"]) ** 2) / (2 * h["sigma"] ** 2))
        gy = np.exp(-((ys - h["y"]) ** 2) / (2 * h["sigma"] ** 2))
        np.maximum(grid, np.outer(gy, gx), out=grid)
    return grid, (xs[0] - cell_m / 2, xs[-1] + cell_m / 2, ys[0] - cell_m / 2, ys[-1] + cell_m / 2)


def track_map(scenario, hazards: Sequence[dict[str, Any]], tracks: dict[str, list[tuple[np.ndarray, int]]],
              path: str | Path, title: str = "", zoom_m: float = 9000.0) -> Path:
    """Tracks of one day per agent (``tracks[agent]`` = [(xy (K, 2) [m], terminal code)]), side by side,
    over the network and the hazard field; the second row zooms on the first loss-of-control field."""
    plt = _plt()
    from matplotlib.collections import LineCollection
    from matplotlib.colors import LinearSegmentedColormap
    from matplotlib.lines import Line2D

    agents = list(tracks)
    n = max(1, len(agents))
    fig, axes = plt.subplots(2, n, figsize=(6.2 * n, 10.5), squeeze=False,
                             gridspec_kw={"height_ratios": [1.0, 1.0]})
    g = scenario.graph
    seg = np.array([[[g.nodes[a]["x"], g.nodes[a]["y"]], [g.nodes[b]["x"], g.nodes[b]["y"]]] for a, b in g.edges])
    net_xy = np.asarray(scenario.node_xy)[np.asarray(scenario.network_node_indices)]
    vp = np.asarray(scenario.vertiport_xy)
    pad = 3000.0
    full = (float(min(net_xy[:, 0].min(), vp[:, 0].min()) - pad), float(max(net_xy[:, 0].max(), vp[:, 0].max()) + pad),
            float(min(net_xy[:, 1].min(), vp[:, 1].min()) - pad), float(max(net_xy[:, 1].max(), vp[:, 1].max()) + pad))
    loc = [h for h in hazards if h.get("kind") == "loss_of_control"] or list(hazards)
    cx, cy = (loc[0]["x"], loc[0]["y"]) if loc else ((full[0] + full[1]) / 2, (full[2] + full[3]) / 2)
    zoom = (cx - zoom_m, cx + zoom_m, cy - zoom_m, cy + zoom_m)
    cmap = LinearSegmentedColormap.from_list("hazard", ["#2040ff", "#20c0ff", "#ffff40", "#ff8000", "#ff0000"])
    for row, ext, cell in ((0, full, 150.0), (1, zoom, 30.0)):
        grid, gext = hazard_grid(hazards, ext, cell)
        masked = np.ma.masked_less(grid, 1e-3)
        for col, agent in enumerate(agents):
            ax = axes[row][col]
            ax.add_collection(LineCollection(seg, colors="#9a9a9a", linewidths=0.6, zorder=1))
            im = ax.imshow(masked, extent=gext, origin="lower", cmap=cmap, vmin=0.0, vmax=1.0, alpha=0.75, zorder=2)
            lines, colours = [], []
            for xy, code in tracks[agent]:
                if len(xy) >= 2:
                    lines.append(np.asarray(xy))
                    colours.append(COLOURS[TERMINAL_STATES[code]])
            ax.add_collection(LineCollection(lines, colors=colours, linewidths=0.5 if row == 0 else 0.8,
                                             alpha=0.35 if row == 0 else 0.5, zorder=3))
            ax.scatter(net_xy[:, 0], net_xy[:, 1], s=5 if row == 0 else 14, c="#2ca02c", zorder=4, lw=0)
            ax.scatter(vp[:, 0], vp[:, 1], s=16 if row == 0 else 40, c="#d62728", zorder=5, edgecolors="white",
                       lw=0.5)
            if row == 1:
                for k, vid in enumerate(scenario.vertiport_ids):
                    if zoom[0] < vp[k, 0] < zoom[1] and zoom[2] < vp[k, 1] < zoom[3]:
                        ax.annotate(vid, vp[k], xytext=(4, 4), textcoords="offset points", fontsize=7, zorder=6)
            ax.set_xlim(ext[0], ext[1])
            ax.set_ylim(ext[2], ext[3])
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            ax.set_xlabel("east [m]", fontsize=8)
            ax.set_ylabel("north [m]", fontsize=8)
            counts = np.bincount([c for _, c in tracks[agent]], minlength=len(TERMINAL_STATES))
            tot = max(1, int(counts.sum()))
            reached = 100.0 * counts[list(REACHED_VERTIPORT)].sum() / tot
            ax.set_title(f"{agent}: {tot} flights, reached {reached:.1f} %, LOC "
                         f"{100.0 * counts[TERMINAL_STATES.index('loss_of_control')] / tot:.1f} %"
                         if row == 0 else f"{agent}: zoom on the loss-of-control field", fontsize=9)
            if col == n - 1:
                fig.colorbar(im, ax=ax, fraction=0.035, pad=0.02).set_label("P_H", fontsize=8)
    handles = [Line2D([0], [0], color=COLOURS[s], lw=2, label=LABELS[s]) for s in TERMINAL_STATES]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.03, 1, 0.97))
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def ground_risk_figure(doc: dict[str, Any], path: str | Path) -> Path | None:
    """The ground-risk figure of ``doc`` written to ``path`` (PNG), or None (nothing written) when the document
    did not model ground risk. A figure that is None for an agent is drawn as a dash, never as 0."""
    from sim_server.summary import DASH, population_note, window_label

    gr = doc.get("ground_risk") or {}
    if not gr.get("modelled"):
        return None
    plt = _plt()
    agents = list(doc["agents"])
    x = np.arange(len(agents))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(4.0 + 2.4 * len(agents), 4.6))

    def value(v: float | None) -> float:
        return float("nan") if v is None else float(v)

    def dash(ax, xi: float, v: float | None) -> None:
        if v is None:
            ax.text(xi, 0.0, DASH, ha="center", va="bottom", fontsize=12)

    bottom = np.zeros(len(agents))
    for name in ("loss_of_control", "out_of_energy"):
        vals = [doc["agents"][a]["falls"]["by_state"][name]["expected_casualty_events_per_window"] for a in agents]
        v = np.array([value(t) for t in vals])
        ax1.bar(x, np.nan_to_num(v), 0.6, bottom=bottom, color=COLOURS[name], label=LABELS[name])
        bottom += np.nan_to_num(v)
    for xi, a in zip(x, agents, strict=True):
        total = doc["agents"][a]["falls"]["expected_casualty_events_per_window"]
        dash(ax1, xi, total)
        if total is not None:
            ax1.text(xi, total, f"{total:.1f}", ha="center", va="bottom", fontsize=8)
    ax1.set_ylabel(f"expected casualty events per {window_label(doc)}")
    ax1.set_title("Falls: Σ P_c per window", fontsize=9)
    ax1.legend(fontsize=7, frameon=False)
    w = 0.27
    series = (("loss of control: per fall", COLOURS["loss_of_control"], "",
               lambda a: doc["agents"][a]["falls"]["by_state"]["loss_of_control"]["p_casualty_mean"]),
              ("out of energy: per fall", COLOURS["out_of_energy"], "",
               lambda a: doc["agents"][a]["falls"]["by_state"]["out_of_energy"]["p_casualty_mean"]),
              ("landed: if it had fallen there", "#ffffff", "//",
               lambda a: doc["agents"][a]["landed"]["p_casualty_if_it_had_fallen_here"]["mean"]))
    for k, (label, colour, hatch, get) in enumerate(series):
        vals = [get(a) for a in agents]
        xs = x + (k - 1) * w
        ax2.bar(xs, [0.0 if t is None else t for t in vals], w, color=colour, hatch=hatch, edgecolor="#444444",
                lw=0.5, label=label)
        for xi, t in zip(xs, vals, strict=True):
            dash(ax2, xi, t)
    ax2.set_ylim(0, 1)
    ax2.set_ylabel("mean P_c")
    ax2.set_title("P_c (probability of ≥1 casualty)", fontsize=9)
    ax2.legend(fontsize=7, frameon=False, loc="upper left")
    for ax in (ax1, ax2):
        ax.set_xticks(x)
        ax.set_xticklabels(agents, fontsize=8)
    title = f"{doc.get('task', '')}: ground risk, {doc.get('days', '?')} windows; {gr.get('description', '')}"
    note = population_note(doc)
    fig.suptitle(note if note else title, fontsize=9, color="#b00000" if note else "black")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
