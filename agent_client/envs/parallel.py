"""The multi-aircraft env: every flight of the traffic is a PettingZoo agent."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from sim_server.core.actions import N_ACTIONS, NO_ACTION
from sim_server.core.config import SimConfig
from sim_server.core.scenario import Scenario

from ._common import (
    action_space,
    build_config,
    check_action,
    check_days,
    fast_normalise,
    fill_doc,
    observation_space,
    pick_day,
    split_terminal,
    step_infos,
)
from .backend import Backend, Frame, LocalBackend
from .errors import EnvError
from .render import RENDER_FPS, RENDER_MODES, TrafficView, check_render_mode

_DOC = """Multi-aircraft contingency management (PettingZoo ``ParallelEnv``): every flight is an agent.

    ## Description

    A traffic day of an eVTOL fleet over the scenario's corridor network (default: New York City) is
    flown for one window (3 h by default). Each *flight* (one leg of one aircraft, id ``"AC012.3"`` =
    aircraft 12, leg 3) is an agent from its departure until its terminal state; then it leaves
    ``agents`` and never returns, while aircraft departing on their next legs appear as new agents.
    Hazards, energy, wind and ground risk follow the curriculum task (``T1`` .. ``T5``,
    docs/model.md#1-curriculum-tasks).

    ## Action Space

    ``Discrete(7)`` per agent (the same object for every agent); a live agent missing from the
    actions dict flies ``no_action``:

    {action_table}

    ## Observation Space

    ``Box(-10, 10, (128,), float32)`` per agent (the same object for every agent): the ownship vector
    s_t = O_t ‖ V_t ‖ h_t of docs/model.md#12-observation, normalised as raw / scale and clipped to [-10, 10]. With
    ``normalise=False`` the raw vector in the units below, ``Box(-inf, inf, (128,), float32)``.

    {observation_table}

    ## Rewards

    Per agent and step, the sum of the paper's terms {reward_terms} (docs/model.md#11-reward: energy, hazard
    proximity, vertiport reached, population at risk, distance-shaped step cost, action penalty); the
    terms enabled depend on the task. ``infos[agent]["reward_terms"]`` gives each term by name.
    Agents that departed with this step get reward 0 and an empty info.

    ## Starting State

    ``reset(seed)`` draws a traffic day (among ``days`` days when given) from the env's RNG, or takes
    ``options={"day": d}``; the day fixes the schedule, vehicles, energies, hazards and wind. The sim
    advances until at least one flight is airborne, so ``agents`` is never empty before the end.

    ## Episode End

    An agent's flight ends in exactly one terminal state ({terminal_states}).
    ``window_end`` (still airborne when the window closes) is a *truncation*; every other state is a
    *termination*. ``infos[agent]["terminal"]`` names the state (None while flying). The episode is
    over when the window closes: every remaining agent is truncated and ``agents`` is empty.

    ## Arguments

    ```python
    from agent_client.envs import parallel_env
    env = parallel_env(task="T3", backend="local", overrides={"traffic.window_h": 0.5})
    ```

    * ``task``: curriculum task ``"T1"`` .. ``"T5"`` (default ``"T3"``).
    * ``backend``: ``"local"`` (the core in-process), ``"remote"`` (a running ``aamcm sim --mode lockstep``
      over zenoh: give ``connect`` and ``sim_id``) or a :class:`~agent_client.envs.backend.Backend`.
    * ``connect``, ``sim_id``, ``backend_options``: with ``backend="remote"``, the sim's endpoint
      (``"tcp/127.0.0.1:7447"``), its ``--sim-id``, and options of
      :class:`~agent_client.envs.remote.RemoteBackend` (``host_id``, ``timeout``, ``step_timeout``, ...).
      The sim must run the env's task with its fleet and window (and every override).
    * ``overrides``: dotted config overrides, e.g. ``{"traffic.fleet_size": 10}``.
    * ``config``: a full ``SimConfig`` instead of the task's (``overrides`` still apply).
    * ``normalise``: normalised (default) or raw observations.
    * ``days``: number of traffic days ``reset`` draws from (None: any day).
    * ``sim_seed``: the run seed of every episode (with the day it fixes the traffic).
    * ``render_mode``: ``"rgb_array"`` (``render()`` returns the traffic map as an (H, W, 3) uint8 array) or
      ``"human"`` (a matplotlib window; needs a display); see docs/view.md.

    ## Version History

    * v0: initial version.
    """


class CMParallelEnv(ParallelEnv):
    __doc__ = fill_doc(_DOC)

    metadata = {"name": "aamcm_cm_v0", "render_modes": RENDER_MODES, "render_fps": RENDER_FPS,
                "is_parallelizable": True}

    def __init__(
        self,
        task: str = "T3",
        *,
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
        self.normalise = bool(normalise)
        self.days = check_days(days)
        self.sim_seed = int(sim_seed)
        self._obs_space = observation_space(self.normalise, self._backend.scenario.n_vertiports)
        self._act_space = action_space()
        self.possible_agents: list[str] = []
        self.agents: list[str] = []
        self._index: dict[str, int] | None = None
        self._left: set[str] = set()
        self._frame: Frame | None = None
        self._np_random: np.random.Generator | None = None
        self.day: int | None = None

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space

    @property
    def backend(self) -> Backend:
        return self._backend

    @property
    def np_random(self) -> np.random.Generator:
        if self._np_random is None:
            self._np_random, _ = seeding.np_random()
        return self._np_random

    @property
    def decision_step(self) -> int:
        """Decision steps since the window opened (steps where nothing flew are skipped, not uncounted)."""
        return -1 if self._frame is None else self._frame.step

    @property
    def sim_time(self) -> float:
        """Simulation time since the window opened [s]."""
        return float("nan") if self._frame is None else self._frame.t

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        self.day = pick_day(self.np_random, self.days, options)
        if self.view is not None:
            self.view.reset(self.sim_seed, self.day)
        frame = skip_idle(self._backend, self._backend.reset(self.sim_seed, self.day))
        self.possible_agents = self._backend.flight_ids(0)
        self._left = set()
        self._set_live(frame)
        obs = dict(zip(self.agents, self._norm(frame.live.obs), strict=True))
        if self.render_mode == "human":
            self.render()
        return obs, {a: {} for a in self.agents}

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if self._frame is None:
            raise EnvError("call reset() before step()")
        if not self.agents:
            raise EnvError("the episode is over (no agent is left); call reset()")
        prev = self.agents
        frame = self._backend.step(self._action_array(actions))
        out = frame.outcome
        frame = skip_idle(self._backend, frame)
        term, trunc = split_terminal(out.terminal)
        obs = dict(zip(prev, self._norm(out.next_obs), strict=True))
        rewards = dict(zip(prev, out.reward.tolist(), strict=True))
        terminations = dict(zip(prev, term.tolist(), strict=True))
        truncations = dict(zip(prev, trunc.tolist(), strict=True))
        infos = step_infos(prev, out.terminal, out.terms)
        new = np.flatnonzero(frame.new)
        if len(new):
            ids = [frame.live.flights[i] for i in new]
            obs.update(zip(ids, self._norm(frame.live.obs[new]), strict=True))
            rewards.update(dict.fromkeys(ids, 0.0))
            terminations.update(dict.fromkeys(ids, False))
            truncations.update(dict.fromkeys(ids, False))
            infos.update({a: {} for a in ids})
        self._left.update(prev[i] for i in np.flatnonzero(out.terminal >= 0))
        self._set_live(frame)
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the traffic map as an (H, W, 3) uint8 picture; ``human``: the same in a window
        (docs/view.md)."""
        if self.view is None:
            return None
        return self.view.render()

    def close(self) -> None:
        if self.view is not None:
            self.view.close()
        self._backend.close()

    # ------------------------------------------------------------------ helpers
    def _norm(self, raw: np.ndarray) -> np.ndarray:
        return fast_normalise(raw) if self.normalise else raw.copy()

    def _set_live(self, frame: Frame) -> None:
        self._frame = frame
        if self.view is not None:
            self.view.observe(frame)
        self.agents = list(frame.live.flights)
        self._index = None

    def _action_array(self, actions: Mapping[str, Any]) -> np.ndarray:
        """The actions dict as an array aligned with ``agents``; vectorised when the dict lists every live
        agent in ``agents`` order (``{a: ... for a in env.agents}``), one by one otherwise."""
        if not isinstance(actions, Mapping):
            raise EnvError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        agents = self.agents
        n = len(agents)
        if len(actions) == n and list(actions) == agents:
            vals = list(actions.values())
            types = set(map(type, vals))
            if bool not in types and np.bool_ not in types:
                try:
                    a = np.array(vals)
                except ValueError:  # ragged: an array among the values, reported below
                    a = None
                if (a is not None and a.shape == (n,) and a.dtype.kind in "iu"
                        and (n == 0 or (a.min() >= 0 and a.max() < N_ACTIONS))):
                    return a.astype(np.int64, copy=False)
        if self._index is None:
            self._index = {a: i for i, a in enumerate(agents)}
        idx = self._index
        out = np.full(n, NO_ACTION, dtype=np.int64)
        for agent, value in actions.items():
            i = idx.get(agent)
            if i is None:
                raise self._not_live(agent)
            out[i] = check_action(value, agent)
        return out

    def _not_live(self, agent: Any) -> EnvError:
        if agent in self._left:
            return EnvError(f"agent {agent!r} has left the episode (its flight ended); it takes no more actions")
        if agent in set(self.possible_agents):
            return EnvError(f"agent {agent!r} has not departed yet; act only for agents in env.agents")
        return EnvError(f"agent {agent!r} does not exist in this episode; act only for agents in env.agents")


