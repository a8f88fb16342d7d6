"""Loss-of-control plugin: degraded-navigation fields (docs/model.md#9-hazards).

While an aircraft is within ``radius_m`` of a field's centre, at each decision step it draws
β = |N(0, loc_beta_std²)| (half-normal) and loses control if P_H at its position exceeds β. Every slot
draws every step from its episode's own stream, used or not, so the draws never depend on the traffic.
The check itself is the core's compiled ``kernel.hazard_check``.
"""

from __future__ import annotations

import numpy as np

from sim_server.core.plugin_api import LOSS_OF_CONTROL
from sim_server.core.plugin_api import kernel as K
from sim_server.core.plugin_api import terminal as T

from . import hazard_placement


def reset(sim) -> None:
    hazard_placement.place(sim, LOSS_OF_CONTROL, sim.config.hazards.loss_of_control)


def draws(sim) -> np.ndarray:
    """One standard normal per slot for this step, each from its episode's own stream (in slot order)."""
    st = sim.state
    b, n = sim.n_episodes, sim.fleet
    out = np.empty(st.n)
    if st.n == b * n:  # slots are episode-major, n per episode: each stream fills its block in place
        for e in range(b):
            sim.draw_rng[e].standard_normal(out=out[e * n:(e + 1) * n])
        return out
    # aircraft created by the stack sit at the end: draw per episode, then put them in slot order
    counts = np.bincount(st.ep, minlength=b)
    out[np.argsort(st.ep, kind="stable")] = np.concatenate([sim.draw_rng[e].standard_normal(int(c))
                                                            for e, c in enumerate(counts)])
    return out


def update(sim) -> None:
    st = sim.state
    hz = sim.hazards
    d = draws(sim)  # drawn whether or not anyone is near a field
    hits = np.empty(st.n, dtype=np.int64)
    n = K.hazard_check(st.f, st.i, st.c, st.b, hz.xy, hz.sigma, hz.on, hz.kind, LOSS_OF_CONTROL,
                       float(sim.config.hazards.radius_m), d, float(sim.config.hazards.loc_beta_std), hits)
    if n:
        sim.terminate(hits[:n], T.LOSS_OF_CONTROL)


def _cmd(sim, args: list[str]) -> str:
    return hazard_placement.command(sim, LOSS_OF_CONTROL, args)


def init_plugin():
    config = {"plugin_name": "LOSS_OF_CONTROL", "plugin_type": "sim", "update_interval": 0.0,
              "reset": reset, "update": update}
    stackfunctions = {"LOC": ("LOC lat,lon[,sigma[m]] | LOC node | LOC DEL [i] | LOC MOVE i,lat,lon | "
                              "LOC VEL i,vx[m/s],vy[m/s] | LOC LIST", _cmd,
                              "Add, remove, move or list loss-of-control fields")}
    return config, stackfunctions
