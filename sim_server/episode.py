"""What the server (and every in-process twin of it) builds an episode from: the config of a task with the
server's options. One function, so that a run over zenoh and a run in-process use the same config."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sim_server.core.config import SimConfig
from sim_server.core.errors import ConfigError
from sim_server.core.tasks import TASKS, task_config

PLACEMENTS = ("busiest", "random_node")

SEED_MAX = 2**63 - 1
"""Largest seed and traffic day: what every encoder (msgpack int64, JSON) carries exactly."""


def check_seed_day(seed: object, day: object, *, what: str = "") -> None:
    """ConfigError unless ``seed`` and ``day`` are integers in 0..SEED_MAX (``what``: a prefix for flags)."""
    for name, v in (("seed", seed), ("day", day)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= SEED_MAX:
            raise ConfigError(f"{what}{name} must be an integer in 0..{SEED_MAX} (2**63 - 1), not {v!r}")


def parse_energy(text: str) -> tuple[float, float]:
    """``"20-250"`` -> (20.0, 250.0); ConfigError unless 0 < lo <= hi."""
    lo_s, sep, hi_s = str(text).partition("-")
    try:
        if not sep:
            raise ValueError
        lo, hi = float(lo_s), float(hi_s)
    except ValueError:
        raise ConfigError(f"energy range must be LO-HI in kWh (e.g. 20-250), not {text!r}") from None
    if not (0 < lo <= hi) or hi != hi or lo != lo or hi == float("inf"):
        raise ConfigError(f"energy range must satisfy 0 < LO <= HI, got {text!r}")
    return lo, hi


TURNS_HELP = ("ablation of the MDP: heading change [deg per decision step] of the five turning actions instead of "
              "the paper's -5,-1,0,1,5 (write --turns=-30,-5,0,5,30)")
"""The ``--turns`` option's help; each command adds what the set does there."""


def add_turns_option(parser: argparse.ArgumentParser, effect: str = "") -> None:
    """The ``--turns`` option of every command that flies the action-set ablation (``effect``: the rest of its
    help, from its own punctuation on); read it with :func:`parse_turns`."""
    parser.add_argument("--turns", default=None, metavar="L5,L1,H,R1,R5", help=TURNS_HELP + effect)


def parse_turns(text: str | None) -> tuple[float, ...]:
    """``"-30,-5,0,5,30"`` -> the heading changes [deg per decision step] of the turning actions 0..4 (an
    ablation of the paper's −5, −1, 0, +1, +5: docs/model.md#5-actions); ConfigError naming the problem.
    ``None`` (no ``--turns``) -> the paper's set."""
    if text is None:
        return SimConfig().turn_deg
    try:
        turns = tuple(float(x) for x in str(text).split(","))
    except ValueError:
        raise ConfigError(f"turns must be five comma-separated degrees (e.g. -30,-5,0,5,30), not {text!r}") from None
    return SimConfig(turn_deg=turns).turn_deg  # the config's own check: five finite values in [-180, 180]


def parse_setting(text: str) -> tuple[str, Any]:
    """``"reward.vertiport_alternate=1.0"`` -> ("reward.vertiport_alternate", 1.0): one dotted override of a
    number or switch of the config, cast to its field's type; ConfigError naming an unknown key or a bad value.
    For ablations of the reward and the world (``aamcm train --set``); the benchmark is the defaults."""
    key, eq, value = str(text).partition("=")
    key, value = key.strip(), value.strip()
    sect, dot, name = key.partition(".")
    base = SimConfig()
    holder = getattr(base, sect, None) if dot else base
    field_name = name if dot else sect
    # only a leaf number or switch: a whole section (``reward=1``) or a tuple would build a config of garbage
    if not eq or holder is None or not isinstance(getattr(holder, field_name, None), (bool, int, float)):
        raise ConfigError(f"--set expects SECTION.NAME=VALUE of a number or switch of the config (e.g. "
                          f"reward.vertiport_alternate=1.0), not {text!r}")
    current = getattr(holder, field_name)
    try:
        if isinstance(current, bool):
            if value.lower() not in ("true", "false", "1", "0"):
                raise ValueError
            cast: Any = value.lower() in ("true", "1")
        else:
            cast = type(current)(value)
    except ValueError:
        raise ConfigError(f"--set {key}: {value!r} is not a {type(current).__name__}") from None
    return key, cast


def build_config(
    task: str = "T3",
    *,
    scenario: str = "nyc",
    energy: Sequence[float] | None = None,
    placement: str = "busiest",
    window_h: float | None = None,
    fleet: int | None = None,
    overrides: dict[str, Any] | None = None,
    zero_population: bool = False,
) -> SimConfig:
    """The config of curriculum ``task`` with the hazard ``placement`` (``busiest``: the paper's evaluation,
    a static field where most traffic crosses; ``random_node``: training), the initial-energy range, and
    optionally a shorter window or a smaller fleet (tests). ``zero_population`` (``--zero-population``): fly
    ground risk over the zero-population raster, the explicit way to run T5 on a scenario that no population
    covers (docs/ground_risk.md)."""
    if str(task).upper() not in TASKS:
        raise ConfigError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    if placement not in PLACEMENTS:
        raise ConfigError(f"hazard placement must be one of {', '.join(PLACEMENTS)}, not {placement!r}")
    ov: dict[str, Any] = {"hazards.placement": placement}
    if energy is not None:
        lo, hi = float(energy[0]), float(energy[1])
        if not 0 < lo <= hi:
            raise ConfigError(f"energy range must satisfy 0 < lo <= hi, got {lo}-{hi}")
        ov["energy.initial_kwh"] = (lo, hi)
    if window_h is not None:
        if not 0 < window_h <= 24:
            raise ConfigError(f"window must be in (0, 24] h, got {window_h}")
        ov["traffic.window_h"] = float(window_h)
    if fleet is not None:
        if not 1 <= fleet <= 4096:
            raise ConfigError(f"fleet must be in 1..4096, got {fleet}")
        ov["traffic.fleet_size"] = int(fleet)
    if zero_population:
        ov["ground_risk.raster"] = "zero"
    ov.update(overrides or {})
    return task_config(str(task).upper(), scenario=str(scenario), **ov)


def check_schedule(sim: Any, *, seed: int, day: int) -> None:
    """ConfigError (naming the flags) unless the episode of ``sim`` has at least one decision step and one
    flight departing within its window: a window shorter than a decision interval, or a small fleet whose
    first departures all fall after a short window, leaves nothing to fly."""
    cfg = sim.config
    window_s = cfg.traffic.window_h * 3600.0
    if sim.horizon_k < 1 or window_s < cfg.decision_dt_s:
        raise ConfigError(f"--window-h {cfg.traffic.window_h:g} is shorter than one decision interval "
                          f"({cfg.decision_dt_s:g} s = {cfg.decision_dt_s / 3600:.4f} h)")
    if len(sim.flights.departure_s) == 0:
        raise ConfigError(f"--window-h {cfg.traffic.window_h:g} with --fleet {cfg.traffic.fleet_size}: no flight "
                          f"departs within the {window_s:g} s window for seed {seed}, day {day} (first departures "
                          f"are spread over {cfg.traffic.first_departure_spread_s:g} s); use a longer window or a "
                          "larger fleet")


def scenario_ref(name: str) -> str:
    """A shipped scenario's name, or a scenario folder as an absolute path (agent hosts load what ``info``
    names, from wherever they were started)."""
    from sim_server.core.scenario import shipped_scenarios

    if name in shipped_scenarios() or not Path(name).is_dir():
        return name
    return str(Path(name).resolve())
