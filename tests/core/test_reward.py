"""Every reward term (docs/model.md#11-reward) on a constructed case, and which terms each curriculum task switches on.

terms columns: energy, hazard, vertiport, population, step (Omega), action (R(a)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plugins.ballistic import BallisticConfig
from sim_server.core import terminal as T
from sim_server.core.actions import NO_ACTION, USE_ROUTE, Reroute
from sim_server.core.config import RewardConfig
from sim_server.core.hazards import LOSS_OF_CONTROL, NOFLY
from sim_server.core.metrics import flight_records
from sim_server.core.rewards import population_penalty
from sim_server.core.simulation import REWARD_TERMS
from tests.core.simkit import OPEN_XY, make_sim, park, run_until_end, step, toward

E, H, V, P, OMEGA, A = (REWARD_TERMS.index(n) for n in ("energy", "hazard", "vertiport", "population", "step",
                                                        "action"))
RC = RewardConfig()
SIGMA = 269.023


def omega(rho: float) -> float:
    return RC.step * (math.exp(-4.0 * rho / RC.d_max_m) if rho <= RC.d_max_m else math.exp(-4.0))


def test_parameters_are_the_papers() -> None:
    assert (RC.energy_depleted, RC.energy_low, RC.energy_low_kwh) == (-2.0, -0.0015, 90.0)
    assert (RC.hazard_triggered, RC.hazard_near) == (-0.24, -0.12)
    assert (RC.vertiport_destination, RC.vertiport_alternate, RC.vertiport_departure) == (1.0, 0.5, 0.5)
    assert RC.return_home_energy_scale_kwh == 1000.0
    assert (RC.population_b, RC.step, RC.d_max_m, RC.action_penalty, RC.delta_p_max) == (
        0.001, -0.0001, 647_391.47, -0.001, -0.00015)
    assert REWARD_TERMS == ("energy", "hazard", "vertiport", "population", "step", "action")


# -- delta T_energy --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("energy", "expected"), [(80.0, -0.0015), (89.9, -0.0015), (95.0, 0.0), (200.0, 0.0)])
def test_energy_low(energy: float, expected: float) -> None:
    sim = make_sim("T2")
    park(sim, energy=energy, power=1.0)  # 1 kW: E barely moves in a step
    r = step(sim)
    assert r.terms[0, E] == expected
    assert r.terminal[0] == -1


def test_energy_depleted() -> None:
    sim = make_sim("T2")
    park(sim, energy=0.05)  # 0.5 s of flight
    r = step(sim)
    assert r.terminal[0] == T.OUT_OF_ENERGY
    assert r.terms[0, E] == -2.0  # -2 only, not -2 plus the low-energy penalty
    assert r.reward[0] == pytest.approx(r.terms[0].sum())


def test_energy_term_off_in_t1() -> None:
    sim = make_sim("T1")
    park(sim, energy=50.0, power=1.0)
    assert step(sim).terms[0, E] == 0.0
    sim = make_sim("T1")
    park(sim, energy=0.05)
    r = step(sim)
    assert r.terminal[0] == T.OUT_OF_ENERGY and r.terms[0, E] == 0.0


# -- delta T_H -------------------------------------------------------------------------------------------------


def _near_hazard(task: str, kind: int, dist: float, seed: int = 0):
    sim = make_sim(task, hazards=False, seed=seed)
    park(sim)  # hovering: tas 0
    sim.hazards.add(0, kind, OPEN_XY[0], OPEN_XY[1] + dist, SIGMA)
    return sim, step(sim)


def test_hazard_near_but_not_triggered() -> None:
    sim, r = _near_hazard("T3", NOFLY, 800.0)  # P_H = 0.012 <= beta_no-fly = 0.2
    assert r.terminal[0] == -1
    assert r.terms[0, H] == -0.12


def test_hazard_triggered_nofly() -> None:
    sim, r = _near_hazard("T3", NOFLY, 300.0)  # P_H = 0.54 > 0.2
    assert r.terminal[0] == T.NO_FLY
    assert r.terms[0, H] == -0.24


def test_hazard_triggered_loss_of_control() -> None:
    sim, r = _near_hazard("T3", LOSS_OF_CONTROL, 0.0)  # P_H = 1 > beta, always
    assert r.terminal[0] == T.LOSS_OF_CONTROL
    assert r.terms[0, H] == -0.24


def test_loss_of_control_edge_of_field() -> None:
    """At 950 m P_H = 0.002: beta mostly exceeds it (-0.12), sometimes not (-0.24 and the flight ends);
    the term always matches the outcome."""
    outcomes = []
    for seed in range(12):
        sim, r = _near_hazard("T3", LOSS_OF_CONTROL, 950.0, seed=seed)
        lost = r.terminal[0] == T.LOSS_OF_CONTROL
        assert r.terms[0, H] == (-0.24 if lost else -0.12)
        outcomes.append(lost)
    assert not all(outcomes)


def test_no_hazard_term_beyond_the_radius() -> None:
    for kind in (NOFLY, LOSS_OF_CONTROL):
        _, r = _near_hazard("T3", kind, 1050.0)
        assert r.terms[0, H] == 0.0 and r.terminal[0] == -1


def test_hazard_term_off_before_t3() -> None:
    _, r = _near_hazard("T2", NOFLY, 800.0)
    assert r.terms[0, H] == 0.0


# -- delta T_vertiport -----------------------------------------------------------------------------------------


def _arrive(task: str, vp: int, origin: int, destination: int, energy: float = 200.0, tas: float = 40.0,
            hazard_at: tuple[float, float] | None = None):
    """Fly a heading at ``vp`` from 700 m south of it; the flight's origin and destination as given."""
    sim = make_sim(task, hazards=False)
    x, y, h = toward(sim, vp, 700.0)
    park(sim, x=x, y=y, hdg=h, tas=tas, energy=energy, origin=origin, destination=destination)
    if hazard_at is not None:
        sim.hazards.add(0, LOSS_OF_CONTROL, hazard_at[0], hazard_at[1], SIGMA)
    code, res = run_until_end(sim)
    return sim, code, res[-1]


