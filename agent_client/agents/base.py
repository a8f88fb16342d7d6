"""The agent interface: ownship observations of the aircraft an agent controls in, actions out, batched.

One :class:`Agent` object serves every aircraft it controls (one *instance* per aircraft in the MDP's
sense: per-aircraft memory is keyed by aircraft id and cleared by :meth:`Agent.on_spawn`). The agent host
(over zenoh), the evaluation harness and the Gym adapter's background traffic all drive agents through
this interface only.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_server.core.actions import NO_ACTION, Reroute
from sim_server.core.scenario import Scenario


@dataclass
class ObservationBatch:
    """What an agent sees at one decision step, for ``n`` aircraft.

    ``obs`` is the raw observation vector (``sim_server.core.features``, docs/model.md#12-observation); ``xy`` the
    ownship position in the scenario's local plane [m] (from the published lat/lon); ``flights`` the flight ids (a new
    flight id on an aircraft id means a new flight).
    """

    step: int
    t: float
    ids: list[str]
    flights: list[str]
    obs: np.ndarray  # (n, D) float32, raw; D = 128 on nyc, 41 + 3 per vertiport of the scenario
    xy: np.ndarray  # (n, 2) [m]
    destination: np.ndarray  # (n,) vertiport index of the planned destination
    origin: np.ndarray  # (n,) vertiport index of departure
    target: np.ndarray  # (n,) vertiport index currently flown to


@dataclass
class AgentOutput:
    """Actions for the aircraft of a batch: ``actions[i]`` in 0..6, and optional reroutes by batch index."""

    actions: np.ndarray
    reroutes: dict[int, Reroute] = field(default_factory=dict)


@dataclass(frozen=True)
class AgentContext:
    """What an agent may know besides its observations: the scenario (vertiports, corridor network)."""

    scenario: Scenario
    task: str = "T3"


class Agent(ABC):
    """Base class of CM agents. Subclasses set ``kind`` and implement :meth:`act`."""

    kind: str = "agent"

    def __init__(self, context: AgentContext, checkpoint: str | None = None) -> None:
        self.context = context
        self.checkpoint = checkpoint

    def reset(self) -> None:
        """Forget everything (a new episode)."""

    def on_spawn(self, ids: Sequence[str]) -> None:
        """New flights started on these aircraft: clear their per-aircraft memory."""

    @abstractmethod
    def act(self, batch: ObservationBatch) -> AgentOutput:
        """One action per aircraft of ``batch``."""


class NominalAgent(Agent):
    """Unequipped: never acts, the aircraft flies its plan."""

    kind = "nominal"

    def act(self, batch: ObservationBatch) -> AgentOutput:
        return AgentOutput(actions=np.full(len(batch.ids), NO_ACTION, dtype=np.int64))
