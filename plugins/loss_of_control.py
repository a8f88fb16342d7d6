"""Loss-of-control plugin: degraded-navigation fields (docs/model.md#9-hazards).

While an aircraft is within ``radius_m`` of a field's centre, at each decision step it draws
β = |N(0, loc_beta_std²)| (half-normal) and loses control if P_H at its position exceeds β. Every slot
draws every step from its episode's own stream, used or not, so the draws never depend on the traffic.
"""

from __future__ import annotations

import numpy as np

from sim_server.core import terminal as T
from sim_server.core.hazards import LOSS_OF_CONTROL

from . import hazard_placement


def reset(sim) -> None:
    hazard_placement.place(sim, LOSS_OF_CONTROL, sim.config.hazards.loss_of_control)


def update(sim) -> None:
    st = sim.state
    std = sim.config.hazards.loc_beta_std
    # every slot draws every step from its episode's stream (slots are episode-major, extras appended)
    counts = np.bincount(st.ep, minlength=sim.n_episodes)
    draws = np.concatenate([sim.draw_rng[b].standard_normal(int(c)) for b, c in enumerate(counts)])
    beta = np.empty(st.n)
    beta[np.argsort(st.ep, kind="stable")] = np.abs(draws) * std
    s, ph = hazard_placement.near_and_field(sim, LOSS_OF_CONTROL)
    if len(s) == 0:
        return
    hit = ph > beta[s]
    st.hazard_code[s] = np.maximum(st.hazard_code[s], 1)
    st.hazard_code[s[hit]] = 2
    sim.terminate(s[hit], T.LOSS_OF_CONTROL)


def _cmd(sim, args: list[str]) -> str:
    return hazard_placement.command(sim, LOSS_OF_CONTROL, args)


def init_plugin():
    config = {"plugin_name": "LOSS_OF_CONTROL", "plugin_type": "sim", "update_interval": 0.0,
              "reset": reset, "update": update}
    stackfunctions = {"LOC": ("LOC lat,lon[,sigma[m]] | LOC node | LOC DEL [i] | LOC MOVE i,lat,lon | "
                              "LOC VEL i,vx[m/s],vy[m/s] | LOC LIST", _cmd,
                              "Add, remove, move or list loss-of-control fields")}
    return config, stackfunctions