JRB, JFK, LGA = 0, 3, 4


def test_destination_reward() -> None:
    _, code, r = _arrive("T1", JFK, origin=JRB, destination=JFK)
    assert code == T.DESTINATION
    assert r.terms[0, V] == 1.0


def test_alternate_reward() -> None:
    _, code, r = _arrive("T1", LGA, origin=JRB, destination=JFK)
    assert code == T.ALTERNATE
    assert r.terms[0, V] == 0.5


def test_return_home_when_it_could_have_gone_on() -> None:
    """Enough energy for the straight path to the destination, and no hazard on it: -E/1000."""
    sim, code, r = _arrive("T1", JRB, origin=JRB, destination=JFK, energy=200.0)
    assert code == T.DEPARTURE
    e_end = sim.log.columns()["energy_end"][-1]
    assert 199.0 < e_end < 200.0
    assert r.terms[0, V] == pytest.approx(-e_end / 1000.0)


def test_return_home_without_the_energy_to_go_on() -> None:
    """E/E_dot (< 50 s) is less than the straight flight to JFK (about 20 km at 40 m/s): 0.5."""
    sim, code, r = _arrive("T1", JRB, origin=JRB, destination=JFK, energy=5.0)
    assert code == T.DEPARTURE
    st = sim.state
    assert st.energy[0] / (st.power[0] / 3600.0) < np.hypot(*(sim.vp_xy[JFK] - [st.x[0], st.y[0]])) / 40.0
    assert r.terms[0, V] == 0.5


def test_return_home_with_a_hazard_on_the_straight_path() -> None:
    mid = tuple((np.asarray(toward(make_sim("T1"), JRB, 700.0)[:2]) + make_sim("T1").vp_xy[JFK]) / 2)
    sim, code, r = _arrive("T3", JRB, origin=JRB, destination=JFK, energy=200.0, hazard_at=mid)
    assert code == T.DEPARTURE
    assert r.terms[0, V] == 0.5


def test_no_vertiport_term_without_a_vertiport() -> None:
    sim = make_sim("T1")
    park(sim, tas=40.0)
    assert step(sim).terms[0, V] == 0.0


# -- delta T_population ----------------------------------------------------------------------------------------

