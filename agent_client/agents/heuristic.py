"""The heuristic CM agents: the paper's Algorithm 1 (appendix) as written, our improved variant, and the
improved variant with ground risk (the paper's future work).

Three kinds share one implementation (:class:`Algorithm1Agent`) and differ only in their default options;
each option can also be set in the kind string (``heuristic-plus:risk=sum,entry_nodes=1``):

| option | `heuristic` (Algorithm 1) | `heuristic-plus` | what it does |
|---|---|---|---|
| ``risk`` | ``sum`` | ``loc`` | route risk R_PH: the accumulated P_H, or a probability of losing control |
| ``entry_nodes`` | 1 | 4 | network nodes nearest the aircraft tried as the way into the network |
| ``energy_margin`` | 1.0 | 1.1 | factor on the required flight time, in the trigger and in the reach |
| ``trigger_distance`` | ``dest`` | ``route`` | T_required from ρ_dest, or from max(ρ_dest, route still to fly) |
| ``speed`` | ``tas`` | ``ground`` | v in T_required: the horizontal TAS v_xy, or TAS + wind along the heading |
| ``detour`` | 0 | 1 | hide edges riskier than the threshold and run a risk-weighted second pass |
| ``ahead`` | 0 | 1 | also trigger when the legs ahead cross a field just learnt about |

``heuristic-risk`` is ``heuristic-plus`` with a ground-risk term in the route cost. docs/results.md
("The heuristic agents") gives the paper's text for every choice and where we had to read it.

**Trigger** (vectorised over the aircraft of a batch, every decision step):

- energy: ``T_remaining = E / Ė`` against ``T_required = ρ / v`` times ``energy_margin``. While the aircraft
  still accelerates after departure its speed says little about its cruise speed, so the energy trigger
  waits for the end of the acceleration unless the flight is hopeless even at 174 kn (``accel_guard``,
  on in every kind: the paper's aircraft also start at 5–65 kn, and ρ_dest over the spawn speed would flag
  nearly every departure).
- hazard: P_H at either route waypoint (``wpt1/wpt2_p_hazard``) or at the destination above
  ``P_H_threshold`` = 0.2; with ``ahead``, also the estimated risk of the legs ownship → wpt1 → wpt2 above
  the threshold whenever the aircraft has just learnt something about a hazard (a leg can pass through a
  field without a waypoint in it).

**Estimator**: :mod:`agent_client.agents.estimator` (state-space information only, no hazard map; P_H
samples below ``p_floor`` = 1e-3, the sensor's assumed resolution, are ignored: the float32 tail of the
Gaussian would otherwise reveal a centre ~3.9 km away).

**Route risk** ``R_PH``: the estimated field is sampled every ≤100 m along a path. ``risk="sum"``
accumulates P̂ once per decision step flown (per metre at the aircraft's step length ``v·decision_dt``),
the paper's "accumulated P_H". ``risk="loc"`` turns P̂ into the per-step chance of loss of control
``erf(P̂ / (√2·std_β))`` of the simulator's half-normal β (the config's ``loc_beta_std``) and accumulates
``R_PH = 1 − exp(−Σ −ln(1 − p_step)·Δs/ℓ)``, a probability of losing control along the route; the sum lets
routes pass ~600 m from a centre, where losing control is still likely (docs/results.md).

**Reroute** on a trigger (:mod:`agent_client.agents.planner`): Dijkstra on the corridor network from each
of the ``entry_nodes`` network nodes nearest the aircraft, to every vertiport, each entry reached by a
straight leg from the aircraft. With ``detour``, edges whose own risk already exceeds the threshold are
hidden, and a second pass (Dijkstra from a virtual source at the aircraft, risk added to the weights) runs
for vertiports whose shortest usable route is too risky yet shorter than the best qualifying one. The
selected route is the shortest (``prefer_destination``: the destination first when it qualifies) whose risk
≤ threshold, flyable with the remaining energy (route length ≤ T_remaining · v / margin), to a vertiport
whose P_H ≤ threshold (and not the departure vertiport while still within d_goal of it). If none:
StraightReroute, the nearest vertiport whose straight path has risk ≤ threshold, else the one of lowest
straight-path risk. Output: ``Reroute(vertiport, waypoints)`` (node positions, vertiport last).

**Once per situation**: per aircraft the agent remembers its samples, the knowledge version and its last
plan. A flagged aircraft is planned again only when its knowledge of hazards changed (at most every 3
steps), or when a plan that was flyable turns out short of energy (at most every 12 steps); a plan
identical to what the aircraft already flies is not issued. Nothing flagged → no action, ever.
Memory is cleared in :meth:`Algorithm1Agent.on_spawn`.

**Cost**: the per-step checks are numpy over the batch; Python work happens only for aircraft that sense
something or are flagged. Edge risks and the shortest-path trees are memoised by the content of an
aircraft's estimate (rounded to 10 m), the hidden-edge set and the cost model, so aircraft that learnt the
same field reuse them (a cache of computations, not shared knowledge: each aircraft plans with its own).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
from typing import Any, ClassVar

import numpy as np

from sim_server.core.actions import NO_ACTION, Reroute
from sim_server.core.features import INDEX, N_THETA, observation_layout
from sim_server.core.tasks import task_config
from sim_server.core.vehicles import VMAX_MPS

from .base import Agent, AgentContext, AgentOutput, ObservationBatch
from .estimator import Memory, erf, p_to_distance, ring_fix
from .planner import Plan, VertiportRoutes, route_planner, sample_segments

P_H_THRESHOLD = 0.2

# observation columns (O_t and V_t: the same in every scenario's layout; the vertiport block is per scenario)
_E, _EDOT, _TAS, _ACC, _HDG = INDEX["energy"], INDEX["energy_rate"], INDEX["tas_h"], INDEX["accel_h"], INDEX["heading"]
_WN, _WE, _PC = INDEX["wind_north"], INDEX["wind_east"], INDEX["p_casualty"]
_W1 = [INDEX["wpt1_dx"], INDEX["wpt1_dy"], INDEX["wpt1_p_hazard"], INDEX["wpt1_dist_dest"]]
_W2 = [INDEX["wpt2_dx"], INDEX["wpt2_dy"], INDEX["wpt2_p_hazard"], INDEX["wpt2_dist_dest"]]
_DEST_DIST, _DEST_P = INDEX["dest_dist"], INDEX["dest_p_hazard"]
_RING0 = INDEX["ring00_p_hazard"]
_OWN_P = INDEX["own_p_hazard"]
_PROBE_COLS = np.r_[_RING0 : _RING0 + N_THETA, _OWN_P]  # 20 ring probes then ownship

V_FASTEST = float(VMAX_MPS.max())
REF_FALL_SPEED = 50.0  # [m/s] airspeed of the reference fall of the ground-risk edge costs
_CHOICES = {"risk": ("loc", "sum"), "trigger_distance": ("dest", "route"), "speed": ("tas", "ground")}


class Algorithm1Agent(Agent):
    """Algorithm 1 with a state-space-only hazard estimator; the kinds set :attr:`DEFAULTS` (module doc)."""

    kind = "algorithm1"
    DEFAULTS: ClassVar[dict[str, Any]] = {}

    def __init__(self, context: AgentContext, checkpoint: str | None = None, **options) -> None:
        super().__init__(context, checkpoint)
        opts: dict[str, Any] = dict(self.DEFAULTS)
        opts.update(_parse_options(checkpoint))
        opts.update(options)
        self.threshold = float(opts.pop("threshold", P_H_THRESHOLD))
        self.p_floor = float(opts.pop("p_floor", 1e-3))
        self.risk_measure = str(opts.pop("risk"))
        self.energy_margin = float(opts.pop("energy_margin"))
        self.prefer_destination = bool(int(opts.pop("prefer_destination", 0)))
        self.entry_nodes = int(opts.pop("entry_nodes"))
        self.trigger_distance = str(opts.pop("trigger_distance"))
        self.speed = str(opts.pop("speed"))
        self.detour = bool(int(opts.pop("detour")))
        self.ahead = bool(int(opts.pop("ahead")))
        self.accel_guard = bool(int(opts.pop("accel_guard", 1)))
        for name, allowed in _CHOICES.items():
            if getattr(self, "risk_measure" if name == "risk" else name) not in allowed:
                raise ValueError(f"{self.kind}: {name} must be one of {', '.join(allowed)}")
        if self.entry_nodes < 1:
            raise ValueError(f"{self.kind}: entry_nodes must be >= 1, got {self.entry_nodes}")
        self._init_options(opts)
        if opts:
            raise ValueError(f"{self.kind}: unknown option(s) {sorted(opts)}")
        cfg = task_config(context.task)
        self.sigma = cfg.hazards.sigma_m
        self.beta_std = cfg.hazards.loc_beta_std
        self.decision_dt = cfg.decision_dt_s
        self.d_goal = cfg.d_goal_m
        self.config = cfg
        ang = np.radians(np.arange(N_THETA) * (360.0 / N_THETA))
        r = cfg.r_field_m
        self.probe_rel = np.vstack([np.column_stack([r * np.sin(ang), r * np.cos(ang)]), [[0.0, 0.0]]])
        self.planner = route_planner(context.scenario)
        layout = observation_layout(context.scenario.n_vertiports)  # h_t: 3 columns per vertiport of the scenario
        self._vp_dist, self._vp_p = layout.vp_dist, layout.vp_p_hazard
        self.memory: dict[str, Memory] = {}
        self._edge_cache: dict[tuple, np.ndarray] = {}  # memoised, never shared knowledge: see _knowledge_key
        self._trees: dict[tuple, dict] = {}
        self.stats = {"plans": 0, "reroutes": 0, "network": 0, "straight": 0}

    def _init_options(self, opts: dict) -> None:
        """Subclasses take their own options out of ``opts``."""

    # -- Agent interface -------------------------------------------------------------------------
    def reset(self) -> None:
        self.memory.clear()

    def on_spawn(self, ids: Sequence[str]) -> None:
        for k in ids:
            self.memory.pop(k, None)

    def _mem(self, key: str, flight: str) -> Memory:
        m = self.memory.get(key)
        if m is None or m.flight != flight:
            m = Memory(flight=flight)
            self.memory[key] = m
        return m

    def act(self, batch: ObservationBatch) -> AgentOutput:
        obs = np.asarray(batch.obs, dtype=np.float64)
        n = len(obs)
        out = AgentOutput(actions=np.full(n, NO_ACTION, dtype=np.int64))
        if n == 0:
            return out
        xy = np.asarray(batch.xy, dtype=float)
        thr = self.threshold
        # ---- energy: T_required > T_remaining ----
        e, edot = obs[:, _E], obs[:, _EDOT]
        t_rem = np.where(edot > 0, e / np.maximum(edot, 1e-12), np.inf)
        v = self._ground_speed(obs) if self.speed == "ground" else obs[:, _TAS]
        w1 = obs[:, _W1]
        if self.trigger_distance == "route":  # the straight distance, or the route still to fly if longer
            rho = np.maximum(obs[:, _DEST_DIST], np.hypot(w1[:, 0], w1[:, 1]) + w1[:, 3])
        else:
            rho = obs[:, _DEST_DIST]
        short = rho * self.energy_margin / np.maximum(v, 0.1) > t_rem
        if self.accel_guard:
            # still accelerating after departure (at the departure point itself the acceleration reads 0)
            at_origin = obs[np.arange(n), self._vp_dist[np.asarray(batch.origin, dtype=np.int64)]] < 1.0
            accelerating = (obs[:, _ACC] > 0.05) | at_origin
            hopeless = rho / V_FASTEST > t_rem
            energy_flag = np.where(accelerating, hopeless, short)
        else:
            accelerating = np.zeros(n, dtype=bool)
            energy_flag = short
        # ---- hazard at a route waypoint or at the destination (Algorithm 1) ----
        hazard_flag = (w1[:, 2] > thr) | (obs[:, _W2[2]] > thr) | (obs[:, _DEST_P] > thr)
        # ---- sensing: remember samples, learn centres ----
        probes = obs[:, _PROBE_COLS]
        wp = obs[:, [_W1[2], _W2[2]]]
        sensing = np.flatnonzero((probes > self.p_floor).any(axis=1) | (wp > self.p_floor).any(axis=1))
        learnt = np.zeros(n, dtype=bool)
        if len(sensing):
            learnt[sensing] = self._sense(batch, obs, xy, sensing)
        # ---- heuristic-plus: the legs ahead pass through a field the aircraft just learnt about ----
        ahead = np.zeros(n, dtype=bool)
        if self.ahead:
            for i in np.flatnonzero(learnt & ~hazard_flag & ~energy_flag):
                m = self.memory[batch.ids[i]]
                a = np.stack([xy[i], xy[i] + obs[i, _W1[:2]]])
                b = np.stack([xy[i] + obs[i, _W1[:2]], xy[i] + obs[i, _W2[:2]]])
                if self._to_risk(self._segments_h(m, a, b, float(v[i])).sum()) > thr:
                    ahead[i] = True
        for i in np.flatnonzero(energy_flag | hazard_flag | ahead):
            self._maybe_plan(batch, int(i), obs[i], xy[i], float(v[i]), float(t_rem[i]), bool(energy_flag[i]), out,
                             accelerating=bool(accelerating[i]))
        return out

    # -- pieces ----------------------------------------------------------------------------------
    def _ground_speed(self, obs: np.ndarray) -> np.ndarray:
        h = np.radians(obs[:, _HDG])
        along = obs[:, _WE] * np.sin(h) + obs[:, _WN] * np.cos(h)
        tas = obs[:, _TAS]
        return np.maximum(tas + along, 0.5 * tas)

    def _sense(self, batch: ObservationBatch, obs: np.ndarray, xy: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Fold this step's samples of ``rows`` into their memories; True where a new hazard was learnt."""
        probes = obs[rows][:, _PROBE_COLS]
        c_rel, ok = ring_fix(self.probe_rel, probes, self.p_floor, self.sigma)
        changed = np.zeros(len(rows), dtype=bool)
        for j, i in enumerate(rows):
            m = self._mem(batch.ids[i], batch.flights[i])
            before = m.version
            x0, y0 = xy[i]
            if ok[j]:
                m.add_centre(np.array([x0 + c_rel[j, 0], y0 + c_rel[j, 1]]))
            elif probes[j].max() > self.p_floor:
                k = int(probes[j].argmax())  # two fields in view, or too few probes: the strongest circle
                m.add_sample(x0 + self.probe_rel[k, 0], y0 + self.probe_rel[k, 1],
                             float(p_to_distance(probes[j, k], self.sigma)))
            for cols in (_W1, _W2):
                p = obs[i, cols[2]]
                if p > self.p_floor:
                    m.add_sample(x0 + obs[i, cols[0]], y0 + obs[i, cols[1]], float(p_to_distance(p, self.sigma)))
            changed[j] = m.version != before
        return changed

    def _sense_vertiports(self, m: Memory, obs_row: np.ndarray) -> None:
        p = obs_row[self._vp_p]
        for k in np.flatnonzero(p > self.p_floor):
            x, y = self.planner.vp_xy[k]
            m.add_sample(float(x), float(y), float(p_to_distance(p[k], self.sigma)))

    def _hazard_per_step(self, ph: np.ndarray) -> np.ndarray:
        """Hazard of one decision step at estimated P_H: −ln(1 − p_step), or P_H itself for risk='sum'."""
        if self.risk_measure == "sum":
            return np.asarray(ph, dtype=float)
        p_step = np.minimum(erf(ph / (math.sqrt(2.0) * self.beta_std)), 1.0 - 1e-12)
        return -np.log1p(-p_step)

    def _hazard_rate(self, ph: np.ndarray, v: float) -> np.ndarray:
        """Hazard per metre flown at speed ``v``: per-step hazard / step length (v · decision interval)."""
        return self._hazard_per_step(ph) / (max(v, 1.0) * self.decision_dt)

    def _to_risk(self, h: float) -> float:
        """Integrated hazard -> the route risk R_PH compared with the threshold."""
        return float(h) if self.risk_measure == "sum" else 1.0 - math.exp(-float(h))

    def _to_risk_array(self, h: np.ndarray) -> np.ndarray:
        return h if self.risk_measure == "sum" else -np.expm1(-h)

    @property
    def _h_max(self) -> float:
        """The integrated hazard that equals the threshold risk."""
        return self.threshold if self.risk_measure == "sum" else -math.log1p(-min(self.threshold, 0.999999))

    def _segments_h(self, m: Memory, a: np.ndarray, b: np.ndarray, v: float) -> np.ndarray:
        """Integrated hazard along each straight segment a[k] -> b[k] under the estimate of ``m``."""
        if not m.knows_something:
            return np.zeros(len(a))
        pts, w, seg = sample_segments(a, b)
        ph = m.field(pts[:, 0], pts[:, 1], self.sigma)
        return np.bincount(seg, weights=self._hazard_rate(ph, v) * w, minlength=len(a))

    def _maybe_plan(self, batch: ObservationBatch, i: int, row: np.ndarray, xy: np.ndarray, v: float, t_rem: float,
                    energy_flag: bool, out: AgentOutput, accelerating: bool) -> None:
        m = self._mem(batch.ids[i], batch.flights[i])
        k = batch.step
        if m.planned:
            since = k - m.plan_k
            knowledge = m.version != m.plan_version and since >= 3
            energy = energy_flag and m.plan_flyable and since >= 12
            if not (knowledge or energy):
                return
        self._sense_vertiports(m, row)
        v_plan = max(v, 35.0) if accelerating else v
        plan = self.plan(m, row, xy, v_plan, t_rem, origin=int(batch.origin[i]), destination=int(batch.destination[i]),
                         t=float(batch.t))
        self.stats["plans"] += 1
        m.planned, m.plan_k, m.plan_version = True, k, m.version
        if plan is None:
            return
        m.plan_flyable = plan.flyable
        same_as_flown = plan.vertiport == int(batch.target[i]) and self._same_route(row, xy, plan.waypoints)
        same_as_issued = (plan.vertiport == m.plan_target and m.plan_wpts is not None
                          and m.plan_wpts.shape == plan.waypoints.shape
                          and np.allclose(m.plan_wpts, plan.waypoints, atol=1.0))
        if same_as_flown or same_as_issued:
            return
        m.plan_target, m.plan_wpts = plan.vertiport, plan.waypoints
        out.reroutes[i] = Reroute(plan.vertiport, plan.waypoints)
        self.stats["reroutes"] += 1
        self.stats["network" if plan.network else "straight"] += 1

    @staticmethod
    def _same_route(row: np.ndarray, xy: np.ndarray, wpts: np.ndarray) -> bool:
        w1 = xy + row[_W1[:2]]
        w2 = xy + row[_W2[:2]]
        if len(wpts) == 1:
            return bool(np.hypot(*(wpts[0] - w1)) < 1.0)
        return bool(np.hypot(*(wpts[0] - w1)) < 1.0 and np.hypot(*(wpts[1] - w2)) < 1.0)

    # -- planning --------------------------------------------------------------------------------
    def _candidates(self, row: np.ndarray, origin: int) -> np.ndarray:
        """Vertiports the aircraft may land at: P_H there ≤ threshold, not the departure while within d_goal."""
        ok = row[self._vp_p] <= self.threshold
        if row[self._vp_dist[origin]] < self.d_goal * 1.05:
            ok[origin] = False
        return ok

    def _edge_extra(self, row: np.ndarray, xy: np.ndarray, t: float) -> tuple[tuple[np.ndarray, np.ndarray] | None,
                                                                              tuple]:
        """Extra relative cost per edge flown a -> b and b -> a (None = plain length, this agent), and a key
        that identifies it for memoisation."""
        return None, ()

    def _knowledge_key(self, m: Memory) -> tuple:
        """The estimate's content rounded to 10 m: memoises edge risks and shortest-path trees across plans."""
        if m._kk_key != m.key:
            cs = tuple(sorted((round(c[0] / 10.0), round(c[1] / 10.0)) for c in m.centres))
            ks = tuple(sorted((round(x / 10.0), round(y / 10.0), round(d / 10.0)) for x, y, d in m.circles))
            m._kk, m._kk_key = (cs, ks), m.key
        return m._kk

    def _edge_integral(self, kk: tuple, m: Memory) -> np.ndarray:
        """Per edge: Σ over its samples of the per-step hazard × metres (divide by the step length)."""
        hit = self._edge_cache.get(kk)
        if hit is None:
            pl = self.planner
            if m.knows_something:
                # from the rounded estimate itself, so that the memo never depends on which aircraft filled it
                r = Memory(centres=[np.array(c, dtype=float) * 10.0 for c in kk[0]],
                           circles=[(x * 10.0, y * 10.0, d * 10.0) for x, y, d in kk[1]])
                ph = r.field(pl.samp_xy[:, 0], pl.samp_xy[:, 1], self.sigma)
                hit = pl.edge_values(self._hazard_per_step(ph))
            else:
                hit = np.zeros(pl.n_edges)
            if len(self._edge_cache) > 4096:
                self._edge_cache.clear()
            self._edge_cache[kk] = hit
        return hit

    def _tree(self, sig: tuple, node: str, hidden: np.ndarray, extra, h_int: np.ndarray) -> VertiportRoutes:
        """The planner's routes from network node ``node`` to every vertiport over the edges not hidden,
        memoised by (knowledge, hidden edges, cost model)."""
        trees = self._trees.get(sig)
        if trees is None:
            if len(self._trees) > 1024:
                self._trees.clear()
            trees = self._trees[sig] = {}
        hit = trees.get(node)
        if hit is None:
            pl = self.planner
            fw, rv = pl.edge_weights(hidden, extra)
            hit = trees[node] = pl.routes_from(node, fw, rv, h_int)
        return hit

    def plan(self, m: Memory, row: np.ndarray, xy: np.ndarray, v: float, t_rem: float, origin: int,
             destination: int, t: float = 0.0) -> Plan | None:
        """RerouteInNetwork, else StraightReroute (Algorithm 1)."""
        pl = self.planner
        cand = self._candidates(row, origin)
        if not cand.any():
            return None
        h_max = self._h_max
        step_len = max(v, 1.0) * self.decision_dt
        kk = self._knowledge_key(m)
        h_int = self._edge_integral(kk, m)
        if self.detour:
            hidden = h_int / step_len > h_max  # an edge alone already riskier than the threshold
        else:
            hidden = np.zeros(pl.n_edges, dtype=bool)
        extra, extra_key = self._edge_extra(row, xy, t)
        sig = (kk, np.packbits(hidden).tobytes(), extra_key)
        d_all = np.hypot(pl.net_xy[:, 0] - xy[0], pl.net_xy[:, 1] - xy[1])
        entries = np.argsort(d_all)[: self.entry_nodes]
        d_ent = d_all[entries]
        h_ent = self._segments_h(m, np.repeat(xy[None, :], len(entries), axis=0), pl.net_xy[entries], v)
        reach = t_rem * max(v, 0.1) / self.energy_margin  # the longest flyable route [m]
        ne, nv = len(entries), len(pl.vp_ids)
        cost = np.full((ne, nv), np.inf)
        length = np.full((ne, nv), np.inf)
        risk = np.full((ne, nv), np.inf)
        trees = []
        for j, e in enumerate(entries):
            tr = self._tree(sig, pl.net_ids[e], hidden, extra, h_int)
            trees.append(tr)
            if h_ent[j] > h_max:
                continue
            cost[j] = d_ent[j] + tr.cost
            length[j] = d_ent[j] + tr.length
            risk[j] = self._to_risk_array(h_ent[j] + tr.integral / step_len)
        usable = cand[None, :] & (length <= reach)
        ok = usable & (risk <= self.threshold)
        best_cost = np.where(ok, cost, np.inf)
        if self.prefer_destination and ok[:, destination].any():
            j, k = int(np.argmin(best_cost[:, destination])), destination
        elif ok.any():
            j, k = np.unravel_index(int(np.argmin(best_cost)), best_cost.shape)
        else:
            j = k = -1

        def network_plan() -> Plan:
            return Plan(int(k), pl.route_xy(trees[j].paths[k]), float(length[j, k]), float(risk[j, k]), True, True)

        if self.prefer_destination and k == destination:
            return network_plan()
        if self.detour:
            # a second pass with the risk in the weights, only for vertiports whose shortest usable route is too
            # risky yet cheaper than the best qualifying one (a detour there could be the better choice)
            c_best = best_cost[j, k] if k >= 0 else np.inf
            c_any = np.where(usable, cost, np.inf).min(axis=0)
            need = c_any < c_best
            if self.prefer_destination and k != destination and np.isfinite(c_any[destination]):
                need[destination] = True
            if need.any():
                alt = self._penalised(m, xy, v, step_len, entries, d_ent, h_ent, h_int, hidden, extra, reach,
                                      np.flatnonzero(need & cand), destination)
                if alt is not None and (alt[0] < c_best or (self.prefer_destination and alt[1].vertiport == destination
                                                            and k != destination)):
                    return alt[1]
        if k >= 0:
            return network_plan()
        return self._straight(m, row, xy, v, t_rem, cand, t)

    def _penalised(self, m, xy, v, step_len, entries, d_ent, h_ent, h_int, hidden, extra, reach, vps, destination
                   ) -> tuple[float, Plan] | None:
        """Dijkstra from a virtual source at the aircraft with risk added to the weights (second pass)."""
        pl = self.planner
        h_edge = h_int / step_len
        pen = 1.0e5
        fw, rv = pl.edge_weights(hidden, extra, add=pen * h_edge)
        ew = [None if h > self._h_max else float(d + pen * h) for d, h in zip(d_ent, h_ent, strict=True)]
        entry_ids = [pl.net_ids[e] for e in entries]
        dist, paths = pl.dijkstra(entry_ids, d_ent, fw, rv, ew)
        found: list[tuple[float, Plan]] = []
        for k in vps:
            path = paths.get(pl.vp_ids[k])
            if path is None:
                continue
            jj = entry_ids.index(path[1])
            eids = pl.edge_ids(path[1:])
            length = float(d_ent[jj] + pl.length[eids].sum())
            h = float(h_ent[jj] + h_edge[eids].sum())
            r = self._to_risk(h)
            if length <= reach and r <= self.threshold:
                found.append((float(dist[pl.vp_ids[k]]) - pen * h,
                              Plan(int(k), pl.route_xy(path[1:]), length, r, True, True)))
        if not found:
            return None
        if self.prefer_destination:
            for c, p in found:
                if p.vertiport == destination:
                    return c, p
        return min(found, key=lambda cp: cp[0])

    def _straight(self, m: Memory, row: np.ndarray, xy: np.ndarray, v: float, t_rem: float, cand: np.ndarray,
                  t: float) -> Plan:
        """StraightReroute: the nearest vertiport whose straight path has risk ≤ threshold, else the least risky."""
        pl = self.planner
        ks = np.flatnonzero(cand)
        dist = row[self._vp_dist[ks]].astype(float)
        h = self._segments_h(m, np.repeat(xy[None, :], len(ks), axis=0), pl.vp_xy[ks], v)
        risk = h if self.risk_measure == "sum" else -np.expm1(-h)
        flyable = dist * self.energy_margin / max(v, 0.1) <= t_rem
        safe = risk <= self.threshold
        j = self._straight_pick(ks, dist, risk, safe, flyable, row, xy, v, t_rem, t)
        k = int(ks[j])
        return Plan(k, pl.vp_xy[k][None, :].copy(), float(dist[j]), float(risk[j]), bool(flyable[j]), False)

    def _straight_pick(self, ks, dist, risk, safe, flyable, row, xy, v, t_rem, t) -> int:
        """Index into ``ks`` of the straight-reroute target."""
        if safe.any():
            return int(np.flatnonzero(safe)[np.argmin(dist[safe])])
        return int(np.argmin(risk))


