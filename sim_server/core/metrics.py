"""Per-flight metrics (paper §Metrics): collected as flights end, returned as columns or records."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .terminal import TERMINAL_STATES
from .vehicles import TYPE_NAMES

if TYPE_CHECKING:
    from .simulation import Simulation

COLUMNS = ("episode", "slot", "flight_row", "terminal", "t_spawn", "t_end", "reward", "actions", "p_casualty",
           "energy_end", "k_spawn", "k_end", "origin", "destination", "target", "vtype", "x_end", "y_end")


class FlightLog:
    """Finished flights of a simulation, in the order they ended (then by slot)."""

    def __init__(self) -> None:
        self._chunks: list[dict[str, np.ndarray]] = []
        self._tracks: list[np.ndarray] = []
        # chunks whose tracks are not cut out yet: (the simulation's track array, index of the chunk); a track
        # is cut from that array only when asked for (its rows up to the flight's end are never written again)
        self._untracked: list[tuple[np.ndarray, int]] = []
        self._count = 0

    def add(self, sim: Simulation, s: np.ndarray) -> None:
        st = sim.state
        chunk = {
            "episode": st.ep[s].copy(),
            "slot": s.copy(),
            "flight_row": st.flight[s].copy(),
            "terminal": st.terminal[s].astype(np.int64),
            "t_spawn": st.t_spawn[s].copy(),
            "t_end": st.t_end[s].copy(),
            "reward": st.reward_sum[s].copy(),
            "actions": st.n_actions[s].copy(),
            "p_casualty": st.p_casualty[s].copy(),
            "energy_end": st.energy[s].copy(),
            "k_spawn": st.k_spawn[s].copy(),
            "k_end": np.full(len(s), sim.k),
            "origin": st.origin[s].copy(),
            "destination": st.destination[s].copy(),
            "target": st.target[s].copy(),
            "vtype": st.vtype[s].copy(),
            "x_end": st.x[s].copy(),
            "y_end": st.y[s].copy(),
        }
        self._chunks.append(chunk)
        self._count += len(s)
        if sim.config.record_tracks and sim._track is not None:
            self._untracked.append((sim._track, len(self._chunks) - 1))

    def __len__(self) -> int:
        return self._count

    def columns(self, start: int = 0) -> dict[str, np.ndarray]:
        """All finished flights as columns (see :data:`COLUMNS`), or those from the ``start``-th on."""
        chunks = self._chunks
        if start:
            n = len(self)
            i = len(chunks)
            while i > 0 and n > start:  # walk back to the chunk holding flight `start`
                i -= 1
                n -= len(chunks[i]["slot"])
            chunks = chunks[i:]
            skip = start - n
        if not chunks:
            return {k: np.zeros(0) for k in COLUMNS}
        cols = {k: np.concatenate([c[k] for c in chunks]) for k in COLUMNS}
        return {k: v[skip:] for k, v in cols.items()} if start else cols

    def tracks(self) -> list[np.ndarray]:
        """Each finished flight's positions at every decision step it flew, then where it ended, (K, 2) float32
        [m]; in the order of the flights (empty without ``record_tracks``)."""
        for track, ci in self._untracked:
            c = self._chunks[ci]
            for slot, k0, k1, x, y in zip(c["slot"].tolist(), c["k_spawn"].tolist(), c["k_end"].tolist(),
                                          c["x_end"].tolist(), c["y_end"].tolist(), strict=True):
                end = np.array([[x, y]], dtype=np.float32)
                self._tracks.append(np.vstack([track[k0:k1, slot], end]))
        self._untracked.clear()
        return self._tracks


def flight_records(sim: Simulation, with_tracks: bool = False, start: int = 0) -> list[dict[str, Any]]:
    """Finished flights of ``sim`` as JSON-ready dicts (ids and names instead of indices), from the
    ``start``-th finished flight on (the server turns each step's new ones into events)."""
    cols = sim.log.columns(start)
    vids = sim.scenario.vertiport_ids
    out = []
    tracks = sim.log.tracks()[start:] if with_tracks else None
    proj = sim.scenario.projection
    for i in range(len(cols["slot"])):
        slot = int(cols["slot"][i])
        row = int(cols["flight_row"][i])
        leg = int(sim.flights.leg[row]) if row >= 0 else 0
        rec = {
            "episode": int(cols["episode"][i]),
            "aircraft": sim.acids[slot],
            "flight": f"{sim.acids[slot]}.{leg}",
            "type": TYPE_NAMES[int(cols["vtype"][i])],
            "origin": vids[int(cols["origin"][i])],
            "destination": vids[int(cols["destination"][i])],
            "terminal_vertiport": vids[int(cols["target"][i])],
            "terminal": TERMINAL_STATES[int(cols["terminal"][i])],
            "t_spawn_s": float(cols["t_spawn"][i]),
            "t_end_s": float(cols["t_end"][i]),
            "time_in_flight_s": float(cols["t_end"][i] - cols["t_spawn"][i]),
            "reward": float(cols["reward"][i]),
            "actions": int(cols["actions"][i]),
            "p_casualty": float(cols["p_casualty"][i]),
            "energy_end_kwh": float(cols["energy_end"][i]),
        }
        if tracks is not None and len(tracks[i]):
            lat, lon = proj.to_latlon(tracks[i][:, 0], tracks[i][:, 1])
            rec["track"] = np.round(np.stack([lat, lon], axis=1), 6).tolist()
        out.append(rec)
    return out
