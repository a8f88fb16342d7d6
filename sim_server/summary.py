"""The results document (docs/evaluation.md#the-results-document) and its text: summaries of flight records,
per-agent terminal-state fractions with bootstrapped ±2σ (docs/ground_risk.md "What the results report" for
its ground-risk fields), the terminal-state table and the ground-risk rows.

Pure functions of flight records and documents, in the shell so that everything above it shares them: the
sim server's results and summary, the recording's report, the command line and the evaluation
(:mod:`agent_client.evaluation`, which adds its own CSV and Markdown tables).

The unit of resampling is the traffic day when there are several (flights of one day are not
independent: they share the hazard and the wind), the flight otherwise.

Ground risk is reported only where it was modelled (T5, the ``ground_risk`` plugin): elsewhere every P_c
field is ``None`` (null in JSON, a dash in tables), never 0. Where it was modelled, the headline figures are
over the flights that came down (out of energy, loss of control); the P_c of flights that landed is kept
apart, as the P_c *if it had fallen here* (at its last decision step before landing).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sim_server.core.terminal import CODE, REACHED_VERTIPORT, TERMINAL_STATES

SCHEMA = "aamcm.results/1"
FALL_STATES = ("out_of_energy", "loss_of_control")  # terminal states in which the aircraft comes down
FALLS = tuple(CODE[s] for s in FALL_STATES)
DASH = "—"  # what a table shows for a figure that was not modelled


def bootstrap_interval(values: np.ndarray, groups: np.ndarray, n_boot: int = 1000, seed: int = 0) -> dict[str, float]:
    """Mean of 0/1 (or real) ``values`` per flight, ±2 bootstrap standard deviations, resampling ``groups``."""
    values = np.asarray(values, dtype=float)
    if len(values) == 0:
        return {"mean": 0.0, "lo": 0.0, "hi": 0.0}
    mean = float(values.mean())
    uniq, inv = np.unique(groups, return_inverse=True)
    rng = np.random.default_rng(seed)
    if len(uniq) >= 2:
        sums = np.bincount(inv, weights=values, minlength=len(uniq))
        counts = np.bincount(inv, minlength=len(uniq)).astype(float)
        pick = rng.integers(0, len(uniq), size=(n_boot, len(uniq)))
        boots = sums[pick].sum(axis=1) / np.maximum(counts[pick].sum(axis=1), 1.0)
    else:
        pick = rng.integers(0, len(values), size=(n_boot, len(values)))
        boots = values[pick].mean(axis=1)
    sd = float(boots.std(ddof=1)) if n_boot > 1 else 0.0
    hi = min(1.0, mean + 2 * sd) if values.max() <= 1 else mean + 2 * sd
    return {"mean": mean, "lo": max(0.0, mean - 2 * sd), "hi": hi}


def bootstrap_difference(values_a: np.ndarray, groups_a: np.ndarray, values_b: np.ndarray, groups_b: np.ndarray,
                         n_boot: int = 1000, seed: int = 0) -> dict[str, float]:
    """Paired difference of per-flight means, A − B, ±2 bootstrap standard deviations, resampling the groups
    (traffic days) shared by both: each bootstrap draw takes the same days for A and B."""
    va, vb = np.asarray(values_a, dtype=float), np.asarray(values_b, dtype=float)
    ga, gb = np.asarray(groups_a), np.asarray(groups_b)
    if len(va) == 0 or len(vb) == 0:
        return {"mean": 0.0, "lo": 0.0, "hi": 0.0}
    mean = float(va.mean() - vb.mean())
    uniq = np.union1d(np.unique(ga), np.unique(gb))
    ia, ib = np.searchsorted(uniq, ga), np.searchsorted(uniq, gb)
    sa = np.bincount(ia, weights=va, minlength=len(uniq))
    na = np.bincount(ia, minlength=len(uniq)).astype(float)
    sb = np.bincount(ib, weights=vb, minlength=len(uniq))
    nb = np.bincount(ib, minlength=len(uniq)).astype(float)
    if len(uniq) < 2:
        return {"mean": mean, "lo": mean, "hi": mean}
    pick = np.random.default_rng(seed).integers(0, len(uniq), size=(n_boot, len(uniq)))
    boots = sa[pick].sum(1) / np.maximum(na[pick].sum(1), 1.0) - sb[pick].sum(1) / np.maximum(nb[pick].sum(1), 1.0)
    sd = float(boots.std(ddof=1))
    return {"mean": mean, "lo": mean - 2 * sd, "hi": mean + 2 * sd}


COLUMN_KEYS = ("terminal", "day", "p_casualty", "actions", "time_in_flight_s", "reward")


def records_to_columns(records: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Flight records (dicts with ``terminal`` names, ``day`` or ``episode``) -> the columns of
    :func:`summarize_columns` (``terminal`` as indices into TERMINAL_STATES)."""
    return {
        "terminal": np.array([TERMINAL_STATES.index(r["terminal"]) for r in records], dtype=int),
        "day": np.array([r.get("day", r.get("episode", 0)) for r in records], dtype=int),
        "p_casualty": np.array([r["p_casualty"] for r in records], dtype=float),
        "actions": np.array([r["actions"] for r in records], dtype=float),
        "time_in_flight_s": np.array([r["time_in_flight_s"] for r in records], dtype=float),
        "reward": np.array([r["reward"] for r in records], dtype=float),
    }