MIDTOWN = (0.0, 0.0)  # the scenario centre, Midtown Manhattan: hundreds of people per 100 m bin


def _deplete_over_people(task: str):
    sim = make_sim(task, hazards=False)
    park(sim, x=MIDTOWN[0], y=MIDTOWN[1], hdg=45.0, tas=40.0, energy=0.05)
    return sim, step(sim)


def test_population_penalty_on_depletion() -> None:
    sim, r = _deplete_over_people("T5")
    assert r.terminal[0] == T.OUT_OF_ENERGY
    st = sim.state
    p_c, p_p = float(st.p_casualty[0]), float(st.p_people[0])
    assert p_c > 0
    assert p_p == pytest.approx(BallisticConfig().casualty_area_m2 / 10_000.0)  # A_c / A_bin, docs/ground_risk.md
    expected = float(population_penalty(p_c, p_p, RC.population_b))
    assert r.terms[0, P] == pytest.approx(expected, rel=1e-12)
    assert -1.0 <= r.terms[0, P] < 0.0
    # the stored P_c is the flight's terminal P_c in the metrics
    assert flight_records(sim)[-1]["p_casualty"] == pytest.approx(p_c)
    # the intended log-scaled form: -log(1 + x/b) / log(1 + 1/b)
    x = p_c * p_p
    assert expected == pytest.approx(-math.log(1 + x / 0.001) / math.log(1 + 1 / 0.001))


def test_population_penalty_bounds() -> None:
    assert population_penalty(0.0, 0.5) == 0.0
    assert population_penalty(1.0, 1.0) == pytest.approx(-1.0)
    xs = np.linspace(0, 1, 11)
    v = population_penalty(xs, 1.0)
    assert np.all(np.diff(v) < 0) and np.all((v >= -1) & (v <= 0))
    assert float(population_penalty(0.5, 0.01)) == pytest.approx(-math.log(1 + 0.005 / 0.001) / math.log(1001))


def test_population_term_only_on_depletion_and_only_in_t5() -> None:
    _, r = _deplete_over_people("T4")
    assert r.terminal[0] == T.OUT_OF_ENERGY and r.terms[0, P] == 0.0
    sim = make_sim("T5", hazards=False)
    park(sim, x=MIDTOWN[0], y=MIDTOWN[1], tas=40.0)
    r = step(sim)
    assert sim.state.p_casualty[0] > 0  # observed every step ...
    assert r.terms[0, P] == 0.0  # ... but penalised only when the energy runs out
    _, code, r = _arrive("T5", JFK, origin=JRB, destination=JFK)
    assert code == T.DESTINATION and r.terms[0, P] == 0.0


# -- Omega -----------------------------------------------------------------------------------------------------


def test_step_penalty_formula() -> None:
    sim = make_sim("T1")
    park(sim, tas=40.0)
    st = sim.state
    for _ in range(3):
        r = step(sim)
        tgt = int(st.target[0])
        rho = float(np.hypot(sim.vp_xy[tgt, 0] - st.x[0], sim.vp_xy[tgt, 1] - st.y[0]))
        assert r.terms[0, OMEGA] == pytest.approx(omega(rho), rel=1e-12)
        assert -1e-4 < r.terms[0, OMEGA] < 0  # the documented sign: delta_step = -0.0001 makes it a penalty


def test_step_penalty_beyond_d_max() -> None:
    sim = make_sim("T1")
    park(sim, x=700_000.0, y=0.0, tas=40.0)
    r = step(sim)
    assert r.terms[0, OMEGA] == pytest.approx(RC.step * math.exp(-4.0), rel=1e-12)


def test_step_penalty_sign_follows_the_spec() -> None:
    """docs/model.md#11-reward: Omega = delta_step * exp(-4 rho / d_max) with delta_step = -0.0001, always <= 0. With
    that sign its magnitude is largest at the destination (-1e-4) and falls to -1.8e-6 far away; the paper's printed
    -delta_step would make it a bonus growing towards the destination (docs/model.md)."""
    far = make_sim("T1")
    park(far, x=-30000.0, y=-40000.0)
    near = make_sim("T1")
    x, y, _ = toward(near, int(near.state.target[0]), 2000.0)
    park(near, x=x, y=y)
    o_near, o_far = step(near).terms[0, OMEGA], step(far).terms[0, OMEGA]
    assert o_near < o_far < 0.0


