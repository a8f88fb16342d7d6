"""Wire messages <-> the agent interface: what an agent host does with frames and states, mirroring
:mod:`agent_client.local` (which does the same from the core's arrays), so that both give the same actions.

Positions come from the published lat/lon through the scenario's projection (metre-level identical to the
core's: the round trip through WGS84 costs about 1e-8 m); vertiport ids become indices of the scenario.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import repeat

import numpy as np

from protocol import Action, Frame, OwnshipState, ProtocolError
from sim_server.core.scenario import Scenario
from sim_server.frames import wire_reroute

from .agents.base import AgentOutput, ObservationBatch


def _vp_index(scenario: Scenario, ids: Sequence[str]) -> np.ndarray:
    idx = scenario.vertiport_index
    try:
        return np.fromiter(map(idx.__getitem__, ids), dtype=np.int64, count=len(ids))
    except KeyError as e:
        raise ProtocolError("out_of_range", f"vertiport {e.args[0]!r} is not in scenario {scenario.name!r}") from None


class WireObservationBatch(ObservationBatch):
    """An :class:`ObservationBatch` whose ``xy`` is projected from lat/lon on first use (most agents never
    read it, and the projection is the costliest part of turning a frame into a batch)."""

    def __init__(self, *, lat: np.ndarray, lon: np.ndarray, scenario: Scenario, **fields) -> None:
        self._lat, self._lon, self._scenario, self._xy = lat, lon, scenario, None
        for k, v in fields.items():
            setattr(self, k, v)

    @property
    def xy(self) -> np.ndarray:  # type: ignore[override]
        if self._xy is None:
            n = len(self._lat)
            x, y = self._scenario.projection.to_xy(self._lat, self._lon)
            self._xy = np.stack([np.atleast_1d(x), np.atleast_1d(y)], axis=1).reshape(n, 2)
        return self._xy

    @xy.setter
    def xy(self, value: np.ndarray) -> None:
        self._xy = value


def batch_from_frame(frame: Frame, rows: Sequence[int], scenario: Scenario) -> ObservationBatch:
    """The observation batch of rows ``rows`` of ``frame`` (in that order)."""
    r = np.asarray(rows, dtype=np.int64)
    if len(r) == len(frame.acids) and (len(r) == 0 or (r[0] == 0 and (np.diff(r) == 1).all())):
        pick = _whole  # every row, in order (one host flies them all): the columns themselves
    else:
        def pick(col: list[str]) -> list[str]:
            return list(map(col.__getitem__, rows))
    return WireObservationBatch(
        lat=frame.lat[r],
        lon=frame.lon[r],
        scenario=scenario,
        step=frame.step,
        t=frame.t,
        ids=pick(frame.acids),
        flights=pick(frame.flights),
        obs=np.asarray(frame.obs[r]),
        destination=_vp_index(scenario, pick(frame.destinations)),
        origin=_vp_index(scenario, pick(frame.origins)),
        target=_vp_index(scenario, pick(frame.targets)),
    )


def _whole(col: list[str]) -> list[str]:
    return list(col)


def batch_from_states(states: Sequence[OwnshipState], scenario: Scenario) -> ObservationBatch:
    """The observation batch of per-aircraft states of one step."""
    idx = scenario.vertiport_index
    try:
        vps = np.array([[idx[s.destination], idx[s.origin], idx[s.target]] for s in states], dtype=np.int64)
    except KeyError as e:
        raise ProtocolError("out_of_range", f"vertiport {e.args[0]!r} is not in scenario {scenario.name!r}") from None
    vps = vps.reshape(len(states), 3)
    if len(states) == 1:
        obs = np.asarray(states[0].obs, dtype=np.float32)[None, :]
    else:
        obs = np.stack([np.asarray(s.obs, dtype=np.float32) for s in states]) if states else np.zeros((0, 128),
                                                                                                      np.float32)
    return WireObservationBatch(
        lat=np.array([s.lat for s in states], dtype=np.float64),
        lon=np.array([s.lon for s in states], dtype=np.float64),
        scenario=scenario,
        step=states[0].step if states else 0,
        t=states[0].t if states else 0.0,
        ids=[s.acid for s in states],
        flights=[s.flight for s in states],
        obs=obs,
        destination=vps[:, 0],
        origin=vps[:, 1],
        target=vps[:, 2],
    )


def output_actions(out: AgentOutput, batch: ObservationBatch, host: str, scenario: Scenario) -> list[Action]:
    """An agent's output for ``batch`` as wire actions (one per aircraft, stamped with the batch's step)."""
    a = np.asarray(out.actions)
    if a.shape != (len(batch.ids),):
        raise ValueError(f"agent returned {a.shape} actions for {len(batch.ids)} aircraft")
    k, t = batch.step, batch.t
    vals = np.where(a >= 0, a, None).tolist() if a.dtype.kind in "iu" else [
        int(v) if v is not None and v >= 0 else None for v in a.tolist()]
    res = list(map(Action, batch.ids, repeat(k), vals, repeat(None), repeat(host), repeat(t)))
    for i, r in out.reroutes.items():
        res[int(i)].reroute = wire_reroute(scenario, r)
    return res