class HeuristicAgent(Algorithm1Agent):
    """The paper's Algorithm 1 as written: T_required = ρ_dest / v_xy against E/Ė with no margin; a reroute on
    P_H > 0.2 at a route waypoint or the destination; Dijkstra by distance from the nearest network node to
    every vertiport, keeping the shortest route whose accumulated P_H ≤ 0.2 (and that the energy can fly);
    else StraightReroute. Only the state-space information plus the network nodes (docs/results.md)."""

    kind = "heuristic"
    DEFAULTS: ClassVar[dict[str, Any]] = {"risk": "sum", "entry_nodes": 1, "energy_margin": 1.0,
                                          "trigger_distance": "dest", "speed": "tas", "detour": 0, "ahead": 0}


class HeuristicPlusAgent(Algorithm1Agent):
    """Our improved Algorithm 1: route risk as a loss-of-control probability under the simulator's β model,
    4 entry nodes, a 10 % energy margin on the route still to fly at the ground speed, risky edges hidden
    with a risk-weighted second pass, and a trigger on the legs ahead (module doc)."""

    kind = "heuristic-plus"
    DEFAULTS: ClassVar[dict[str, Any]] = {"risk": "loc", "entry_nodes": 4, "energy_margin": 1.1,
                                          "trigger_distance": "route", "speed": "ground", "detour": 1, "ahead": 1}


