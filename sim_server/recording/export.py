"""Exports of a recording (docs/recording.md#exports): per-aircraft CSV, GeoJSON tracks, BlueSky ``.scn`` scenario.

- **CSV**: one row per aircraft per recorded step: ``step, t, acid, flight, lat, lon, alt, heading, tas,
  energy, p_casualty, mode`` (then ``gs, energy_rate, type, origin, destination, target, owner,
  episode``). Units: deg, m, deg, m/s, kWh, 1.
- **GeoJSON**: a FeatureCollection with one ``LineString`` ([lon, lat, alt m]) per flight and its
  properties: ``aircraft, flight, type, terminal, terminal_vertiport, reward, p_casualty, origin,
  destination, t_spawn_s, t_end_s, time_in_flight_s, actions, host, agent, episode`` (``terminal`` null
  for a flight still airborne when the recording ends).
- **BlueSky scenario**: ``HH:MM:SS.hh>CMD`` lines — ``CRE acid,type,lat,lon,hdg,alt,spd`` when a flight
  first appears, its route as ``ADDWPT`` + ``DEST``, ``HDG`` while an agent steers it off the route,
  ``LNAV acid,ON`` when it rejoins a route, ``DELRTE`` + new ``ADDWPT``/``DEST`` on a reroute, and
  ``DEL`` when it ends. Episodes after the first are shifted in time so they follow each other.
"""

from __future__ import annotations

import csv
import io
import json
import math
from typing import Any

from protocol.codec import decode
from protocol.messages import Event, Frame
from protocol.validation import ProtocolError

from .flights import episodes
from .reader import Recording

CSV_COLUMNS = ("step", "t", "acid", "flight", "lat", "lon", "alt", "heading", "tas", "energy", "p_casualty", "mode",
               "gs", "energy_rate", "type", "origin", "destination", "target", "owner", "episode")

BLUESKY_TYPE = "EC35"
"""BlueSky aircraft type used for every UAM type: the Eurocopter EC135 of BlueSky's OpenAP rotorcraft set
(BlueSky has no eVTOL model; its speed envelope, ~140 kt, caps the fastest UAM types)."""

FT_PER_M = 1.0 / 0.3048
KT_PER_MPS = 1.0 / 0.514444


# ---------------------------------------------------------------------------------------------- CSV


def to_csv(rec: Recording) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    ep = -1
    for m in rec.messages:
        if m.kind not in ("frame", "events"):
            continue
        try:
            msg = decode(m.payload)
        except ProtocolError:
            continue
        if isinstance(msg, Event):
            if msg.kind == "reset":
                ep += 1
            continue
        if not isinstance(msg, Frame):
            continue
        owners = msg.owners
        for i, acid in enumerate(msg.acids):
            w.writerow([
                msg.step, _g(msg.t), acid, msg.flights[i], _g(msg.lat[i], 11), _g(msg.lon[i], 11), _g(msg.alt_m[i], 6),
                _g(msg.heading_deg[i], 6), _g(msg.tas_mps[i], 6), _g(msg.energy_kwh[i], 10), _g(msg.p_casualty[i], 9),
                msg.modes[i], _g(msg.gs_mps[i], 6), _g(msg.energy_rate_kw[i], 6), msg.types[i], msg.origins[i],
                msg.destinations[i], msg.targets[i], (owners[i] if owners is not None else ""), max(ep, 0),
            ])
    return buf.getvalue()


def _g(x: Any, digits: int = 10) -> str:
    return f"{float(x):.{digits}g}"


# ---------------------------------------------------------------------------------------------- GeoJSON


def to_geojson(rec: Recording) -> dict[str, Any]:
    feats = []
    for ep in episodes(rec):
        for f in ep.flights.values():
            tr = f.track
            coords = [[round(lo, 7), round(la, 7), round(al, 2)] for la, lo, al in zip(tr.lat, tr.lon, tr.alt,
                                                                                        strict=True)]
            if f.end_lat is not None and f.end_lon is not None:
                alt = coords[-1][2] if coords else 0.0
                end = [round(f.end_lon, 7), round(f.end_lat, 7), alt]
                if not coords or coords[-1][:2] != end[:2]:
                    coords.append(end)
            if not coords:
                continue
            if len(coords) == 1:  # a LineString needs two positions
                coords.append(list(coords[0]))
            r = f.record()
            props = {
                "aircraft": f.aircraft, "flight": f.flight, "type": f.type, "terminal": f.terminal,
                "terminal_vertiport": f.terminal_vertiport,
                "reward": _num(f.reward), "p_casualty": _num(f.p_casualty),
                "origin": f.origin, "destination": f.destination,
                "t_spawn_s": _num(r["t_spawn_s"]), "t_end_s": _num(f.t_end_s),
                "time_in_flight_s": _num(r["time_in_flight_s"]),
                "actions": f.actions, "host": f.host or None, "agent": f.agent, "episode": f.episode,
            }
            feats.append({"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
                          "properties": props})
    return {"type": "FeatureCollection", "features": feats}


