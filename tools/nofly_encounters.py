"""Why flights end in a no-fly zone: what each agent saw of the zone, when, and what it did about it.

Flies each agent in-process over the first ``--days`` evaluation days (``sim_server.core.days.evaluation_days``)
with the configuration ``aamcm eval`` builds (``sim_server.episode.build_config`` with the evaluation's static
``busiest`` hazard placement and the ``--energy`` range; the daily no-fly zone sits on a random node), through
``agent_client.local.run_local``. A thin wrapper around the agent records, at every decision step and for every
flying aircraft, what the observation the agent acted on showed of the no-fly zone and which action it took.

**Sight.** A flight *sees* the zone at a decision step when the observation it acts on has a P_H probe that
reads the no-fly zone above the violation threshold β_no-fly (``hazards.nofly_beta`` = 0.2, about 483 m from the
centre): one of the ``wpt{j}_p_hazard`` features (P_H at the next N_WPT = 2 route waypoints), or one of the
``ring{jj}_p_hazard`` features (N_THETA = 20 probes at ``r_field_m`` = 500 m around ownship) or
``own_p_hazard``. The observation's P_H is the maximum over *all* hazards, and T3-T5 also have a
loss-of-control field, so the zone's own share is recomputed from the simulation's hazard arrays at exactly the
probe points of the observation (ownship + waypoint offsets, ownship + ring offsets) with
``HazardSet.field(kind=NOFLY)``; the script checks that the observation's feature is never below it. A probe
that reads 0.2 lies within 483 m of the centre, so a ring probe first sees the zone with ownship ≤ 983 m from
the centre, while a waypoint can show it from as far as the waypoint is. *First sight* is the first decision
step of the flight with sight; its channel is ``waypoint`` if a waypoint feature saw it then (possibly with a
ring probe too), else ``ring`` (ring or ownship probe only). ``dest_p_hazard`` and the vertiport block are not
counted (zones never sit on vertiports).

**Per flight that saw the zone** (from first sight to the flight's end): the terminal state; the decision steps
from first sight to the end (``k_end - k_first``: the number of decisions taken with the zone known, the first
one included; seconds = steps × ``decision_dt_s``); whether any *heading change* was issued, i.e. a turning
action 0, 1, 3 or 4 (±5°, ±1°; those whose ``SimConfig.turn_deg`` ≠ 0; ``hold_heading``, ``no_action`` and
``use_route`` are not counted), how many decision steps after first sight the first one came, the share of the
decision steps from first sight on spent at the fastest turn (±5° per step, 1°/s), and whether any reroute
was issued (the heuristic's way of turning); the
distance from ownship to the zone centre at first sight; and the heading change actually flown between the
observation at first sight and the last one (|Δψ|, route-following turns included).

**Could it get out?** At first sight each flight is also put through a kinematic test: a turn to the better
side, started at once and held until the aircraft has turned 180°, at its present speed, for 120 s, checked
against the zone's P_H along the path — once at the fastest turn of the 7 actions (5° per 5-s step, 1°/s;
the largest of ``--turns`` when the action set is the ablation's)
and once at the vehicle's own turn rate (6–9°/s, at which a reroute is flown). No acceleration and no wind:
an aircraft that is still speeding up after departure turns wider than this, so the counts are upper bounds.
The outcome and the test are reported by the distance from the zone's centre at first sight.

Prints a table per agent; ``--json`` prints one JSON line instead.

    python tools/nofly_encounters.py --agents heuristic,d2mav-a --days 3
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent_client.agents import AgentContext, make_agent
from agent_client.agents.base import Agent, AgentOutput, ObservationBatch
from agent_client.cli.eval import MAX_CHUNK_DAYS, check_held_out, check_turns, split_agents
from agent_client.local import run_local
from protocol.vocabulary import TURN_DEG
from sim_server.core.config import SimConfig
from sim_server.core.days import evaluation_days
from sim_server.core.features import N_THETA, N_WPT
from sim_server.core.hazards import NOFLY
from sim_server.core.scenario import load_scenario
from sim_server.core.simulation import EpisodeSpec, Simulation
from sim_server.core.tasks import TASKS
from sim_server.core.terminal import NO_FLY, REACHED_VERTIPORT, TERMINAL_STATES
from sim_server.episode import add_turns_option, build_config, parse_energy, parse_turns

DEPARTURE_STEPS = 1  # decision steps from spawn within which a first sight counts as "at departure"
ESCAPE_HORIZON_S = 120  # seconds of turning flight checked for the kinematic "could it get out" test
SIGHT_BINS_M = (0.0, 1000.0, 2000.0, 4000.0, float("inf"))  # distance from the zone's centre at first sight


@dataclass
class Encounter:
    """One flight from its first sight of the no-fly zone on."""

    k_first: int
    via: str  # "waypoint" or "ring"
    dist_first_m: float
    heading_first: float
    heading_last: float = 0.0
    turns: int = 0  # decision steps with a turning action
    full_rate: int = 0  # of those, steps at the largest heading change (±5° per step, 1°/s)
    steps: int = 0  # decision steps recorded from first sight on
    k_first_turn: int = -1  # the decision step of the first turning action after sight
    reroutes: int = 0
    actions: dict[int, int] = field(default_factory=dict)
    terminal: int = -1
    k_end: int = -1
    k_spawn: int = -1
    escapable_action_rate: bool = False  # a turn at ±5° per decision step (1°/s) from first sight clears the zone
    escapable_vehicle_rate: bool = False  # a turn at the vehicle's own rate (6–9°/s, a reroute's) clears it


class SightRecorder(Agent):
    """Wraps an agent: acts as it does, and records what each observation showed of the no-fly zone."""

    kind = "sight-recorder"

    def __init__(self, inner: Agent, sim: Simulation, beta: float) -> None:
        super().__init__(inner.context)
        self.inner = inner
        self.sim = sim
        self.beta = beta
        self.encounters: dict[int, Encounter] = {}  # by flight row of the simulation
        self.sighted = np.zeros(len(sim.flights), dtype=bool)
        self.obs_below_field = 0  # probes where the observation read less than the zone's own P_H (must stay 0)
        lay = sim.obs_layout
        self.c_wdx = [lay.index[f"wpt{j}_dx"] for j in range(1, N_WPT + 1)]
        self.c_wdy = [lay.index[f"wpt{j}_dy"] for j in range(1, N_WPT + 1)]
        self.c_probe = ([lay.index[f"wpt{j}_p_hazard"] for j in range(1, N_WPT + 1)]
                        + [lay.index[f"ring{j:02d}_p_hazard"] for j in range(N_THETA)] + [lay.index["own_p_hazard"]])
        turn = np.asarray(sim.config.turn_deg)  # the paper's -5, -1, 0, +1, +5 unless --turns (an ablation)
        self.turn_deg = turn
        self.turn_actions = frozenset(np.flatnonzero(turn != 0.0).tolist())  # 0, 1, 3, 4: they change the heading
        self.max_turn = float(np.abs(turn).max())  # the fastest turn the actions allow (5° per decision step)
        self.c_heading = lay.index["heading"]
        self.c_tas = lay.index["tas_h"]
        ang = np.radians(np.arange(N_THETA) * (360.0 / N_THETA))  # absolute bearings, as the kernel's ring
        r = float(sim.config.r_field_m)
        self.ring_dx, self.ring_dy = r * np.sin(ang), r * np.cos(ang)

    def reset(self) -> None:
        self.inner.reset()

    def on_spawn(self, ids: Sequence[str]) -> None:
        self.inner.on_spawn(ids)

    def act(self, batch: ObservationBatch) -> AgentOutput:
        out = self.inner.act(batch)
        self._record(batch, out)
        return out

    def _record(self, batch: ObservationBatch, out: AgentOutput) -> None:
        sim, st = self.sim, self.sim.state
        slots = sim.active_slots  # run_local builds the batch of exactly these slots, in this order
        if len(slots) != len(batch.ids):
            raise RuntimeError("the batch is not the simulation's active slots")
        if not len(slots):
            return
        obs = np.asarray(batch.obs, dtype=np.float64)
        x, y, ep = st.x[slots], st.y[slots], st.ep[slots]
        px = np.concatenate([x[:, None] + obs[:, self.c_wdx], x[:, None] + self.ring_dx, x[:, None]], axis=1)
        py = np.concatenate([y[:, None] + obs[:, self.c_wdy], y[:, None] + self.ring_dy, y[:, None]], axis=1)
        zone = sim.hazards.field(ep, px, py, kind=NOFLY)  # (n, N_WPT + N_THETA + 1): the zone's own P_H
        self.obs_below_field += int((obs[:, self.c_probe] < zone - 1e-4).sum())
        above = zone > self.beta
        by_wpt = above[:, :N_WPT].any(axis=1)
        seen = above.any(axis=1)
        rows = st.flight[slots]
        track = np.flatnonzero((seen | self.sighted[rows]) & (rows >= 0))
        if not len(track):
            return
        acts = np.asarray(out.actions)
        dist, _ = sim.hazards.nearest(ep[track], x[track], y[track], NOFLY)
        new = np.array([int(rows[i]) not in self.encounters for i in track], dtype=bool)
        esc_action, esc_vehicle = np.zeros(len(track), dtype=bool), np.zeros(len(track), dtype=bool)
        if new.any():  # the kinematic test, once per flight, at its first sight
            sl, hd = slots[track[new]], obs[track[new], self.c_heading]
            v = np.maximum(obs[track[new], self.c_tas], 1.0)
            action_rate = np.full(len(sl), self.max_turn / self.sim.config.decision_dt_s)  # [deg/s]: 1 for the paper's
            esc_action[new] = self._escapable(st.ep[sl], st.x[sl], st.y[sl], hd, v, action_rate)
            esc_vehicle[new] = self._escapable(st.ep[sl], st.x[sl], st.y[sl], hd, v, st.turn_rate[sl])
        for n, i in enumerate(track.tolist()):
            row = int(rows[i])
            e = self.encounters.get(row)
            hdg = float(obs[i, self.c_heading])
            if e is None:
                e = Encounter(k_first=sim.k, via="waypoint" if by_wpt[i] else "ring", dist_first_m=float(dist[n]),
                              heading_first=hdg, escapable_action_rate=bool(esc_action[n]),
                              escapable_vehicle_rate=bool(esc_vehicle[n]))
                self.encounters[row] = e
                self.sighted[row] = True
            e.heading_last = hdg
            a = int(acts[i])
            e.actions[a] = e.actions.get(a, 0) + 1
            e.turns += int(a in self.turn_actions)
            e.full_rate += int(a in self.turn_actions and abs(self.turn_deg[a]) == self.max_turn)
            e.steps += 1
            if a in self.turn_actions and e.k_first_turn < 0:
                e.k_first_turn = sim.k
            e.reroutes += int(i in out.reroutes)

    def _escapable(self, ep: np.ndarray, x: np.ndarray, y: np.ndarray, heading: np.ndarray, tas: np.ndarray,
                   rate: np.ndarray) -> np.ndarray:
        """Whether a turn started now, at ``rate`` [deg/s] to the better side and held until the aircraft has
        turned 180°, at the present speed, keeps every point of the next ``ESCAPE_HORIZON_S`` seconds at a
        no-fly P_H ≤ β. Kinematics only (no acceleration, no wind): at departure the aircraft still speeds up,
        which widens its turns, so this is an upper bound of what the turn can do."""
        t = np.arange(1, ESCAPE_HORIZON_S + 1, dtype=np.float64)
        ok = np.zeros(len(x), dtype=bool)
        for side in (-1.0, 1.0):
            turned = np.minimum(rate[:, None] * t, 180.0)  # (n, T) degrees turned at each second
            psi = np.radians(heading[:, None] + side * turned)
            px = x[:, None] + np.cumsum(tas[:, None] * np.sin(psi), axis=1)
            py = y[:, None] + np.cumsum(tas[:, None] * np.cos(psi), axis=1)
            ok |= self.sim.hazards.field(ep, px, py, kind=NOFLY).max(axis=1) <= self.beta
        return ok

    def finish(self) -> tuple[list[Encounter], np.ndarray]:
        """The encounters with their terminal states filled in, and every finished flight's terminal code."""
        c = self.sim.log.columns()
        term = c["terminal"].astype(np.int64)
        for row, t, k, k0 in zip(c["flight_row"].tolist(), term.tolist(), c["k_end"].tolist(), c["k_spawn"].tolist(),
                                 strict=True):
            e = self.encounters.get(int(row))
            if e is not None:
                e.terminal, e.k_end, e.k_spawn = int(t), int(k), int(k0)
        return [e for e in self.encounters.values() if e.terminal >= 0], term


