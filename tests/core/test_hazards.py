"""The hazard field P_H = exp(-d^2 / 2 sigma^2) (docs/model.md#9-hazards) on its own: values, several hazards,
moving hazards, and the straight-path accumulation used by the return-home reward."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_server.core import terminal as T
from sim_server.core.config import HazardConfig
from sim_server.core.hazards import LOSS_OF_CONTROL, NOFLY, HazardSet, straight_path_hazard
from tests.core.simkit import make_sim, park, step

SIGMA = HazardConfig().sigma_m


def one_hazard(x: float = 0.0, y: float = 0.0, kind: int = LOSS_OF_CONTROL, episodes: int = 1) -> HazardSet:
    hz = HazardSet(episodes, 4)
    hz.add(0, kind, x, y, SIGMA)
    return hz


def at(hz: HazardSet, x: float, y: float, ep: int = 0, kind: int | None = None) -> float:
    return float(hz.field(np.array([ep]), np.array([x]), np.array([y]), kind=kind)[0])


def test_sigma_is_the_papers() -> None:
    assert SIGMA == 269.023


@pytest.mark.parametrize(
    ("d", "expected", "tol"),
    [
        (0.0, 1.0, 1e-15),
        (SIGMA, math.exp(-0.5), 1e-12),
        (483.0, 0.2, 2e-3),  # the no-fly threshold beta = 0.2 lies at about 483 m
        (1000.0, 0.001, 5e-5),  # the hazard radius: the field has all but vanished
    ],
)
def test_field_at_known_distances(d: float, expected: float, tol: float) -> None:
    hz = one_hazard(100.0, -50.0)
    for bearing in (0.0, 90.0, 217.0):  # isotropic
        r = math.radians(bearing)
        assert at(hz, 100.0 + d * math.sin(r), -50.0 + d * math.cos(r)) == pytest.approx(expected, abs=tol)


def test_field_is_the_formula_everywhere() -> None:
    hz = one_hazard(10.0, 20.0)
    rng = np.random.default_rng(1)
    p = rng.uniform(-1500, 1500, size=(50, 2))
    got = hz.field(np.zeros(50, dtype=int), p[:, 0], p[:, 1])
    d2 = (p[:, 0] - 10.0) ** 2 + (p[:, 1] - 20.0) ** 2
    np.testing.assert_allclose(got, np.exp(-d2 / (2 * SIGMA**2)), rtol=1e-12)
    assert np.all((got >= 0) & (got <= 1))


def test_nofly_threshold_distance() -> None:
    beta = HazardConfig().nofly_beta
    d_beta = SIGMA * math.sqrt(-2 * math.log(beta))
    assert d_beta == pytest.approx(483.0, abs=1.0)
    hz = one_hazard(kind=NOFLY)
    assert at(hz, d_beta - 1, 0) > beta > at(hz, d_beta + 1, 0)


def test_several_hazards_take_the_max() -> None:
    hz = HazardSet(1, 4)
    hz.add(0, LOSS_OF_CONTROL, 0.0, 0.0, SIGMA)
    hz.add(0, NOFLY, 600.0, 0.0, SIGMA)
    hz.add(0, LOSS_OF_CONTROL, 0.0, 900.0, 150.0)  # its own sigma
    pts = np.array([[0.0, 0.0], [250.0, 0.0], [350.0, 0.0], [600.0, 0.0], [0.0, 800.0], [300.0, 450.0]])
    got = hz.field(np.zeros(len(pts), dtype=int), pts[:, 0], pts[:, 1])
    singles = []
    for (cx, cy), sg in (((0.0, 0.0), SIGMA), ((600.0, 0.0), SIGMA), ((0.0, 900.0), 150.0)):
        d2 = (pts[:, 0] - cx) ** 2 + (pts[:, 1] - cy) ** 2
        singles.append(np.exp(-d2 / (2 * sg**2)))
    np.testing.assert_allclose(got, np.max(singles, axis=0), rtol=1e-12)
    # not the sum: between two equal hazards the field stays below 1
    assert got[2] < 1.0 and got[2] == pytest.approx(max(singles[0][2], singles[1][2]))
    # a kind filter sees only that kind
    assert at(hz, 600.0, 0.0, kind=LOSS_OF_CONTROL) == pytest.approx(math.exp(-(600.0**2) / (2 * SIGMA**2)))
    assert at(hz, 600.0, 0.0, kind=NOFLY) == 1.0


def test_off_hazards_are_ignored() -> None:
    hz = HazardSet(1, 4)
    a = hz.add(0, LOSS_OF_CONTROL, 0.0, 0.0, SIGMA)
    hz.add(0, NOFLY, 2000.0, 0.0, SIGMA)
    v0 = hz.version
    hz.remove(0, a)
    assert hz.version > v0
    assert at(hz, 0.0, 0.0) == pytest.approx(math.exp(-(2000.0**2) / (2 * SIGMA**2)), abs=1e-20)
    assert at(hz, 2000.0, 0.0) == 1.0
    hz.clear()
    assert at(hz, 2000.0, 0.0) == 0.0
    assert hz.field(np.zeros(3, dtype=int), np.zeros((3, 5)), np.zeros((3, 5))).shape == (3, 5)
    # a freed column is reused
    assert hz.add(0, NOFLY, 5.0, 5.0, SIGMA) == 0


def test_capacity_is_enforced() -> None:
    hz = HazardSet(1, 2)
    hz.add(0, 0, 0, 0, SIGMA)
    hz.add(0, 0, 1, 1, SIGMA)
    with pytest.raises(ValueError, match="capacity"):
        hz.add(0, 0, 2, 2, SIGMA)


def test_more_hazards_at_reset_than_an_episode_holds_is_a_config_error() -> None:
    from sim_server.core.errors import ConfigError
    from sim_server.core.tasks import task_config

    cfg = task_config("T3", **{"hazards.loss_of_control": 4, "hazards.nofly": 4})  # exactly the capacity: fine
    assert cfg.hazards.loss_of_control + cfg.hazards.nofly == cfg.hazards.max_hazards
    with pytest.raises(ConfigError, match="5 loss-of-control fields \\+ 4 no-fly zones at reset: more than the 8"):
        task_config("T3", **{"hazards.loss_of_control": 5, "hazards.nofly": 4})


def test_hazards_are_per_episode() -> None:
    hz = HazardSet(3, 4)
    hz.add(1, LOSS_OF_CONTROL, 0.0, 0.0, SIGMA)
    got = hz.field(np.array([0, 1, 2]), np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(got, [0.0, 1.0, 0.0])
    hz.add(2, NOFLY, 300.0, 0.0, SIGMA)
    got = hz.field(np.array([0, 1, 2, 2]), np.array([0.0, 0.0, 0.0, 300.0]), np.zeros(4))
    np.testing.assert_allclose(got, [0.0, 1.0, math.exp(-(300.0**2) / (2 * SIGMA**2)), 1.0])


def test_nearest() -> None:
    hz = HazardSet(1, 4)
    hz.add(0, NOFLY, 0.0, 0.0, SIGMA)
    hz.add(0, NOFLY, 1000.0, 0.0, SIGMA)
    hz.add(0, LOSS_OF_CONTROL, 300.0, 0.0, SIGMA)
    d, ph = hz.nearest(np.zeros(2, dtype=int), np.array([400.0, 900.0]), np.array([0.0, 0.0]), NOFLY)
    np.testing.assert_allclose(d, [400.0, 100.0])
    np.testing.assert_allclose(ph, np.exp(-(d**2) / (2 * SIGMA**2)))
    d, ph = hz.nearest(np.zeros(1, dtype=int), np.array([0.0]), np.array([0.0]), 5)  # no hazard of that kind
    assert np.isinf(d[0]) and ph[0] == 0.0


def test_moving_hazard_moves() -> None:
    hz = one_hazard(0.0, 0.0)
    hz.velocity[0, 0] = (10.0, -4.0)
    v0 = hz.version
    hz.move(5.0)
    np.testing.assert_allclose(hz.xy[0, 0], [50.0, -20.0])
    assert hz.version > v0
    assert at(hz, 50.0, -20.0) == 1.0
    hz.move(5.0)
    np.testing.assert_allclose(hz.xy[0, 0], [100.0, -40.0])
    still = one_hazard(3.0, 4.0)
    v1 = still.version
    still.move(5.0)  # nothing moves: no version bump, so cached fields stay valid
    assert still.version == v1 and tuple(still.xy[0, 0]) == (3.0, 4.0)


def test_moving_hazard_in_the_simulation() -> None:
    """A hazard given a velocity (``LOC VEL``) moves by v * decision interval every step."""
    sim = make_sim("T3", hazards=False)
    assert sim.stack("LOC 40.70,-74.00").ok
    h = int(np.flatnonzero(sim.hazards.on[0])[0])
    start = sim.hazards.xy[0, h].copy()
    assert sim.stack(f"LOC VEL {h},2,-3").ok
    for _ in range(4):
        step(sim)
    np.testing.assert_allclose(sim.hazards.xy[0, h], start + 4 * 5.0 * np.array([2.0, -3.0]), atol=1e-9)
    # the observation follows it: P_H at the vertiports is recomputed from the moved centre
    vp = sim._vertiport_hazard()[0]
    np.testing.assert_allclose(vp, sim.hazards.field(np.zeros(1, dtype=int), sim.vp_xy[None, :, 0],
                                                     sim.vp_xy[None, :, 1])[0])


def test_straight_path_accumulation() -> None:
    hz = HazardSet(2, 4)
    hz.add(0, LOSS_OF_CONTROL, 0.0, 0.0, SIGMA)
    ep = np.array([0, 0, 1])
    x0 = np.array([-5000.0, -5000.0, -5000.0])
    y0 = np.array([0.0, 3000.0, 0.0])
    x1 = np.array([5000.0, 5000.0, 5000.0])
    y1 = y0.copy()
    risk = straight_path_hazard(hz, ep, x0, y0, x1, y1, samples=33)
    # through the centre: the sum of the field at 33 evenly spaced points (one of them at the centre)
    u = np.linspace(-5000.0, 5000.0, 33)
    assert risk[0] == pytest.approx(np.exp(-(u**2) / (2 * SIGMA**2)).sum())
    assert risk[0] >= 1.0
    # 3 km off the hazard, and through the same place in another episode: no hazard
    assert risk[1] < 1e-20
    assert risk[2] == 0.0
    # well below the "carries no hazard" threshold off the centre line, above it near the centre
    eps = 1e-3
    far = straight_path_hazard(hz, np.array([0]), np.array([-5000.0]), np.array([1200.0]), np.array([5000.0]),
                               np.array([1200.0]))
    near = straight_path_hazard(hz, np.array([0]), np.array([-5000.0]), np.array([400.0]), np.array([5000.0]),
                                np.array([400.0]))
    assert far[0] < eps < near[0]


def test_placed_hazards_lie_on_network_nodes() -> None:
    """Training placement (random_node): every task from T3 puts one loss-of-control field and one no-fly zone
    on corridor-network nodes that are not vertiports; evaluation placement (busiest) is a fixed node."""
    sim = make_sim("T3")
    sc = sim.scenario
    on = np.flatnonzero(sim.hazards.on[0])
    assert sorted(sim.hazards.kind[0, on].tolist()) == [LOSS_OF_CONTROL, NOFLY]
    node_xy = {tuple(np.round(p, 6)) for p in sc.node_xy[sc.network_node_indices]}
    for h in on:
        assert tuple(np.round(sim.hazards.xy[0, h], 6)) in node_xy
        assert sim.hazards.sigma[0, h] == SIGMA
    a = make_sim("T3", seed=0, day=0, **{"hazards.placement": "busiest"})
    b = make_sim("T3", seed=5, day=9, **{"hazards.placement": "busiest"})
    loc = lambda s: s.hazards.xy[0][(s.hazards.kind[0] == LOSS_OF_CONTROL) & s.hazards.on[0]]  # noqa: E731
    np.testing.assert_array_equal(loc(a), loc(b))
    assert make_sim("T2").hazards.on.sum() == 0  # none before T3


def test_loss_of_control_draw_is_half_normal() -> None:
    """beta = |N(0, 0.07238^2)|: at the distance where P_H equals the standard deviation, a decision step ends
    P(|N| < 1) = 68.3 % of the flights there (a signed draw would end 84 %)."""
    n = 300
    sim = make_sim("T3", fleet=n, hazards=False)
    std = sim.config.hazards.loc_beta_std
    assert std == 0.07238
    d = SIGMA * math.sqrt(-2.0 * math.log(std))
    cx, cy = 0.0, -60000.0  # open water south of the region
    sim.hazards.add(0, LOSS_OF_CONTROL, cx, cy, SIGMA)
    for s in range(n):
        a = 2 * math.pi * s / n
        park(sim, s, x=cx + d * math.sin(a), y=cy + d * math.cos(a))
    r = step(sim)
    lost = np.mean(r.terminal == T.LOSS_OF_CONTROL)
    assert lost == pytest.approx(math.erf(1 / math.sqrt(2)), abs=0.08)
