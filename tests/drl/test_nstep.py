"""n-step returns for SACD-A: the accumulator against the definition over whole flights, and the learner's use."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from agent_client.drl.nstep import NStepReturns
from sim_server.core.actions import N_ACTIONS
from tests.drl.drlkit import TINY_SACD, stepper

GAMMA = 0.9  # far from 1, so a wrong power of γ shows


def _fly(n: int, steps: int, **overrides):
    """Random actions on a real stepper; returns the accumulator's rows and every flight's one-step trajectory."""
    st = stepper(episodes=2, **overrides)
    acc = NStepReturns(n, GAMMA, st.n_slots, st.obs.shape[1])
    rng = np.random.default_rng(1)
    rows = []
    flights: list[list[tuple]] = []
    current: dict[int, list[tuple]] = {}
    ended_slots: set[int] = set()
    relaunched = 0  # flights flown by a slot after an earlier flight of it ended
    for _ in range(steps):
        sb = st.step(rng.integers(0, N_ACTIONS, size=len(st.slots)))
        t = acc.push(sb)
        rows += list(zip(t.obs, t.actions, t.returns, t.next_obs, t.done, t.discount, strict=True))
        for i, s in enumerate(sb.slots):
            if int(s) not in current and int(s) in ended_slots:
                relaunched += 1
            current.setdefault(int(s), []).append((sb.obs[i], sb.actions[i], float(sb.reward[i]), sb.next_obs[i],
                                                   bool(sb.done[i])))
            if sb.ended[i]:
                flights.append(current.pop(int(s)) + ["ended"])
                ended_slots.add(int(s))
    flights += [f + ["flying"] for f in current.values()]
    return rows, flights, relaunched


def _definition(n: int, flights: list[list[tuple]]) -> list[tuple]:
    """(obs, a, Σ_{k<m} γ^k r_{t+k}, s_{t+m}, done, γ^m) for every t of every flight, m = min(n, steps left)."""
    out = []
    for f in flights:
        state, f = f[-1], f[:-1]
        L = len(f)
        for t in range(L):
            m = min(n, L - t)
            if m < n and state == "flying":
                continue  # its return is not complete yet
            ret = sum(GAMMA ** k * f[t + k][2] for k in range(m))
            last = f[t + m - 1]
            out.append((f[t][0], f[t][1], ret, last[3], float(last[4] and t + m == L), GAMMA ** m))
    return out


def _key(row: tuple) -> bytes:
    return row[0].tobytes() + np.int64(row[1]).tobytes() + row[3].tobytes()


@pytest.mark.parametrize(("n", "turnaround_s"), [(1, None), (3, None), (8, None), (4, 0.0)])
def test_rows_are_the_definition_over_whole_flights(n: int, turnaround_s: float | None) -> None:
    # a 36-step window: flights end at vertiports, by energy and at the window's end (truncated, done = 0);
    # with no turnaround a slot's next flight departs in the step its last one ended: never summed together
    extra = {} if turnaround_s is None else {"traffic.turnaround_s": turnaround_s}
    rows, flights, relaunched = _fly(n, 80, **{"traffic.window_h": 0.05, **extra})
    if turnaround_s is not None:
        assert relaunched > 0
    want = _definition(n, flights)
    assert len(rows) == len(want) > 100
    # the same traffic day can be drawn for both episodes: match rows as a multiset
    got: dict[bytes, list[tuple]] = defaultdict(list)
    for r in rows:
        got[_key(r)].append(r)
    dones = 0
    for w in want:
        candidates = got[_key(w)]
        match = next((r for r in candidates if r[2] == pytest.approx(w[2], rel=1e-5, abs=1e-7)
                      and r[4] == w[4] and r[5] == pytest.approx(w[5], rel=1e-6)), None)
        assert match is not None, "a transition of the definition is missing or wrong"
        candidates[:] = [r for r in candidates if r is not match]
        dones += int(w[4])
    assert dones > 0  # real terminals were among them
    assert {round(float(r[5]), 6) for r in rows} <= {round(GAMMA ** m, 6) for m in range(1, n + 1)}


def test_refuses_a_nonpositive_n() -> None:
    with pytest.raises(ValueError, match="n_step must be >= 1"):
        NStepReturns(0, GAMMA, 4, 128)


def test_the_learner_stores_n_step_rows_with_their_discount() -> None:
    from agent_client.drl.sacd import SACD, Args

    st = stepper(episodes=2)
    lr = SACD(Args(**{**TINY_SACD, "n_step": 4, "learning_starts": 10_000}), seed=0)
    lr.iterate(st)
    b = lr.buffer
    disc = b.discounts[:b.size]
    assert b.size > 0 and lr.env_steps > b.size  # the last 3 steps of every flying slot are still pending
    assert lr.env_steps - b.size <= 3 * st.n_slots
    np.testing.assert_allclose(np.unique(disc), [0.99 ** 4], rtol=1e-6)  # nobody has landed in 8 steps
    # one-step rows keep γ itself
    one = SACD(Args(**{**TINY_SACD, "learning_starts": 10_000}), seed=0)
    one.iterate(stepper(episodes=2))
    assert one.buffer.size == one.env_steps
    np.testing.assert_allclose(one.buffer.discounts[:one.buffer.size], 0.99, rtol=1e-6)
    with pytest.raises(ValueError, match="n_step must be >= 1"):
        SACD(Args(**{**TINY_SACD, "n_step": 0}), seed=0)


def test_the_target_bootstraps_with_each_row_s_discount() -> None:
    import torch

    from agent_client.drl.sacd import SACD, Args

    st = stepper(episodes=1)
    x = st.obs[:1].repeat(64, axis=0)  # one row, many times: every sampled batch is that row
    losses = {}
    for disc in (0.0, 0.99):
        lr = SACD(Args(**{**TINY_SACD, "learning_starts": 1}), seed=0)
        lr.buffer.add(x, np.full(64, 3), np.full(64, 0.25, np.float32), x, np.zeros(64, np.float32), disc)
        with torch.no_grad():
            q1 = float(lr.qf(torch.as_tensor(x[:1]))[0, 0, 3])
        losses[disc] = lr.update()["losses/qf1_loss"]
        if disc == 0.0:  # no bootstrap: the target is the row's return alone
            assert losses[disc] == pytest.approx((q1 - 0.25) ** 2, rel=1e-5)
    assert losses[0.99] != pytest.approx(losses[0.0], rel=1e-3)