def fly(agent: Agent, task: str, energy: tuple[float, float], days: list[int], seed: int, scenario_name: str,
        window_h: float | None, turn_deg: Sequence[float] = TURN_DEG) -> tuple[list[Encounter], np.ndarray, SimConfig]:
    """Fly ``days`` with ``agent`` (batches of at most MAX_CHUNK_DAYS days, as ``aamcm eval``); the encounters,
    every finished flight's terminal code, and the configuration flown."""
    scenario = agent.context.scenario
    cfg = build_config(task, scenario=scenario_name, energy=energy, placement="busiest", window_h=window_h,
                       overrides={"record_tracks": False, "turn_deg": tuple(turn_deg)})
    encounters: list[Encounter] = []
    terms: list[np.ndarray] = []
    for start in range(0, len(days), MAX_CHUNK_DAYS):
        sim = Simulation(cfg, scenario, [EpisodeSpec(seed, d) for d in days[start:start + MAX_CHUNK_DAYS]])
        rec = SightRecorder(agent, sim, float(cfg.hazards.nofly_beta))
        run_local(sim, rec)
        enc, term = rec.finish()
        if rec.obs_below_field:
            print(f"warning: {agent.kind}: {rec.obs_below_field} probes read less than the zone's own P_H",
                  file=sys.stderr)
        encounters += enc
        terms.append(term)
    return encounters, np.concatenate(terms), cfg