def _num(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


# ---------------------------------------------------------------------------------------------- BlueSky


def _ts(t: float) -> str:
    cs = int(round(max(t, 0.0) * 100))
    h, rem = divmod(cs, 360000)
    mi, rem = divmod(rem, 6000)
    s, c = divmod(rem, 100)
    return f"{h:02d}:{mi:02d}:{s:02d}.{c:02d}"


def _ll(lat: float, lon: float) -> str:
    return f"{lat:.6f},{lon:.6f}"


def to_scn(rec: Recording) -> str:
    lines = [
        "# BlueSky scenario exported from an aamcm recording (aamcm export --to scn)",
        f"# source: {rec.path.name}" + ("" if rec.complete else " (truncated recording)"),
        f"# aircraft types: UAM-A, UAM-B, UAM-C, UAM-D -> {BLUESKY_TYPE} (Eurocopter EC135, BlueSky's OpenAP",
        "#   rotorcraft; BlueSky has no eVTOL model). Altitudes in ft (aamcm: m above ground), speeds in kt",
        "#   (aamcm TAS; BlueSky reads CAS, nearly equal at these altitudes). Headings true [deg].",
        "# HDG: an agent steering off the route; LNAV ON: back on a route; DELRTE + ADDWPT/DEST: a reroute.",
    ]
    events: list[tuple[float, int, str]] = []  # (time, order, command)
    offset = 0.0
    seq = 0
    for ep in episodes(rec, routes=True):
        end_t = ep.last_t
        if ep.index > 0:
            lines.append(f"# episode {ep.index} starts at {_ts(offset)} (seed {ep.reset.get('seed')}, "
                         f"day {ep.reset.get('day')})")
        for f in ep.flights.values():
            tr = f.track
            if not len(tr):
                continue
            acid = f.aircraft
            t0 = offset + tr.t[0]
            alt_ft = tr.alt[0] * FT_PER_M
            spd_kt = tr.tas[0] * KT_PER_MPS
            cmds = [(t0, f"CRE {acid},{BLUESKY_TYPE},{_ll(tr.lat[0], tr.lon[0])},{tr.heading[0]:.1f},"
                         f"{alt_ft:.0f},{spd_kt:.0f}")]
            cmds += [(t0, c) for c in _route_cmds(acid, tr.route[0] if tr.route else [])]
            mode, target, hdg_cmd = tr.mode[0], tr.target[0], None
            if mode == "heading":
                hdg_cmd = tr.heading[0]
                cmds.append((t0, f"HDG {acid},{hdg_cmd:.1f}"))
            for j in range(1, len(tr)):
                t = offset + tr.t[j]
                m, tgt = tr.mode[j], tr.target[j]
                if tgt != target and m != "heading":  # rerouted: new route
                    cmds.append((t, f"DELRTE {acid}"))
                    cmds += [(t, c) for c in _route_cmds(acid, tr.route[j] if tr.route else [])]
                    cmds.append((t, f"LNAV {acid},ON"))
                    hdg_cmd = None
                elif m != "heading" and mode == "heading":
                    cmds.append((t, f"LNAV {acid},ON"))
                    hdg_cmd = None
                if m == "heading":
                    # the heading the agent steers to over the next step (the one it reached by then)
                    nxt = tr.heading[j + 1] if j + 1 < len(tr) and tr.mode[j + 1] == "heading" else tr.heading[j]
                    if hdg_cmd is None or abs(((nxt - hdg_cmd + 180.0) % 360.0) - 180.0) >= 0.5:
                        hdg_cmd = nxt
                        cmds.append((t, f"HDG {acid},{hdg_cmd % 360.0:.1f}"))
                mode, target = m, tgt
            t_end = max(offset + (f.t_end_s if f.t_end_s is not None else tr.t[-1]), t0 + 0.01)
            end_note = f"  # {f.flight}: {f.terminal or 'airborne at the end of the recording'}"
            cmds.append((t_end, f"DEL {acid}{end_note}"))
            for t, c in cmds:
                events.append((t, seq, c))
                seq += 1
        offset += end_t + 60.0
    # a DEL before the next CRE of the same aircraft when both fall on the same time stamp
    events.sort(key=lambda e: (e[0], 0 if e[2].startswith("DEL ") else 1, e[1]))
    lines += [f"{_ts(t)}>{c}" for t, _, c in events]
    return "\n".join(lines) + "\n"


def _route_cmds(acid: str, route: list[tuple[float, float]]) -> list[str]:
    if not route:
        return []
    out = [f"ADDWPT {acid} {_ll(la, lo)}" for la, lo in route[:-1]]
    la, lo = route[-1]
    out.append(f"DEST {acid} {_ll(la, lo)}")
    return out


def export(rec: Recording, to: str) -> str:
    """The export ``to`` (``csv`` | ``geojson`` | ``scn``) of ``rec`` as text."""
    if to == "csv":
        return to_csv(rec)
    if to == "geojson":
        return json.dumps(to_geojson(rec), indent=None, separators=(",", ":")) + "\n"
    if to == "scn":
        return to_scn(rec)
    raise ValueError(f"unknown export format {to!r}; use csv, geojson or scn")


EXTENSIONS = {"csv": ".csv", "geojson": ".geojson", "scn": ".scn"}
