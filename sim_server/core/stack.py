"""The BlueSky-like text stack of the core: aircraft and simulation commands, plus the plugins' commands.

``execute(sim, "HDG AC001,270")`` returns a :class:`StackResult`; an unknown or malformed command
returns ``ok=False`` with a reason and changes nothing — it never raises. Commands act on episode 0 of
a batch. Arguments are separated by commas and/or spaces; units are BlueSky's (kt, ft, deg).
Simulation-flow commands (HOLD, OP, FF, IC) set ``sim.control`` for the shell that runs the clock.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import StackError
from .geo import FT_TO_M, KTS_TO_MPS
from .state import MODE_HEADING, MODE_ROUTE
from .vehicles import ACCEL_MPS2, TURN_RATE_DEG_S, TYPE_NAMES, VMAX_MPS, VMIN_MPS


@dataclass(frozen=True)
class StackResult:
    ok: bool
    message: str


def _split(line: str) -> tuple[str, list[str]]:
    parts = [p for p in re.split(r"[,\s]+", line.strip()) if p]
    if not parts:
        raise StackError("empty command")
    return parts[0].upper(), parts[1:]


def _num(value: str, what: str) -> float:
    try:
        v = float(value)
    except ValueError:
        raise StackError(f"{what} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise StackError(f"{what} must be finite, got {value!r}")
    return v


def _latlon(lat: str, lon: str) -> tuple[float, float]:
    la, lo = _num(lat, "lat"), _num(lon, "lon")
    if not (-90 <= la <= 90 and -180 <= lo <= 180):
        raise StackError(f"lat/lon out of range: {la}, {lo}")
    return la, lo


def _flying(sim, acid: str) -> int:
    try:
        s = sim.slot_of(acid)
    except KeyError:
        raise StackError(f"unknown aircraft {acid!r}") from None
    if not sim.state.active[s]:
        raise StackError(f"aircraft {acid} is not flying")
    return s


def _need(args: list[str], n: int, usage: str) -> None:
    if len(args) < n:
        raise StackError(f"usage: {usage}")


def _cre(sim, args):
    usage = "CRE acid,type,lat,lon,hdg[deg],alt[ft],spd[kt]"
    _need(args, 7, usage)
    acid = args[0]
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", acid):
        raise StackError(f"bad aircraft id {acid!r}")
    try:
        sim.slot_of(acid)
        raise StackError(f"aircraft {acid} already exists")
    except KeyError:
        pass
    vt = args[1].upper()
    if vt not in TYPE_NAMES:
        raise StackError(f"unknown type {args[1]!r}; types: {', '.join(TYPE_NAMES)}")
    vtype = TYPE_NAMES.index(vt)
    lat, lon = _latlon(args[2], args[3])
    hdg = _num(args[4], "hdg") % 360.0
    alt = _num(args[5], "alt") * FT_TO_M
    spd = _num(args[6], "spd") * KTS_TO_MPS
    if alt < 0 or spd < 0:
        raise StackError("alt and spd must be >= 0")
    x, y = sim.scenario.projection.to_xy(lat, lon)
    s = int(sim.state.grow(1)[0])
    sim.acids.append(acid)
    st = sim.state
    st.ep[s] = 0
    d = np.hypot(sim.vp_xy[:, 0] - x, sim.vp_xy[:, 1] - y)
    near = int(d.argmin())
    st.active[s] = True
    st.x[s], st.y[s], st.alt[s] = float(x), float(y), alt
    sim.set_heading(s, hdg)
    sim.set_heading_cmd(s, hdg)
    st.tas[s] = st.tas_cmd[s] = st.tas_cruise[s] = min(max(spd, VMIN_MPS[vtype]), VMAX_MPS[vtype])
    st.vtype[s], st.vmax[s], st.vmin[s] = vtype, VMAX_MPS[vtype], VMIN_MPS[vtype]
    st.turn_rate[s], st.accel_max[s] = TURN_RATE_DEG_S[vtype], ACCEL_MPS2[vtype]
    st.energy[s] = sim.config.energy.initial_kwh[1]
    st.power[s] = sim.config.energy.base_power_kw
    st.mode[s] = MODE_HEADING
    st.origin[s] = st.destination[s] = near
    sim.set_target(s, near)
    sim.set_turn_limits(np.array([s]))
    st.route_xy[s, 0] = sim.vp_xy[near]
    st.route_n[s] = 1
    sim.route_changed(np.array([s]))
    st.t_spawn[s] = sim.t
    st.k_spawn[s] = sim.k
    sim.invalidate_observation()
    sim.aircraft_created(np.array([s]))  # its first track point is where it was created
    return f"{acid} created"


def _del(sim, args):
    _need(args, 1, "DEL acid")
    s = _flying(sim, args[0])
    st = sim.state
    st.active[s] = False
    st.flight[s] = -1
    st.next_flight[s] = -1
    sim.invalidate_observation()
    return f"{args[0]} deleted (no flight record)"


def _hdg(sim, args):
    _need(args, 2, "HDG acid,hdg[deg]")
    s = _flying(sim, args[0])
    h = _num(args[1], "hdg") % 360.0
    st = sim.state
    st.mode[s] = MODE_HEADING
    st.turn_cmd[s] = 0.0
    sim.set_heading_cmd(s, h)
    return f"{args[0]} heading {h:.0f}"


def _spd(sim, args):
    _need(args, 2, "SPD acid,spd[kt]")
    s = _flying(sim, args[0])
    v = _num(args[1], "spd") * KTS_TO_MPS
    st = sim.state
    st.tas_cmd[s] = st.tas_cruise[s] = min(max(v, st.vmin[s]), st.vmax[s])
    return f"{args[0]} speed {st.tas_cmd[s] / KTS_TO_MPS:.0f} kt"


def _route_to(sim, s: int, vp: int) -> np.ndarray:
    import networkx as nx

    st = sim.state
    sc = sim.scenario
    node = sc.nearest_node(float(st.x[s]), float(st.y[s]))
    path = nx.shortest_path(sc.graph, sc.node_ids[node], sc.vertiport_ids[vp], weight="length")
    return sc.node_xy[[sc.node_ids.index(n) for n in path]]


def _dest(sim, args):
    _need(args, 2, "DEST acid,vertiport")
    s = _flying(sim, args[0])
    try:
        vp = sim.vertiport_index(args[1])
    except KeyError as e:
        raise StackError(str(e)) from None
    pts = _route_to(sim, s, vp)
    _install(sim, s, pts, vp)
    return f"{args[0]} destination {args[1]} ({len(pts)} waypoints)"


def _install(sim, s: int, pts: np.ndarray, vp: int) -> None:
    st = sim.state
    if len(pts) > st.route_capacity:
        raise StackError(f"route of {len(pts)} waypoints exceeds capacity {st.route_capacity}")
    sim.set_route(s, pts)
    sim.set_target(s, vp)
    st.mode[s] = MODE_ROUTE
    sim.invalidate_observation()


def _addwpt(sim, args):
    _need(args, 2, "ADDWPT acid,(lat,lon | node)")
    s = _flying(sim, args[0])
    sc = sim.scenario
    if len(args) >= 3:
        lat, lon = _latlon(args[1], args[2])
        x, y = sc.projection.to_xy(lat, lon)
        p = np.array([float(x), float(y)])
    elif args[1] in sc.node_ids:
        p = sc.node_xy[sc.node_ids.index(args[1])]
    else:
        raise StackError(f"unknown node {args[1]!r} (give lat,lon or a network node id)")
    st = sim.state
    n, i = int(st.route_n[s]), int(st.route_i[s])
    rest = st.route_xy[s, i:n].copy()
    # before the final vertiport if the route ends at one, else at the end
    ends_at_vp = len(rest) and np.hypot(*(rest[-1] - sim.vp_xy[st.target[s]])) < 1.0
    pts = np.vstack([rest[:-1], p, rest[-1:]]) if ends_at_vp else np.vstack([rest, p])
    _install(sim, s, pts, int(st.target[s]))
    return f"{args[0]} waypoint added ({len(pts)} on route)"


def _hold(sim, args):
    sim.control["hold"] = True
    return "simulation held"


def _op(sim, args):
    sim.control["hold"] = False
    sim.control.pop("ff", None)
    return "simulation running"


def _ff(sim, args):
    secs = _num(args[0], "FF seconds") if args else float("inf")
    if secs <= 0:
        raise StackError("FF seconds must be > 0")
    sim.control["hold"] = False
    sim.control["ff"] = secs
    return f"fast-forward {secs:g} s"


def _dt(sim, args):
    _need(args, 1, "DT dt[s]")
    dt = _num(args[0], "dt")
    ratio = sim.config.decision_dt_s / dt if dt > 0 else 0
    if dt <= 0 or abs(ratio - round(ratio)) > 1e-9:
        raise StackError(f"DT must divide the decision interval {sim.config.decision_dt_s} s")
    sim.config = dataclasses.replace(sim.config, dt_s=dt)
    sim.set_turn_limits(np.arange(sim.state.n))
    return f"physics step {dt:g} s"


def _reset(sim, args):
    e = sim.episodes[0]
    seed = _num(args[0], "seed") if args else e.seed
    day = _num(args[1], "day") if len(args) > 1 else e.day
    if seed < 0 or day < 0 or seed != int(seed) or day != int(day):
        raise StackError(f"RESET: seed and day must be non-negative integers, got {seed:g}, {day:g}")
    seed, day = int(seed), int(day)
    # the same EpisodeSpec with a new seed and day (replace: the stack does not import the simulation)
    sim.reset([dataclasses.replace(e, seed=seed, day=day)] + list(sim.episodes[1:]))
    return f"reset: seed {seed}, day {day}"


def _ic(sim, args):
    _need(args, 1, "IC scenario")
    sim.control["ic"] = args[0]
    return f"IC {args[0]} requested"


BUILTIN: dict[str, tuple[str, Callable, str]] = {
    "CRE": ("CRE acid,type,lat,lon,hdg[deg],alt[ft],spd[kt]", _cre, "Create an aircraft (flies its heading)"),
    "DEL": ("DEL acid", _del, "Delete an aircraft"),
    "HDG": ("HDG acid,hdg[deg]", _hdg, "Fly a heading"),
    "SPD": ("SPD acid,spd[kt]", _spd, "Set the commanded true airspeed"),
    "DEST": ("DEST acid,vertiport", _dest, "Fly the corridor network to a vertiport"),
    "ADDWPT": ("ADDWPT acid,(lat,lon | node)", _addwpt, "Add a waypoint to the route"),
    "HOLD": ("HOLD", _hold, "Pause the simulation"),
    "OP": ("OP", _op, "Run the simulation"),
    "FF": ("FF [seconds]", _ff, "Fast-forward"),
    "DT": ("DT dt[s]", _dt, "Set the physics step"),
    "RESET": ("RESET [seed [day]]", _reset, "Restart the episode"),
    "IC": ("IC scenario", _ic, "Load a scenario (handled by the server)"),
}


def commands(sim) -> dict[str, tuple[str, Callable, str]]:
    return {**BUILTIN, **sim.commands}


def execute(sim, line: str) -> StackResult:
    """Run ``line``; errors come back as ``StackResult(False, reason)``."""
    try:
        name, args = _split(line)
        table = commands(sim)
        if name == "HELP":
            return StackResult(True, "\n".join(f"{u}: {h}" for u, _, h in table.values()))
        if name not in table:
            raise StackError(f"unknown command {name!r}; try HELP")
        usage, fn, _ = table[name]
        try:
            return StackResult(True, str(fn(sim, args)))
        except (IndexError, ValueError, KeyError) as e:
            if isinstance(e, StackError):
                raise
            raise StackError(f"{name}: {e}; usage: {usage}") from None
    except StackError as e:
        return StackResult(False, str(e))
    except Exception as e:  # the stack is a user boundary: report, never crash the caller
        return StackResult(False, f"internal error in {line.split()[0] if line.split() else line!r}: {e!r}")