def ground_risk_figures(term: np.ndarray, days: np.ndarray, pc: np.ndarray, flight_s: np.ndarray,
                        modelled: bool, windows: int | None = None) -> dict[str, Any]:
    """The ground-risk fields of one agent's block: ``p_casualty`` (the headline, over falls), ``falls``
    (how many came down, and their expected casualty events per 3-h window and per flight-hour, in all and
    per fall state) and ``landed`` (the P_c of flights that reached a vertiport, if they had fallen there).
    Every P_c figure is None when ground risk was not ``modelled``. ``windows``: how many windows were flown
    (default: the distinct ``days`` of these flights)."""
    n_windows = windows or (max(1, len(np.unique(days))) if len(days) else 1)
    flight_h = float(flight_s.sum()) / 3600.0

    def figure(value: float) -> float | None:
        return float(value) if modelled else None

    def fall_block(sel: np.ndarray) -> dict[str, Any]:
        n = int(sel.sum())
        total = float(pc[sel].sum())
        return {"count": n, "fraction": float(sel.mean()) if len(sel) else 0.0,
                "p_casualty_mean": figure(pc[sel].mean()) if n else None,
                "p_casualty_max": figure(pc[sel].max()) if n else None,
                "expected_casualty_events_per_window": figure(total / n_windows),
                "expected_casualty_events_per_flight_hour": figure(total / flight_h) if flight_h > 0 else None}

    falls = np.isin(term, FALLS)
    fall = fall_block(falls)
    fall["by_state"] = {name: fall_block(term == CODE[name]) for name in FALL_STATES}
    fall["windows"] = n_windows
    fall["flight_hours"] = flight_h
    landed = np.isin(term, REACHED_VERTIPORT)
    n_landed = int(landed.sum())
    return {
        "p_casualty": {"mean": fall["p_casualty_mean"], "max": fall["p_casualty_max"]},
        "falls": fall,
        "landed": {"count": n_landed,
                   "p_casualty_if_it_had_fallen_here": {
                       "mean": figure(pc[landed].mean()) if n_landed else None,
                       "max": figure(pc[landed].max()) if n_landed else None}},
    }


def ground_risk_modelled(task: str, info: dict[str, Any] | None = None) -> bool:
    """Whether a run of ``task`` modelled ground risk: ``info`` (the document's ``ground_risk`` block, when the
    writer knows it) says so; otherwise the curriculum does (the ``ground_risk`` plugin is on in T5 only)."""
    if info is not None and "modelled" in info:
        return bool(info["modelled"])
    from sim_server.core.tasks import TASKS, task_config

    t = str(task).upper()
    return t in TASKS and "ground_risk" in task_config(t).plugins


def ground_risk_block(task: str, config: dict[str, Any] | None = None,
                      population: dict[str, Any] | None = None) -> dict[str, Any]:
    """The document's ``ground_risk`` block: ``modelled``, and where it was, which population (``population``:
    ``synthetic_nyc``, ``scenario_file``, ``file`` or ``zero``; ``zero_population``; ``description``). ``config``
    is a SimConfig as a dict (the plugins and the raster setting are read from it), ``population`` what
    ``plugins.ground_risk.population_summary`` gave, when known."""
    if config is not None and "plugins" in config:
        modelled = "ground_risk" in config["plugins"]
    else:
        modelled = ground_risk_modelled(task)
    if not modelled:
        return {"modelled": False, "why": f"task {task} has no ground-risk plugin (T5 only): P_c is not computed"}
    block: dict[str, Any] = {"modelled": True}
    if population:
        block.update(population)
    else:
        setting = ((config or {}).get("ground_risk") or {}).get("raster", "auto")
        zero = setting == "zero"
        described = ("ZERO population (asked for explicitly): nobody on the ground, every P_c is 0" if zero
                     else f"ground_risk.raster = {setting}")
        block.update({"population": "zero" if zero else None, "source": setting, "zero_population": zero,
                      "description": described})
    return block


def window_label(doc: dict[str, Any]) -> str:
    """``3-h window``: the episode window of the document (every window is one traffic day's)."""
    window_h = doc.get("window_h") or ((doc.get("config") or {}).get("traffic") or {}).get("window_h") or 3.0
    return f"{float(window_h):g}-h window"


def population_note(doc: dict[str, Any]) -> str | None:
    """One line for tables and logs when ground risk ran with the zero-population raster, else None."""
    gr = doc.get("ground_risk") or {}
    if gr.get("modelled") and gr.get("zero_population"):
        return ("WARNING: ground risk ran with a ZERO-population raster (asked for explicitly): nobody on the "
                "ground, every P_c is 0 by construction")
    return None