def skip_idle(backend: Backend, frame: Frame) -> Frame:
    """Step on while nothing is airborne and the window is not over (nobody has to act meanwhile)."""
    empty = np.zeros(0, dtype=np.int64)
    while not frame.live.flights and not frame.done.all():
        frame = backend.step(empty)
    return frame


def make_backend(backend: str | Backend, task: str, config: SimConfig | None,
                 overrides: Mapping[str, Any] | None, scenario: Scenario | None, *,
                 connect: str | Sequence[str] | None = None, sim_id: str | None = None,
                 backend_options: Mapping[str, Any] | None = None) -> Backend:
    """A backend from its name (``"local"``: the core in-process; ``"remote"``: a running ``aamcm sim`` at
    ``connect`` with id ``sim_id``, see :class:`~agent_client.envs.remote.RemoteBackend`, which also takes
    ``backend_options``) or an existing :class:`Backend` (used as it is)."""
    remote_args = connect is not None or sim_id is not None or bool(backend_options)
    if isinstance(backend, str):
        if backend == "local":
            if remote_args:
                raise EnvError("connect, sim_id and backend_options are arguments of backend='remote'")
            return LocalBackend(build_config(task, config, overrides), scenario)
        if backend == "remote":
            if not connect or not sim_id:
                raise EnvError("backend='remote' needs connect='tcp/HOST:PORT' (the sim's endpoint) and sim_id='ID' "
                               "(its --sim-id)")
            if scenario is not None:
                raise EnvError("a remote sim flies its own scenario; leave scenario out with backend='remote'")
            from .remote import RemoteBackend

            return RemoteBackend(connect, sim_id, task=task, config=config, overrides=overrides,
                                 **dict(backend_options or {}))
        raise EnvError(f"unknown backend {backend!r}; expected 'local', 'remote' or a Backend object")
    if remote_args:
        raise EnvError("connect, sim_id and backend_options are arguments of backend='remote'")
    if not isinstance(backend, Backend):
        raise EnvError(f"backend must be 'local', 'remote' or a Backend, got {type(backend).__name__}")
    if config is not None or overrides:
        raise EnvError("config and overrides belong to the backend's simulation; configure the backend instead")
    return backend
