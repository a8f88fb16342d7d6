"""Terminal states of a flight (docs/model.md#6-terminal-states): each flight ends in exactly one."""

from __future__ import annotations

from protocol.vocabulary import TERMINAL_STATES  # the names are wire vocabulary; the codes below follow their order

DESTINATION, ALTERNATE, DEPARTURE, LOSS_OF_CONTROL, NO_FLY, OUT_OF_ENERGY, WINDOW_END = range(7)
REACHED_VERTIPORT = (DESTINATION, ALTERNATE, DEPARTURE)
CODE = {name: i for i, name in enumerate(TERMINAL_STATES)}

# One colour per terminal state for every map and track figure (the viewer, the env renderer, aamcm report).
TERMINAL_COLOURS: dict[str, str] = {
    "destination": "#2ca02c",
    "alternate_vertiport": "#98df8a",
    "departure_vertiport": "#bcbd22",
    "loss_of_control": "#d62728",
    "no_fly": "#9467bd",
    "out_of_energy": "#ff7f0e",
    "window_end": "#7f7f7f",
}