def _spread(v: Sequence[float], digits: int = 0) -> dict[str, float] | None:
    if not len(v):
        return None
    a = np.asarray(v, dtype=float)
    return {"median": round(float(np.median(a)), digits), "min": round(float(a.min()), digits),
            "max": round(float(a.max()), digits)}


def _frac(k: int, n: int) -> float | None:
    return round(k / n, 3) if n else None


def summarise(enc: list[Encounter], term: np.ndarray, dt: float) -> dict[str, Any]:
    """The per-agent numbers (see the module docstring)."""
    nf = [e for e in enc if e.terminal == NO_FLY]
    other = [e for e in enc if e.terminal != NO_FLY]

    def group(g: list[Encounter]) -> dict[str, Any]:
        steps = [e.k_end - e.k_first for e in g]
        flown = [abs((e.heading_last - e.heading_first + 180.0) % 360.0 - 180.0) for e in g]
        return {
            "flights": len(g),
            "steps_sight_to_end": _spread(steps),
            "seconds_sight_to_end": _spread([s * dt for s in steps]),
            "first_sight_waypoint": _frac(sum(e.via == "waypoint" for e in g), len(g)),
            "first_sight_ring_only": _frac(sum(e.via == "ring" for e in g), len(g)),
            "any_heading_change": _frac(sum(e.turns > 0 for e in g), len(g)),
            "any_reroute": _frac(sum(e.reroutes > 0 for e in g), len(g)),
            "steps_sight_to_first_turn": _spread([e.k_first_turn - e.k_first for e in g if e.k_first_turn >= 0]),
            "full_rate_step_share": _frac(sum(e.full_rate for e in g), sum(e.steps for e in g)),
            "dist_first_sight_m": _spread([e.dist_first_m for e in g]),
            "abs_heading_flown_deg": _spread(flown),
        }

    by_distance = {}  # how the outcome depends on how far from the zone it was first seen
    for lo, hi in zip(SIGHT_BINS_M[:-1], SIGHT_BINS_M[1:], strict=True):
        g = [e for e in enc if lo <= e.dist_first_m < hi]
        label = f"{lo / 1000:g}-{hi / 1000:g} km" if np.isfinite(hi) else f">{lo / 1000:g} km"
        by_distance[label] = {"saw": len(g), "no_fly": sum(e.terminal == NO_FLY for e in g),
                              "escapable_action_rate": sum(e.escapable_action_rate for e in g),
                              "escapable_vehicle_rate": sum(e.escapable_vehicle_rate for e in g),
                              # seen from the flight's first decision: the zone lies at its departure vertiport
                              "at_departure": sum(e.k_first - e.k_spawn <= DEPARTURE_STEPS for e in g)}
    return {
        "flights": int(len(term)),
        "by_sight_distance": by_distance,
        "no_fly_all": int((term == NO_FLY).sum()),
        "no_fly_unseen": int((term == NO_FLY).sum()) - len(nf),
        "saw_zone": len(enc),
        "saw_then_no_fly": len(nf),
        "saw_then_vertiport": sum(e.terminal in REACHED_VERTIPORT for e in enc),
        "saw_then_other": {TERMINAL_STATES[c]: n for c in sorted({e.terminal for e in other})
                           if c not in REACHED_VERTIPORT and (n := sum(e.terminal == c for e in other))},
        "no_fly": group(nf),
        "avoided": group(other),
    }


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, dict):
        return f"{v['median']:g} [{v['min']:g}-{v['max']:g}]"
    if isinstance(v, float):
        return f"{100 * v:.0f} %"
    return str(v)


