"""The batched env: many episodes in one core batch, all live aircraft of all episodes as one array."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from sim_server.core.config import SimConfig
from sim_server.core.scenario import Scenario

from ._common import (
    action_space,
    check_action_array,
    check_day,
    check_days,
    fast_normalise,
    log,
    observation_space,
    split_terminal,
)
from .backend import Backend, Frame, Outcome, empty_outcome
from .errors import EnvError
from .parallel import make_backend, skip_idle
from .render import RENDER_FPS, RENDER_MODES, TrafficView, check_render_mode


@dataclass
class VectorStep:
    """What :meth:`CMVectorEnv.reset` and :meth:`CMVectorEnv.step` return.

    Two row sets: the *results* (``reward`` .. ``terms``) have one row per action sent, in the order of
    the previous call's ``obs`` rows; the *next* rows (``obs`` .. ``new``) are the aircraft to act on now.
    """

    obs: np.ndarray
    """(n, 128) float32 observations of the aircraft to act next (normalised unless ``normalise=False``)."""
    ids: list[str]
    """(n,) flight ids of those rows (unique within an episode, e.g. ``"AC012.3"``)."""
    episode: np.ndarray
    """(n,) episode index of each row, 0 .. num_episodes - 1."""
    new: np.ndarray
    """(n,) bool: the flight's first observation (it departed with this step)."""
    reward: np.ndarray
    """(m,) rewards of the rows acted on."""
    terminated: np.ndarray
    """(m,) bool: the flight ended in a terminal state other than window_end."""
    truncated: np.ndarray
    """(m,) bool: the flight was still airborne when the window closed (window_end)."""
    final_obs: np.ndarray
    """(m, 128) the observation after the step of every row acted on: the next one of a flight that flies
    on (also among ``obs``), the final one of a flight that ended (to bootstrap a truncated return)."""
    terminal: np.ndarray
    """(m,) int8 terminal code (``sim_server.core.terminal``), -1 = still flying."""
    terms: np.ndarray
    """(m, 6) reward terms, columns named by ``REWARD_TERMS``."""
    done: np.ndarray
    """(B,) bool: the episode's window is over. Every episode shares the clock, so all end together."""
    decision_step: int
    """Decision steps since the windows opened (of the ``obs`` rows)."""

    @property
    def keys(self) -> list[str]:
        """Row keys unique across the batch: ``"<flight>@<episode>"``."""
        return [f"{f}@{e}" for f, e in zip(self.ids, self.episode.tolist(), strict=True)]


