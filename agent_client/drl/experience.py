"""Experience from the core for the learners: one :class:`Simulation` of several episodes stepped together.

Parameter sharing (docs/agents.md#sacd-a-and-d2mav-a): every flying aircraft of every episode is one row of the same
policy batch, and every aircraft's transition goes to the same learner. A transition of slot ``s`` at decision step t is

    (obs_t[s], a_t[s], r_t[s], obs_{t+1}[s], done[s], truncated[s])

for the slots flying at t. When the flight ends during the step:

* a real terminal state (a vertiport, loss of control, no-fly, out of energy) is ``done``: no bootstrap;
* ``window_end`` (the 3-h window closed on a flight still airborne) is a time limit, not an outcome of the
  MDP, so it is ``truncated``: the learner bootstraps from the flight's final observation
  (``Simulation.observe_slots``), as Pardo et al. (2018, "Time limits in reinforcement learning") advise.

A slot whose flight ended and whose next flight departed in the same step holds the new flight's state
after the step; its transition is always ``done`` with a zero next observation, so no value is ever
bootstrapped across two flights. When every episode's window is over the simulation is reset on freshly
drawn traffic days.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim_server.core.actions import UNSET
from sim_server.core.config import SimConfig
from sim_server.core.features import OBS_DIM, normalise
from sim_server.core.scenario import Scenario
from sim_server.core.simulation import EpisodeSpec, Simulation
from sim_server.core.terminal import REACHED_VERTIPORT, WINDOW_END


@dataclass
class StepBatch:
    """The transitions of one decision step, one row per aircraft that flew during it."""

    slots: np.ndarray  # (n,) int64 slot of each row
    obs: np.ndarray  # (n, 128) float32 normalised observation the action was chosen on
    actions: np.ndarray  # (n,) int64
    reward: np.ndarray  # (n,) float32
    next_obs: np.ndarray  # (n, 128) float32 normalised; the final observation when truncated, 0 when done
    done: np.ndarray  # (n,) bool: the flight reached a real terminal state (do not bootstrap)
    truncated: np.ndarray  # (n,) bool: the flight was cut by the window end (bootstrap from next_obs)
    terminal: np.ndarray  # (n,) int8 terminal code reached in the step, -1 = still flying

    @property
    def ended(self) -> np.ndarray:
        return self.done | self.truncated


class FleetStepper:
    """Steps ``n_episodes`` episodes of ``config`` on days drawn from ``days``; resets itself at window end.

    ``slots``/``obs`` are the aircraft that must act next (normalised observations); :meth:`step` takes one
    action per row of them. Finished flights' returns and terminal codes collect in :attr:`finished`.
    """

    def __init__(self, config: SimConfig, *, seed: int, days: Sequence[int], n_episodes: int,
                 rng: np.random.Generator, scenario: Scenario | None = None,
                 bootstrap_window_end: bool = True) -> None:
        if n_episodes < 1:
            raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
        if not len(days):
            raise ValueError("no training days to draw episodes from")
        self.config = config
        self.seed = int(seed)
        self.days = np.asarray(days, dtype=np.int64)
        self.n_episodes = n_episodes
        self.rng = rng
        self.bootstrap_window_end = bootstrap_window_end
        self.sim = Simulation(config, scenario, self._draw_episodes())
        self.n_slots = self.sim.state.n
        self._ret = np.zeros(self.n_slots)
        self.finished_returns: list[float] = []
        self.finished_terminals: list[int] = []
        self.episodes_done = 0
        self._refresh()

    def _draw_episodes(self) -> list[EpisodeSpec]:
        replace = len(self.days) < self.n_episodes
        days = self.rng.choice(self.days, size=self.n_episodes, replace=replace)
        return [EpisodeSpec(seed=self.seed, day=int(d)) for d in days]

    def _refresh(self) -> None:
        self.slots = self.sim.active_slots
        self.obs = normalise(self.sim.observe()[self.slots])

    def step(self, actions: np.ndarray) -> StepBatch:
        """Apply one action per row of :attr:`slots` and return the step's transitions."""
        sim = self.sim
        slots, obs = self.slots, self.obs
        actions = np.asarray(actions, dtype=np.int64).reshape(-1)
        if actions.shape != slots.shape:
            raise ValueError(f"expected {len(slots)} actions, got {actions.shape[0]}")
        full = np.full(sim.state.n, UNSET, dtype=np.int64)
        full[slots] = actions
        res = sim.step(full)
        term = res.terminal[slots]
        ended = term >= 0
        truncated = ended & (term == WINDOW_END) & ~res.spawned[slots] & self.bootstrap_window_end
        done = ended & ~truncated
        next_raw = sim.observe()[slots]  # fancy indexing copies: the cache is not touched
        if truncated.any():
            next_raw[truncated] = sim.observe_slots(slots[truncated])
        next_raw[done] = 0.0  # never bootstrapped; and after a same-step departure it is the next flight's
        reward = res.reward[slots]
        self._ret[slots] += reward
        if ended.any():
            e = slots[ended]
            self.finished_returns.extend(self._ret[e].tolist())
            self.finished_terminals.extend(term[ended].tolist())
            self._ret[e] = 0.0
        if sim.done.all():
            self.episodes_done += self.n_episodes
            sim.reset(self._draw_episodes())
            self._ret[:] = 0.0
        self._refresh()
        return StepBatch(slots=slots, obs=obs, actions=actions, reward=reward.astype(np.float32),
                         next_obs=normalise(next_raw) if len(slots) else np.zeros((0, OBS_DIM), np.float32),
                         done=done, truncated=truncated, terminal=term)

    def drain_flights(self) -> tuple[np.ndarray, np.ndarray]:
        """Returns and terminal codes of the flights finished since the last call."""
        r = np.asarray(self.finished_returns, dtype=np.float64)
        t = np.asarray(self.finished_terminals, dtype=np.int64)
        self.finished_returns.clear()
        self.finished_terminals.clear()
        return r, t


def reached_fraction(terminals: np.ndarray) -> float:
    """Fraction of flights (terminal codes) that reached a vertiport; NaN when there are none."""
    return float(np.isin(terminals, REACHED_VERTIPORT).mean()) if len(terminals) else float("nan")
