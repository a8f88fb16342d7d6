"""What the envs share: spaces, action checking, config building and the generated docstring tables."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from sim_server.core.actions import ACTION_NAMES, N_ACTIONS, NO_ACTION
from sim_server.core.config import SimConfig, with_overrides
from sim_server.core.features import FEATURES, N_VERTIPORTS, OBS_DIM, SCALES, layout_for_dim, observation_layout
from sim_server.core.simulation import REWARD_TERMS
from sim_server.core.tasks import task_config
from sim_server.core.terminal import TERMINAL_STATES, WINDOW_END

from .errors import EnvError

log = logging.getLogger("agent_client.envs")

NORM_LIMIT = 10.0  # features.normalise clips raw / scale to [-NORM_LIMIT, NORM_LIMIT]
MAX_DAY = 2**31 - 1  # traffic days drawn when ``days`` is None: 0 .. MAX_DAY - 1
RESET_OPTIONS = ("day",)


def observation_space(normalise: bool, n_vertiports: int = N_VERTIPORTS) -> spaces.Box:
    """The Box of one ownship observation of a scenario with ``n_vertiports`` vertiports (41 + 3 per vertiport:
    Box(128,) on nyc): normalised (clipped to ±10) or raw (unbounded)."""
    lim = NORM_LIMIT if normalise else np.inf
    return spaces.Box(low=-lim, high=lim, shape=(observation_layout(n_vertiports).dim,), dtype=np.float32)


def action_space() -> spaces.Discrete:
    return spaces.Discrete(N_ACTIONS)


def build_config(task: str, config: SimConfig | None, overrides: Mapping[str, Any] | None) -> SimConfig:
    """``config`` if given (with ``overrides``), else the curriculum task's config with ``overrides``."""
    base = config if config is not None else task_config(task)
    return with_overrides(base, **dict(overrides)) if overrides else base


def check_action(value: Any, agent: str | None = None) -> int:
    """One Discrete(7) action as an int, or :class:`EnvError` saying why it is not one."""
    who = f" for agent {agent!r}" if agent is not None else ""
    if isinstance(value, bool | np.bool_):
        raise EnvError(f"action{who} must be an integer in [0, {N_ACTIONS - 1}], got the bool {value!r}")
    if isinstance(value, int | np.integer):
        a = int(value)
    elif isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iu":
        a = int(value)
    elif isinstance(value, np.ndarray):
        raise EnvError(f"action{who} must be a single integer, got an array of shape {value.shape} "
                       f"and dtype {value.dtype}")
    else:
        raise EnvError(f"action{who} must be an integer in [0, {N_ACTIONS - 1}], got {type(value).__name__} "
                       f"{value!r}")
    if not 0 <= a < N_ACTIONS:
        raise EnvError(f"action{who} must be in [0, {N_ACTIONS - 1}] ({', '.join(ACTION_NAMES)}), got {a}")
    return a


def check_action_array(actions: Any, n: int) -> np.ndarray:
    """An (n,) integer array of actions in [0, 6] (None = every aircraft no_action)."""
    if actions is None:
        return np.full(n, NO_ACTION, dtype=np.int64)
    a = np.asarray(actions)
    if a.shape != (n,):
        raise EnvError(f"actions must have shape ({n},), one per live aircraft, got {a.shape}")
    if a.dtype.kind not in "iu":
        raise EnvError(f"actions must be integers, got dtype {a.dtype}")
    if n and (a.min() < 0 or a.max() >= N_ACTIONS):
        bad = int(np.flatnonzero((a < 0) | (a >= N_ACTIONS))[0])
        raise EnvError(f"actions must be in [0, {N_ACTIONS - 1}], got {int(a[bad])} at row {bad}")
    return a.astype(np.int64, copy=False)


def pick_day(rng: np.random.Generator, days: int | None, options: Mapping[str, Any] | None,
             allowed: Sequence[str] = RESET_OPTIONS) -> int:
    """The traffic day of a reset: ``options["day"]``, else drawn from ``rng`` among ``days`` days."""
    options = options or {}
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        log.warning("ignoring unknown reset option(s) %s; known: %s", unknown, ", ".join(allowed))
    if "day" in options:
        return check_day(options["day"])
    return int(rng.integers(days if days is not None else MAX_DAY))