def table(doc: dict[str, Any]) -> str:
    agents = list(doc["agents"])
    w = max(24, *(len(a) + 2 for a in agents))
    head = f"{'':34s}" + "".join(f"{a + ' no_fly':>{w}s}{a + ' other':>{w}s}" for a in agents)
    lines = [f"{doc['task']}, {doc['energy_kwh'][0]:g}-{doc['energy_kwh'][1]:g} kWh, evaluation days "
             f"0..{doc['days'] - 1} of seed {doc['seed']}, sight = a no-fly P_H probe > {doc['beta']:g}", ""]
    for a in agents:
        s = doc["agents"][a]
        lines.append(f"{a}: {s['flights']} flights, {s['no_fly_all']} no_fly ({s['no_fly_unseen']} never saw the "
                     f"zone); {s['saw_zone']} saw the zone -> {s['saw_then_no_fly']} no_fly, "
                     f"{s['saw_then_vertiport']} reached a vertiport, other {s['saw_then_other'] or '-'}")
    lines += ["", "flights that saw the zone, by outcome (median [min-max]; 'other' = did not end no_fly):", head]
    rows = [("flights", "flights"), ("decision steps sight -> end", "steps_sight_to_end"),
            ("seconds sight -> end", "seconds_sight_to_end"), ("first sight via a waypoint", "first_sight_waypoint"),
            ("first sight via ring only", "first_sight_ring_only"), ("any heading change (turn)", "any_heading_change"),
            ("any reroute", "any_reroute"), ("decision steps sight -> 1st turn", "steps_sight_to_first_turn"),
            (f"steps turning at {doc['max_turn_deg']:g} deg/step", "full_rate_step_share"),
            ("dist. to centre at sight [m]", "dist_first_sight_m"),
            ("|heading change flown| [deg]", "abs_heading_flown_deg")]
    for label, key in rows:
        cells = "".join(f"{_fmt(doc['agents'][a][g][key]):>{w}s}" for a in agents for g in ("no_fly", "avoided"))
        lines.append(f"{label:34s}{cells}")
    lines += ["", "ended in the zone / saw it, by distance from its centre at first sight:"]
    for a in agents:
        cells = ", ".join(f"{k}: {v['no_fly']}/{v['saw']} ({v['at_departure']} at departure)"
                          for k, v in doc["agents"][a]["by_sight_distance"].items())
        rate = f"{doc['max_turn_deg'] / doc['decision_dt_s']:g}°/s"
        esc = ", ".join(f"{k}: {v['escapable_action_rate']} at {rate}, {v['escapable_vehicle_rate']} at the vehicle's"
                        for k, v in doc["agents"][a]["by_sight_distance"].items())
        lines.append(f"  {a}: {cells}")
        lines.append(f"    could get out by turning from first sight (kinematics): {esc}")
    lines.append(f"\n{doc['wall_time_s']:.0f} s")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--agents", default="heuristic,d2mav-a", help="agent kinds, comma-separated (default: %(default)s)")
    p.add_argument("--task", default="T5", help="curriculum task (default: %(default)s)")
    p.add_argument("--energy", default="20-250", metavar="LO-HI", help="initial energy [kWh] (default: %(default)s)")
    p.add_argument("--days", type=int, default=2, help="evaluation days 0..N-1 (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="traffic seed (default: %(default)s)")
    p.add_argument("--scenario", default="nyc", help="scenario (default: %(default)s)")
    p.add_argument("--window-h", type=float, default=None, help="shorter window [h], for quick looks")
    add_turns_option(p, "; as aamcm eval --turns")
    p.add_argument("--json", action="store_true", help="print one JSON line instead of the table")
    a = p.parse_args(argv)
    task = a.task.upper()
    if task not in TASKS:
        p.error(f"unknown task {a.task!r}; expected one of {', '.join(TASKS)}")
    if a.days < 1:
        p.error("--days must be >= 1")
    energy = parse_energy(a.energy)
    turns = parse_turns(a.turns)
    agents = split_agents(a.agents)
    if not agents:
        p.error("--agents is empty")
    dr = evaluation_days(a.days, a.seed)
    scenario = load_scenario(a.scenario)
    made = {}
    for spec in agents:  # refuse a checkpoint trained or selected on these days, as aamcm eval does
        made[spec] = make_agent(spec, AgentContext(scenario, task))
        try:
            check_held_out(spec, getattr(made[spec], "trained_on", []), dr)
            check_turns(spec, getattr(made[spec], "trained_turns", None), turns)
        except ValueError as e:
            p.error(str(e))
    t0 = time.perf_counter()
    doc: dict[str, Any] = {"task": task, "energy_kwh": list(energy), "days": a.days, "seed": a.seed, "agents": {}}
    for spec in agents:
        enc, term, cfg = fly(made[spec], task, energy, list(range(dr.start, dr.stop)), a.seed, a.scenario,
                             a.window_h, turns)
        doc["agents"][spec] = summarise(enc, term, float(cfg.decision_dt_s))
    doc.update(beta=float(cfg.hazards.nofly_beta), nofly_zones_per_day=int(cfg.hazards.nofly),
               turn_deg=list(cfg.turn_deg), max_turn_deg=max(abs(d) for d in cfg.turn_deg),
               decision_dt_s=float(cfg.decision_dt_s),
               wall_time_s=round(time.perf_counter() - t0, 1))
    print(json.dumps(doc) if a.json else table(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