class HeuristicRiskAgent(HeuristicPlusAgent):
    """``heuristic-plus`` whose route choice also weighs ground risk (the paper's future work).

    Everything of ``heuristic-plus`` applies (its options and defaults); in addition the planner holds the
    population raster (public census information, like the corridor network; the same synthetic NYC raster
    or user raster as the simulator's ``ground_risk`` config) and the ballistic fall model of
    ``plugins.ballistic``. For every ≤100 m sample of every edge and both directions of flight it projects
    the impact point of a fall from the aircraft's altitude at a reference 50 m/s along the edge in still air
    (memoised per 100 m of altitude and half hour of the day: speed and wind move the impact by a few hundred
    metres, the population varies over kilometres), reads the people in that bin at that time of day and
    computes P_c. An edge then costs ``length · (1 + λ · mean P_c)`` (option ``lam``, λ = 1), under the same
    hazard and energy constraints; straight reroutes are weighed the same way (with the aircraft's own speed
    and the observed wind). When no vertiport is reachable with the remaining energy (not even without the
    margin), StraightReroute aims for the hazard-free vertiport whose expected *fall point* (where E runs out
    along the straight path) has the lowest P_c, instead of the nearest one. In T1–T4 the observation's P_c
    is 0 (no ground-risk plugin) but the planner still holds the raster, so its choices differ there too.
    """

    kind = "heuristic-risk"

    def _init_options(self, opts: dict) -> None:
        self.lam = float(opts.pop("lam", 1.0))
        self._pc_cache: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._ground = None

    def _ground_model(self):
        if self._ground is None:
            from plugins.ballistic import BallisticConfig
            from plugins.population import load_raster

            gr = self.config.ground_risk
            proj = self.context.scenario.projection
            raster = (_synthetic_raster(proj.lat0, proj.lon0) if gr.raster == "synthetic_nyc"
                      else load_raster(gr.raster, proj))
            self._ground = (raster, _ballistic_table(BallisticConfig()), gr.casualty_area_m2)
        return self._ground

    def p_casualty(self, x: np.ndarray, y: np.ndarray, alt: float, vx: np.ndarray, vy: np.ndarray, wx: float,
                   wy: float, hour: float) -> np.ndarray:
        """P_c of a fall from (x, y) at altitude ``alt`` with air velocity (vx, vy), in wind (wx, wy)."""
        from plugins.ballistic import casualty_probability

        raster, table, area = self._ground_model()
        ix, iy, _ = table.impact(x, y, alt, vx, vy, wx, wy)
        return casualty_probability(raster.people(ix, iy, hour), area, raster.bin_area_m2)[0]

    def _hour(self, t: float) -> float:
        return (self.config.traffic.window_start_h + t / 3600.0) % 24.0

    def _flight(self, row: np.ndarray) -> tuple[float, float, float, float]:
        return float(row[INDEX["altitude"]]), max(float(row[_TAS]), 20.0), float(row[_WE]), float(row[_WN])

    def _edge_extra(self, row: np.ndarray, xy: np.ndarray, t: float):
        # memoised per altitude (100 m) and half hour; the fall is taken at a reference airspeed in still air
        # (the impact moves by a few hundred metres with speed and wind, the population varies over km)
        key = (round(float(row[INDEX["altitude"]]) / 100.0), round(self._hour(t) * 2.0))
        hit = self._pc_cache.get(key)
        if hit is not None:
            return hit, key
        alt, hour, sp = key[0] * 100.0, key[1] / 2.0, REF_FALL_SPEED
        pl = self.planner
        d = pl.dir_b - pl.dir_a
        u = (d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None])[pl.samp_e]
        res = []
        for sgn in (1.0, -1.0):
            pc = self.p_casualty(pl.samp_xy[:, 0], pl.samp_xy[:, 1], alt, sgn * sp * u[:, 0], sgn * sp * u[:, 1],
                                 0.0, 0.0, hour)
            res.append(self.lam * pl.edge_values(pc) / np.maximum(pl.length, 1e-9))
        if len(self._pc_cache) > 256:
            self._pc_cache.clear()
        self._pc_cache[key] = (res[0], res[1])
        return (res[0], res[1]), key

    def _straight_pick(self, ks, dist, risk, safe, flyable, row, xy, v, t_rem, t) -> int:
        alt, sp, wx, wy = self._flight(row)
        hour = self._hour(t)
        vp = self.planner.vp_xy[ks]
        u = (vp - xy) / np.maximum(dist, 1e-9)[:, None]
        pool = safe if safe.any() else np.ones(len(ks), dtype=bool)
        sel = np.flatnonzero(pool & flyable)
        if len(sel):
            # the cheapest flyable one, ground risk along the straight path weighed as on the network
            pts, w, seg = sample_segments(np.repeat(xy[None, :], len(sel), axis=0), vp[sel])
            pc = self.p_casualty(pts[:, 0], pts[:, 1], alt, sp * u[sel, 0][seg], sp * u[sel, 1][seg], wx, wy, hour)
            mean = np.bincount(seg, weights=pc * w, minlength=len(sel)) / np.maximum(dist[sel], 1e-9)
            return int(sel[np.argmin(dist[sel] * (1.0 + self.lam * mean))])
        if not safe.any():
            return int(np.argmin(risk))
        # not reachable with the margin, but perhaps without it: the nearest such still may land
        bare = safe & (dist / max(v, 0.1) <= t_rem)
        if bare.any():
            return int(np.flatnonzero(bare)[np.argmin(dist[bare])])
        # nothing reachable: aim where the fall (energy out along the straight path) hurts fewest people
        sel = np.flatnonzero(safe)
        reach = np.minimum(max(v, 1.0) * t_rem, dist[sel])
        fall = xy[None, :] + u[sel] * reach[:, None]
        pc = self.p_casualty(fall[:, 0], fall[:, 1], alt, sp * u[sel, 0], sp * u[sel, 1], wx, wy, hour)
        order = np.lexsort((dist[sel], np.round(pc, 6)))  # lowest P_c, then nearest
        return int(sel[order[0]])


@lru_cache(maxsize=2)
def _synthetic_raster(lat0: float, lon0: float):
    from plugins.ground_risk import _synthetic

    return _synthetic(lat0, lon0)


@lru_cache(maxsize=2)
def _ballistic_table(config):
    from plugins.ballistic import BallisticTable

    return BallisticTable(config)


def _parse_options(spec: str | None) -> dict[str, str]:
    """``"risk=sum,p_floor=1e-4"`` -> {"risk": "sum", "p_floor": "1e-4"} (the kind string's checkpoint part)."""
    out: dict[str, str] = {}
    if not spec:
        return out
    for part in spec.split(","):
        part = part.strip()
        if not part:
            continue
        key, eq, val = part.partition("=")
        if not eq:
            raise ValueError(f"heuristic option {part!r} is not key=value")
        out[key.strip()] = val.strip()
    return out