def check_day(day: Any) -> int:
    if isinstance(day, bool) or not isinstance(day, int | np.integer) or int(day) < 0:
        raise EnvError(f"a traffic day must be an integer >= 0, got {day!r}")
    return int(day)


def check_days(days: int | None) -> int | None:
    if days is not None and (isinstance(days, bool) or not isinstance(days, int | np.integer) or days < 1):
        raise EnvError(f"days must be None or an integer >= 1, got {days!r}")
    return None if days is None else int(days)


def split_terminal(codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(terminated, truncated) bool arrays from terminal codes: window_end truncates, any other state
    terminates, -1 (still flying) neither."""
    return (codes >= 0) & (codes != WINDOW_END), codes == WINDOW_END


def terminal_name(code: int) -> str | None:
    return TERMINAL_STATES[code] if code >= 0 else None


_NAME_OF_CODE = (*TERMINAL_STATES, None)  # index -1 (still flying) -> None


def _compile_info() -> Any:
    # {"terminal": name, "reward_terms": {term: value, ...}} built from a dict literal: a third faster than
    # dict(zip(REWARD_TERMS, row)), and infos are the largest per-agent cost of a multi-aircraft step
    body = ", ".join(f"{t!r}: r[{i}]" for i, t in enumerate(REWARD_TERMS))
    return eval(f"lambda r, c: {{'terminal': names[c], 'reward_terms': {{{body}}}}}", {"names": _NAME_OF_CODE})


_info = _compile_info()


def step_infos(ids: Sequence[str], codes: np.ndarray, terms: np.ndarray) -> dict[str, dict[str, Any]]:
    """Per-agent infos of a step: ``{"terminal": state name or None, "reward_terms": {term: value}}``."""
    info = _info
    return {a: info(r, c) for a, c, r in zip(ids, codes.tolist(), terms.tolist(), strict=True)}


def fast_normalise(raw: np.ndarray) -> np.ndarray:
    """:func:`sim_server.core.features.normalise` with one buffer (the same float32 values: divide, clip)."""
    scales = SCALES if raw.shape[-1] == OBS_DIM else layout_for_dim(raw.shape[-1]).scales
    out = np.divide(raw, scales, dtype=np.float32)
    return np.clip(out, -NORM_LIMIT, NORM_LIMIT, out=out)


# ---------------------------------------------------------------------- generated docstring sections
def observation_table(indent: str = "    ") -> str:
    """The Markdown table of the 128 features (index, name, unit, scale, normalised min/max, meaning)."""
    rows = [
        "| Num | Name | Unit | Scale | Min | Max | Description |",
        "|-----|------|------|-------|-----|-----|-------------|",
    ]
    for i, f in enumerate(FEATURES):
        rows.append(f"| {i} | `{f.name}` | {f.unit} | {f.scale:g} | -{NORM_LIMIT:g} | {NORM_LIMIT:g} | "
                    f"{f.description} |")
    return "\n".join(indent + r for r in rows)


def action_table(indent: str = "    ") -> str:
    meaning = {
        "turn_left_5": "heading change -5 deg, re-applied every decision step until another action",
        "turn_left_1": "heading change -1 deg, re-applied every decision step",
        "hold_heading": "heading change 0 deg: leave the route and hold the current heading",
        "turn_right_1": "heading change +1 deg, re-applied every decision step",
        "turn_right_5": "heading change +5 deg, re-applied every decision step",
        "no_action": "keep doing what it is doing (also what a missing action means)",
        "use_route": "return to the nearest waypoint of the planned route and follow it",
    }
    rows = ["| Num | Action | Meaning |", "|-----|--------|---------|"]
    rows += [f"| {i} | `{n}` | {meaning[n]} |" for i, n in enumerate(ACTION_NAMES)]
    return "\n".join(indent + r for r in rows)


def reward_terms_list() -> str:
    return ", ".join(f"`{t}`" for t in REWARD_TERMS)


def fill_doc(doc: str) -> str:
    """Substitute the generated tables into an env docstring template."""
    return (doc.replace("{observation_table}", observation_table().lstrip())
            .replace("{action_table}", action_table().lstrip())
            .replace("{reward_terms}", reward_terms_list())
            .replace("{terminal_states}", ", ".join(f"`{s}`" for s in TERMINAL_STATES)))
