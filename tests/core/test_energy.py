"""The linear energy model and the battery plugin: endurance, consumption, failures.

The model: docs/model.md#7-energy-and-battery.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_server.core import terminal as T
from sim_server.core.config import EnergyConfig
from sim_server.core.features import INDEX
from sim_server.core.metrics import flight_records
from tests.core.simkit import make_sim, park, run_until_end, step

BASE_KW = EnergyConfig().base_power_kw


def flying_battery(e0: float, life: float, **kw):
    sim = make_sim("T1", window_h=0.75, **{"energy.initial_kwh": (e0, e0), "battery.life_cycle_factor": (life, life)},
                   **kw)
    st = sim.state
    park(sim, hdg=180.0, tas=50.0, energy=float(st.energy[0]))  # straight south, away from every vertiport
    return sim


def test_base_power_is_calibrated() -> None:
    assert BASE_KW == 366.0
    assert EnergyConfig().initial_kwh == (20.0, 250.0)


@pytest.mark.parametrize(("e0", "life", "minutes"), [(20.0, 1.6, 2.0), (250.0, 1.0, 41.0)])
def test_endurance_spans_2_to_41_minutes(e0: float, life: float, minutes: float) -> None:
    sim = flying_battery(e0, life)
    st = sim.state
    assert st.energy[0] == e0
    assert st.power[0] == pytest.approx(BASE_KW * life)
    code, _ = run_until_end(sim)
    assert code == T.OUT_OF_ENERGY
    rec = flight_records(sim)[-1]
    assert rec["terminal"] == "out_of_energy"
    exact = e0 / (BASE_KW * life) * 3600.0
    # the flight ends at the first physics step (1 s) at which E reaches 0
    assert math.ceil(exact - 1e-6) == rec["time_in_flight_s"]
    assert rec["time_in_flight_s"] / 60.0 == pytest.approx(minutes, abs=0.1)
    assert rec["energy_end_kwh"] == 0.0  # clamped at zero, never negative


def test_consumption_is_linear_and_observable() -> None:
    sim = flying_battery(200.0, 1.25)
    st = sim.state
    p = BASE_KW * 1.25
    obs = sim.observe()[0]
    assert obs[INDEX["energy"]] == pytest.approx(200.0)
    assert obs[INDEX["energy_rate"]] == pytest.approx(p / 3600.0)  # E_dot [kWh/s]
    for k in range(1, 8):
        step(sim)
        assert st.energy[0] == pytest.approx(200.0 - p * 5.0 * k / 3600.0, rel=1e-12)
    # E / E_dot is the remaining flight time
    o = sim.observe()[0]
    remaining = o[INDEX["energy"]] / o[INDEX["energy_rate"]]
    assert remaining == pytest.approx(st.energy[0] / p * 3600.0, rel=1e-5)


def test_idle_slots_use_no_energy() -> None:
    sim = make_sim("T1", fleet=2, depart_now=False, **{"traffic.first_departure_spread_s": 300.0})
    st = sim.state
    idle = np.flatnonzero(~st.active)
    assert len(idle)
    e = st.energy[idle].copy()
    step(sim)
    still = idle[~sim.state.active[idle]]
    np.testing.assert_array_equal(st.energy[still], e[np.isin(idle, still)])


def test_life_cycle_factor_in_range() -> None:
    sim = make_sim("T2", fleet=20, window_h=1.0)
    lc = sim.flights.life_cycle
    assert lc.min() >= 1.0 and lc.max() <= 1.6 and lc.std() > 0.05
    np.testing.assert_allclose(sim.state.power[sim.state.active],
                               BASE_KW * lc[sim.state.flight[sim.state.active]])


def test_batfail_command_ends_the_flight_as_out_of_energy() -> None:
    sim = flying_battery(250.0, 1.0)
    for _ in range(3):
        step(sim)
    t_fail = sim.t
    res = sim.stack("BATFAIL AC000")
    assert res.ok, res.message
    code, _ = run_until_end(sim)
    assert code == T.OUT_OF_ENERGY
    rec = flight_records(sim)[-1]
    assert rec["terminal"] == "out_of_energy"
    assert rec["t_end_s"] == t_fail + 1.0  # at the next physics step, far short of its 41 min
    assert rec["energy_end_kwh"] == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plugin_failure_probability_one(seed: int) -> None:
    """failure_probability = 1: every flight's battery fails at a uniform time within its endurance; the flight
    ends there as out_of_energy (not later, and not at the end of its endurance)."""
    sim = make_sim("T2", seed=seed, window_h=1.0, **{"battery.failure_probability": 1.0})
    fl = sim.flights
    endurance = fl.energy_kwh / (BASE_KW * fl.life_cycle) * 3600.0
    assert np.all(np.isfinite(fl.fail_after_s))
    assert np.all((fl.fail_after_s >= 0) & (fl.fail_after_s <= endurance))
    st = sim.state
    f = int(st.flight[0])
    park(sim, hdg=180.0, tas=50.0, energy=float(st.energy[0]), no_failure=False)
    code, _ = run_until_end(sim)
    assert code == T.OUT_OF_ENERGY
    rec = flight_records(sim)[-1]
    assert rec["t_end_s"] == math.ceil(fl.fail_after_s[f] - 1e-9)
    assert rec["t_end_s"] < endurance[f]
    assert rec["energy_end_kwh"] == 0.0


def test_failure_probability_per_task() -> None:
    assert np.all(np.isinf(make_sim("T1", fleet=10).flights.fail_after_s))
    fails = [np.isfinite(make_sim("T2", fleet=100, window_h=3.0, seed=s).flights.fail_after_s).mean()
             for s in range(3)]
    assert 0.005 < np.mean(fails) < 0.04  # 2 %
    assert np.all(np.isinf(make_sim("T2", fleet=10, **{"battery.failure_probability": 0.0}).flights.fail_after_s))


def test_failure_draws_do_not_move_traffic() -> None:
    """The battery stream is its own: switching failures on changes no flight of the traffic day."""
    a = make_sim("T2", fleet=10, **{"battery.failure_probability": 0.0})
    b = make_sim("T2", fleet=10, **{"battery.failure_probability": 1.0})
    for k in ("aircraft", "departure_s", "origin", "destination", "energy_kwh", "life_cycle"):
        np.testing.assert_array_equal(getattr(a.flights, k), getattr(b.flights, k))
