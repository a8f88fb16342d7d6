"""The MDP's names that the wire carries: actions, reward terms and terminal states.

They are declared here, in the bottom layer, because the wire validates and documents them and the core,
the agents and the reports use them; every other module imports them from here (the core re-exports them
next to its own per-name constants). The observation's feature table is :mod:`protocol.features`.
"""

from __future__ import annotations

ACTION_NAMES: tuple[str, ...] = (
    "turn_left_5",
    "turn_left_1",
    "hold_heading",
    "turn_right_1",
    "turn_right_5",
    "no_action",
    "use_route",
)
"""The discrete actions by index (docs/model.md#5-actions)."""

TURN_DEG: tuple[float, ...] = (-5.0, -1.0, 0.0, 1.0, 5.0)
"""Heading change per decision step [deg] of the turning actions 0..4; the other actions do not turn."""

REWARD_TERMS: tuple[str, ...] = ("energy", "hazard", "vertiport", "population", "step", "action")
"""The reward terms (docs/model.md#11-reward), in the column order of the core's ``StepResult.terms`` and of
the wire's ``Outcome.terms``."""

TERMINAL_STATES: tuple[str, ...] = (
    "destination",
    "alternate_vertiport",
    "departure_vertiport",
    "loss_of_control",
    "no_fly",
    "out_of_energy",
    "window_end",
)
"""The terminal states of a flight (docs/model.md#6-terminal-states), by code: each flight ends in exactly one."""