def summarize_columns(cols: dict[str, np.ndarray], n_boot: int = 1000, seed: int = 0,
                      modelled: bool = True, windows: int | None = None) -> dict[str, Any]:
    """The results.json block of one agent from per-flight columns (see :data:`COLUMN_KEYS`; ``terminal`` holds
    indices into TERMINAL_STATES, ``day`` the resampling group); ``modelled``: whether ground risk was, else
    every P_c figure is None; ``windows``: how many windows (traffic days) were flown."""
    term = np.asarray(cols["terminal"], dtype=int)
    days = np.asarray(cols["day"])
    out: dict[str, Any] = {"flights": int(len(term)), "terminal": {}}
    for k, name in enumerate(TERMINAL_STATES):
        out["terminal"][name] = bootstrap_interval(term == k, days, n_boot, seed + k)
    out["reached_vertiport"] = bootstrap_interval(np.isin(term, REACHED_VERTIPORT), days, n_boot, seed + 99)
    out.update(ground_risk_figures(term, days, np.asarray(cols["p_casualty"], dtype=float),
                                   np.asarray(cols["time_in_flight_s"], dtype=float), modelled, windows))

    def mean(key: str) -> float:
        a = np.asarray(cols[key], dtype=float)
        return float(a.mean()) if len(a) else 0.0

    out["actions_per_flight"] = mean("actions")
    out["time_in_flight_s"] = mean("time_in_flight_s")
    out["reward_per_flight"] = mean("reward")
    return out


def summarize_agent(records: Sequence[dict[str, Any]], n_boot: int = 1000, seed: int = 0,
                    modelled: bool = True, windows: int | None = None) -> dict[str, Any]:
    """The results.json block of one agent from its flight records (each with ``day`` and ``terminal``)."""
    return summarize_columns(records_to_columns(records), n_boot, seed, modelled, windows)


def results_document(
    per_agent: dict[str, Sequence[dict[str, Any]] | dict[str, np.ndarray]],
    *,
    task: str,
    days: int,
    energy_kwh: tuple[float, float],
    seed: int,
    wall_time_s: float,
    n_boot: int = 1000,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The results.json document. ``per_agent`` values are flight records (dicts) or per-flight columns
    (a dict of arrays, see :func:`summarize_columns`). Ground risk: ``extra["ground_risk"]`` (see
    :func:`ground_risk_block`) when the writer knows it; else it is read from ``extra["config"]`` or, failing
    that, from the task."""
    extra = dict(extra or {})
    gr = extra.pop("ground_risk", None) or ground_risk_block(task, extra.get("config"))
    modelled = ground_risk_modelled(task, gr)
    doc = {
        "schema": SCHEMA,
        "task": task,
        "days": days,
        "energy_kwh": [float(energy_kwh[0]), float(energy_kwh[1])],
        "seed": seed,
        "agents": {a: (summarize_columns(r, n_boot, modelled=modelled, windows=days) if isinstance(r, dict)
                       else summarize_agent(r, n_boot, modelled=modelled, windows=days))
                   for a, r in per_agent.items()},
        "wall_time_s": round(float(wall_time_s), 3),
        "ground_risk": gr,
    }
    doc.update(extra)
    return doc


def fmt(value: float | None, spec: str) -> str:
    """``value`` formatted with ``spec``, or the dash when it is None (not modelled)."""
    return DASH if value is None else format(value, spec)


def terminal_table(doc: dict[str, Any]) -> str:
    """A Markdown table: one row per terminal state (and reached), one column per agent, mean [lo, hi] %."""
    agents = list(doc["agents"])
    head = "| terminal state | " + " | ".join(agents) + " |"
    lines = [head, "|---|" + "---|" * len(agents)]

    def cell(iv: dict[str, float]) -> str:
        return f"{100 * iv['mean']:.1f} % [{100 * iv['lo']:.1f}, {100 * iv['hi']:.1f}]"

    for name in TERMINAL_STATES:
        lines.append(f"| {name} | " + " | ".join(cell(doc["agents"][a]["terminal"][name]) for a in agents) + " |")
    lines.append("| **reached a vertiport** | " + " | ".join(cell(doc["agents"][a]["reached_vertiport"])
                                                           for a in agents) + " |")
    lines.append("| flights | " + " | ".join(str(doc["agents"][a]["flights"]) for a in agents) + " |")
    lines.append("| actions / flight | " + " | ".join(f"{doc['agents'][a]['actions_per_flight']:.2f}"
                                                      for a in agents) + " |")
    lines.append("| P_c per fall, mean | " + " | ".join(fmt(doc["agents"][a]["p_casualty"]["mean"], ".4f")
                                                       for a in agents) + " |")
    lines.append(f"| expected casualty events / {window_label(doc)} (falls) | " + " | ".join(
        fmt((doc["agents"][a].get("falls") or {}).get("expected_casualty_events_per_window"), ".2f")
        for a in agents) + " |")
    note = population_note(doc)
    if note:
        lines.append(note)
    return "\n".join(lines)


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