# -- R(a) ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("action", "penalty"), [(0, -0.001), (1, -0.001), (2, -0.001), (3, -0.001), (4, -0.001),
                                                  (NO_ACTION, 0.0), (USE_ROUTE, 0.0), (-1, 0.0)])
def test_action_penalty(action: int, penalty: float) -> None:
    sim = make_sim("T1")
    park(sim, tas=40.0)
    r = step(sim, action)
    assert r.terms[0, A] == penalty


def test_action_penalty_for_a_reroute_and_not_for_a_continuing_turn() -> None:
    sim = make_sim("T1")
    park(sim, tas=40.0)
    assert step(sim, -1, {0: Reroute(JFK, np.zeros((0, 2)))}).terms[0, A] == -0.001
    assert step(sim).terms[0, A] == 0.0
    step(sim, 4)
    assert step(sim).terms[0, A] == 0.0  # the turn goes on, but the agent chose no_action


def test_use_route_from_heading_mode_is_free() -> None:
    sim = make_sim("T1", seed=0)
    step(sim, 2)
    r = step(sim, USE_ROUTE)
    assert r.terms[0, A] == 0.0
    assert sim.state.n_actions[0] == 2  # it counts as a contingency action in the metrics


# -- the sum, and the terms per task ---------------------------------------------------------------------------


def test_reward_is_the_sum_of_terms_and_accumulates() -> None:
    sim = make_sim("T5", fleet=3, window_h=0.25, seed=3, **{"energy.initial_kwh": (20.0, 60.0)})
    total = np.zeros(sim.state.n)
    finished = []
    while not sim.done.all():
        a = np.where(np.arange(sim.state.n) == sim.k % 3, 4 if sim.k % 7 == 0 else -1, -1)
        r = step(sim, a)
        np.testing.assert_allclose(r.reward, r.terms.sum(axis=1))
        assert np.all(r.reward[~r.acted] == 0.0)
        total += r.reward
        for s in np.flatnonzero(r.terminal >= 0):
            finished.append(total[s])
            total[s] = 0.0
    np.testing.assert_allclose(sim.log.columns()["reward"], finished, rtol=1e-12)


TASK_TERMS = {  # energy, hazard, population
    "T1": (False, False, False),
    "T2": (True, False, False),
    "T3": (True, True, False),
    "T4": (True, True, False),
    "T5": (True, True, True),
}


@pytest.mark.parametrize("task", sorted(TASK_TERMS))
def test_terms_per_task(task: str) -> None:
    rc = make_sim(task).config.reward
    assert (rc.use_energy, rc.use_hazard, rc.use_population) == TASK_TERMS[task]
    assert rc.use_vertiport and rc.use_step and rc.use_action and not rc.use_population_step


def test_switched_off_terms_stay_zero_over_an_episode() -> None:
    sim = make_sim("T1", fleet=3, window_h=0.25, **{"energy.initial_kwh": (20.0, 40.0)})
    while not sim.done.all():
        r = step(sim, 4 if sim.k % 5 == 0 else -1)
        assert np.all(r.terms[:, [E, H, P]] == 0.0)


def test_casualty_probability_is_refreshed_every_step() -> None:
    """P_c (observed) follows the aircraft: the ground-risk plugin updates it at every decision step."""
    sim = make_sim("T5", hazards=False)
    park(sim, x=-4000.0, y=0.0, hdg=90.0, tas=60.0)  # from the Hudson east across Midtown
    seen = []
    for _ in range(20):
        step(sim)
        seen.append(float(sim.state.p_casualty[0]))
        assert sim.observe()[0, 6] == pytest.approx(seen[-1], rel=1e-6)
    assert len(set(seen)) >= 15


def test_population_step_term_when_switched_on() -> None:
    sim = make_sim("T5", hazards=False, **{"reward.use_population_step": True})
    park(sim, x=MIDTOWN[0], y=MIDTOWN[1], tas=40.0)
    r = step(sim)
    assert r.terms[0, P] == pytest.approx(RC.delta_p_max * sim.state.p_casualty[0])