class CMVectorEnv:
    """``num_episodes`` episodes of one task stepped together over the core's batch stepping.

    One :class:`~sim_server.core.simulation.Simulation` holds every episode; each step takes one action
    per live aircraft of every episode, as one (n,) integer array aligned with the last ``obs`` rows, and
    returns a :class:`VectorStep`. Episodes never interact, so each gets exactly the results it gets
    alone (``CMParallelEnv`` with the same day and seed). All episodes share one clock and window, so
    they end at the same step; then call :meth:`reset` (no auto-reset).

    Arguments are those of :class:`~agent_client.envs.parallel.CMParallelEnv` (``render_mode`` included: the
    picture shows episode ``view.episode``, default 0), plus ``num_episodes``
    (``backend="remote"``: a sim runs one episode, so ``num_episodes=1``).
    ``reset(seed)`` draws the ``num_episodes`` traffic days from the env's RNG (among ``days`` days when
    given) or takes ``options={"days": [d0, d1, ...]}``.
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": RENDER_FPS}

    def __init__(
        self,
        task: str = "T3",
        num_episodes: int = 8,
        *,
        backend: str | Backend = "local",
        overrides: Mapping[str, Any] | None = None,
        config: SimConfig | None = None,
        scenario: Scenario | None = None,
        normalise: bool = True,
        days: int | None = None,
        sim_seed: int = 0,
        connect: str | Sequence[str] | None = None,
        sim_id: str | None = None,
        backend_options: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.render_mode = check_render_mode(render_mode)
        if isinstance(num_episodes, bool) or not isinstance(num_episodes, int | np.integer) or num_episodes < 1:
            raise EnvError(f"num_episodes must be an integer >= 1, got {num_episodes!r}")
        self.num_episodes = int(num_episodes)
        if backend == "remote" and self.num_episodes != 1:
            raise EnvError(f"a remote sim runs one episode at a time: backend='remote' needs num_episodes=1, not "
                           f"{self.num_episodes} (run several sims and envs, or use the local backend)")
        self._backend = make_backend(backend, task, config, overrides, scenario, connect=connect, sim_id=sim_id,
                                     backend_options=backend_options)
        self.view = TrafficView(self._backend, self.render_mode) if self.render_mode else None
        """The picture of ``render()`` (episode ``view.episode``, default 0; ``view.color_by`` = "energy" ...)."""
        cap = getattr(self._backend, "max_episodes", None)
        if cap is not None and self.num_episodes > cap:
            raise EnvError(f"backend {type(self._backend).__name__} runs at most {cap} episode(s) at a time, "
                           f"not {self.num_episodes}")
        self.normalise = bool(normalise)
        self.days = check_days(days)
        self.sim_seed = int(sim_seed)
        self.observation_space = observation_space(self.normalise, self._backend.scenario.n_vertiports)
        self.action_space = action_space()
        self.episode_days: list[int] = []
        self._frame: Frame | None = None
        self._np_random: np.random.Generator | None = None

    @property
    def backend(self) -> Backend:
        return self._backend

    @property
    def np_random(self) -> np.random.Generator:
        if self._np_random is None:
            self._np_random, _ = seeding.np_random()
        return self._np_random

    @property
    def num_live(self) -> int:
        """Aircraft to act on now (rows of the last ``obs``)."""
        return 0 if self._frame is None else len(self._frame.live.flights)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> VectorStep:
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        options = options or {}
        unknown = sorted(set(options) - {"days"})
        if unknown:
            log.warning("ignoring unknown reset option(s) %s; known: days", unknown)
        if "days" in options:
            days = [check_day(d) for d in options["days"]]
            if len(days) != self.num_episodes:
                raise EnvError(f"options['days'] must list {self.num_episodes} days, got {len(days)}")
        else:
            hi = self.days if self.days is not None else 2**31 - 1
            days = [int(d) for d in self.np_random.integers(hi, size=self.num_episodes)]
        self.episode_days = days
        if self.view is not None:
            self.view.reset(self.sim_seed, days)
        frame = skip_idle(self._backend, self._backend.reset(self.sim_seed, days))
        self._set_frame(frame)
        return self._result(frame, empty_outcome(self.observation_space.shape[0]))

    def step(self, actions: np.ndarray | Sequence[int] | None) -> VectorStep:
        """One action per row of the last ``obs`` (ints 0..6; None = every aircraft ``no_action``)."""
        if self._frame is None:
            raise EnvError("call reset() before step()")
        if self._frame.done.all():
            raise EnvError("every episode is over; call reset()")
        a = check_action_array(actions, len(self._frame.live.flights))
        frame = self._backend.step(a)
        out = frame.outcome
        frame = skip_idle(self._backend, frame)
        self._set_frame(frame)
        return self._result(frame, out)

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the traffic map of episode ``view.episode`` (default 0) as an (H, W, 3) uint8 picture;
        ``human``: the same in a window (docs/view.md). None without a render mode."""
        if self.view is None:
            return None
        return self.view.render()

    def close(self) -> None:
        if self.view is not None:
            self.view.close()
        self._backend.close()

    def _set_frame(self, frame: Frame) -> None:
        self._frame = frame
        if self.view is not None:
            self.view.observe(frame)
            if self.render_mode == "human":
                self.view.render()

    def _norm(self, raw: np.ndarray) -> np.ndarray:
        return fast_normalise(raw) if self.normalise else raw.copy()

    def _result(self, frame: Frame, out: Outcome) -> VectorStep:
        term, trunc = split_terminal(out.terminal)
        live = frame.live
        return VectorStep(obs=self._norm(live.obs), ids=list(live.flights), episode=frame.episode, new=frame.new,
                          reward=out.reward, terminated=term, truncated=trunc, final_obs=self._norm(out.next_obs),
                          terminal=out.terminal, terms=out.terms, done=frame.done,
                          decision_step=frame.step)

