"""Transitions from the core: done vs truncated, and never a bootstrap across two flights of one slot."""

from __future__ import annotations

import numpy as np

from sim_server.core.actions import NO_ACTION
from sim_server.core.features import normalise
from sim_server.core.terminal import OUT_OF_ENERGY, WINDOW_END
from tests.drl.drlkit import stepper


def test_one_row_per_flying_aircraft() -> None:
    st = stepper()
    for _ in range(3):
        slots, obs = st.slots.copy(), st.obs.copy()
        sb = st.step(np.full(len(slots), NO_ACTION))
        np.testing.assert_array_equal(sb.slots, slots)
        np.testing.assert_array_equal(sb.obs, obs)
        assert sb.next_obs.shape == obs.shape and np.isfinite(sb.reward).all()
        cont = ~sb.ended
        pos = np.searchsorted(st.slots, sb.slots[cont])
        np.testing.assert_array_equal(sb.next_obs[cont], st.obs[pos])  # s_{t+1} is the next decision's s_t


def test_window_end_is_truncation_with_final_observation() -> None:
    st = stepper(**{"traffic.window_h": 0.05})  # 36 decision steps
    last = None
    while st.episodes_done == 0:
        k = st.sim.k
        sb = st.step(np.full(len(st.slots), NO_ACTION))
        last = (k, sb)
    k, sb = last
    assert k + 1 == st.sim.horizon_k  # the step that closed the window
    cut = sb.terminal == WINDOW_END
    assert cut.any()
    assert sb.truncated[cut].all() and not sb.done[cut].any()
    assert (np.abs(sb.next_obs[cut]).sum(axis=1) > 0).all()  # the flights' final observations
    assert st.sim.k == 0 and len(st.slots)  # reset on new days


def test_same_step_departure_is_done_with_zero_next_obs() -> None:
    st = stepper(**{"traffic.turnaround_s": 0.0})
    sim = st.sim
    s = int(next(s for s in st.slots if sim.state.next_flight[s] >= 0))
    nxt = int(sim.state.next_flight[s])
    sim.flights.departure_s[nxt] = 0.0  # due at once
    sim.state.energy[s] = 1e-12  # and the current flight ends this step
    sim.energy_changed()
    sb = st.step(np.full(len(st.slots), NO_ACTION))
    i = int(np.flatnonzero(sb.slots == s)[0])
    assert sb.terminal[i] == OUT_OF_ENERGY and sb.done[i] and not sb.truncated[i]
    assert not sb.next_obs[i].any()  # nothing to bootstrap from...
    assert s in st.slots and int(sim.state.flight[s]) == nxt  # ...although the slot flies its next flight
    assert st.obs[np.searchsorted(st.slots, s)].any()
    assert not np.array_equal(normalise(sim.observe_slots(np.array([s])))[0], sb.next_obs[i])
