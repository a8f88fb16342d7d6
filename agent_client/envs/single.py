"""The single-aircraft env: one ownship learns while a background agent flies the rest of the traffic."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from sim_server.core.actions import NO_ACTION
from sim_server.core.config import SimConfig
from sim_server.core.scenario import Scenario
from sim_server.core.simulation import REWARD_TERMS
from sim_server.core.terminal import WINDOW_END

from ..agents import AgentContext, ObservationBatch, make_agent
from ._common import (
    action_space,
    check_action,
    check_days,
    fast_normalise,
    fill_doc,
    observation_space,
    pick_day,
    terminal_name,
)
from .backend import Backend, Frame
from .errors import EnvError
from .parallel import make_backend, skip_idle
from .render import RENDER_FPS, RENDER_MODES, TrafficView, check_render_mode

_DOC = """Single-aircraft contingency management (Gymnasium ``Env``): one ownship flight is learned.

    ## Description

    The traffic of one window of a traffic day flies over the scenario's corridor network; the first
    flight to depart after ``reset`` is the *ownship*, controlled through ``step``, and every other
    aircraft is flown by the ``background`` agent (``"nominal"``: the plan, untouched; or any
    registered kind, e.g. ``"heuristic"``). The episode is the ownship's flight: it ends with the
    flight's terminal state. Registered as ``aamcm/CM-T1-v0`` .. ``aamcm/CM-T5-v0`` (one per
    curriculum task) when ``agent_client`` is imported.

    ## Action Space

    ``Discrete(7)``:

    {action_table}

    ## Observation Space

    ``Box(-10, 10, (128,), float32)``: the ownship vector s_t = O_t ‖ V_t ‖ h_t of docs/model.md#12-observation,
    normalised as raw / scale and clipped to [-10, 10] (``normalise=False``: raw, unbounded).

    {observation_table}

    ## Rewards

    The ownship's per-step reward, the sum of the paper's terms {reward_terms} (docs/model.md#11-reward), those of
    the task switched on; ``info["reward_terms"]`` gives them by name.

    ## Starting State

    ``reset(seed)`` draws a traffic day from the env's RNG (among ``days`` days when given) or takes
    ``options={"day": d}``, then advances the traffic until the first departure; that flight (lowest
    aircraft number among simultaneous departures) is the ownship. ``info["flight"]`` is its id.

    ## Episode End

    The ownship's flight ends in one terminal state ({terminal_states}), named by
    ``info["terminal"]``. ``window_end`` (still airborne when the window closes) is a *truncation*;
    every other state a *termination*. There is no other time limit.

    ## Arguments

    ```python
    import gymnasium as gym
    import agent_client  # registers the ids
    env = gym.make("aamcm/CM-T3-v0", background="heuristic", overrides={"traffic.fleet_size": 20})
    ```

    * ``task``: curriculum task ``"T1"`` .. ``"T5"`` (default ``"T3"``).
    * ``background``: agent kind for every other aircraft (default ``"nominal"``).
    * ``backend``: ``"local"`` (the core in-process), ``"remote"`` (a running ``aamcm sim --mode lockstep``,
      with ``connect`` and ``sim_id``; the background agent runs here and its actions travel with the
      ownship's) or a :class:`~agent_client.envs.backend.Backend`.
    * ``overrides``: dotted config overrides, e.g. ``{"traffic.window_h": 0.5}``.
    * ``config``: a full ``SimConfig`` instead of the task's (``overrides`` still apply).
    * ``normalise``: normalised (default) or raw observations.
    * ``days``: number of traffic days ``reset`` draws from (None: any day).
    * ``sim_seed``: the run seed of every episode (with the day it fixes the traffic).
    * ``render_mode``: ``"rgb_array"`` (``render()`` returns the traffic map as an (H, W, 3) uint8 array) or
      ``"human"`` (a matplotlib window; needs a display); see docs/view.md.

    ## Version History

    * v0: initial version.
    """


class CMEnv(gym.Env[np.ndarray, np.int64]):
    __doc__ = fill_doc(_DOC)

    metadata = {"render_modes": RENDER_MODES, "render_fps": RENDER_FPS}

    def __init__(
        self,
        task: str = "T3",
        *,
        background: str = "nominal",
        backend: str | Backend = "local",
        overrides: Mapping[str, Any] | None = None,
        config: SimConfig | None = None,
        scenario: Scenario | None = None,
        normalise: bool = True,
        days: int | None = None,
        sim_seed: int = 0,
        render_mode: str | None = None,
        connect: str | Sequence[str] | None = None,
        sim_id: str | None = None,
        backend_options: Mapping[str, Any] | None = None,
    ) -> None:
        self.render_mode = check_render_mode(render_mode)
        self._backend = make_backend(backend, task, config, overrides, scenario, connect=connect, sim_id=sim_id,
                                     backend_options=backend_options)
        self.view = TrafficView(self._backend, self.render_mode) if self.render_mode else None
        """The picture of ``render()`` (``agent_client.envs.render``); ``env.view.color_by = "energy"`` etc."""
        cfg = self._backend.config
        self.background = make_agent(background, AgentContext(self._backend.scenario, task=cfg.task))
        self.normalise = bool(normalise)
        self.days = check_days(days)
        self.sim_seed = int(sim_seed)
        self.observation_space = observation_space(self.normalise, self._backend.scenario.n_vertiports)
        self.action_space = action_space()
        self.ownship: str | None = None
        self.day: int | None = None
        self._frame: Frame | None = None
        self._row = -1  # the ownship's row in the current frame
        self._over = True

    @property
    def backend(self) -> Backend:
        return self._backend

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.day = pick_day(self.np_random, self.days, options)
        self.background.reset()
        if self.view is not None:
            self.view.reset(self.sim_seed, self.day)
        frame = self._backend.reset(self.sim_seed, self.day)
        frame = skip_idle(self._backend, frame)
        if not frame.live.flights:
            raise EnvError(f"no flight departs in the window of day {self.day}; lengthen traffic.window_h")
        self._row = 0
        self.ownship = frame.live.flights[0]
        self._set_frame(frame)
        self._over = False
        obs = self._norm(frame.live.obs[0])
        if self.render_mode == "human":
            self.render()
        return obs, {"flight": self.ownship, "day": self.day, "t": frame.t}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._over:
            raise EnvError("the ownship's flight is over (or reset() was never called); call reset()")
        a_own = check_action(action)
        frame = self._frame
        n = len(frame.live.flights)
        actions = np.full(n, NO_ACTION, dtype=np.int64)
        reroutes = self._background_actions(frame, actions)
        actions[self._row] = a_own
        nxt = self._backend.step(actions, reroutes)
        out = nxt.outcome
        i = self._row
        code = int(out.terminal[i])
        obs = self._norm(out.next_obs[i])
        reward = float(out.reward[i])
        terminated = code >= 0 and code != WINDOW_END
        truncated = code == WINDOW_END
        info = {"flight": self.ownship, "terminal": terminal_name(code),
                "reward_terms": dict(zip(REWARD_TERMS, out.terms[i].tolist(), strict=True)), "t": nxt.t}
        if code >= 0:
            self._over = True
            self._frame = nxt
            self._observed(nxt)
        else:
            self._row = nxt.live.flights.index(self.ownship)
            self._set_frame(nxt)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the traffic around the ownship as an (H, W, 3) uint8 picture (the ownship in the first
        host colour, the background traffic in the second); ``human``: the same in a window. See docs/view.md."""
        if self.view is None:
            return None
        return self.view.render()

    def close(self) -> None:
        if self.view is not None:
            self.view.close()
        self._backend.close()

    # ------------------------------------------------------------------ background traffic
    def _observed(self, frame: Frame) -> None:
        if self.view is not None:
            self.view.observe(frame, ["ownship" if f == self.ownship else "background" for f in frame.live.flights])

    def _set_frame(self, frame: Frame) -> None:
        """Take a new frame: tell the background agent about its newly departed flights."""
        self._frame = frame
        self._observed(frame)
        new = np.flatnonzero(frame.new)
        if len(new):
            ids = [frame.live.ids[j] for j in new if frame.live.flights[j] != self.ownship]
            if ids:
                self.background.on_spawn(ids)

    def _background_actions(self, frame: Frame, actions: np.ndarray) -> dict[int, Any]:
        """Ask the background agent for every live row but the ownship's; write them into ``actions``."""
        n = len(actions)
        if n <= 1:
            return {}
        rows = np.delete(np.arange(n), self._row)
        out = self.background.act(sub_batch(frame.live, rows))
        a = np.asarray(out.actions)
        if a.shape != rows.shape:
            raise EnvError(f"background agent {self.background.kind!r} returned {a.shape} actions "
                           f"for {len(rows)} aircraft")
        actions[rows] = a
        return {int(rows[j]): r for j, r in out.reroutes.items()}

    def _norm(self, raw: np.ndarray) -> np.ndarray:
        return fast_normalise(raw) if self.normalise else raw.astype(np.float32, copy=True)


def sub_batch(batch: ObservationBatch, rows: np.ndarray) -> ObservationBatch:
    """The rows ``rows`` of an observation batch."""
    return ObservationBatch(
        step=batch.step,
        t=batch.t,
        ids=[batch.ids[j] for j in rows],
        flights=[batch.flights[j] for j in rows],
        obs=batch.obs[rows],
        xy=batch.xy[rows],
        destination=batch.destination[rows],
        origin=batch.origin[rows],
        target=batch.target[rows],
    )
