"""tools/critic_gap.py: the discounted returns it scores the critics against, and its statistics on a real
(tiny) simulation — identical twin critics agree everywhere, and the tool refuses what it cannot read."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from agent_client.drl.sacd import SACD, Args
from sim_server.core.tasks import task_config
from tests.drl.drlkit import SMALL, TINY_SACD

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import critic_gap  # noqa: E402


def test_discounted_returns_run_backwards_through_a_flight() -> None:
    g = critic_gap.discounted_returns(np.array([1.0, 0.0, 2.0]), 0.5)
    np.testing.assert_allclose(g, [1.5, 1.0, 2.0])  # G2 = 2, G1 = 0 + 0.5 * 2, G0 = 1 + 0.5 * 1
    assert critic_gap.discounted_returns(np.array([]), 0.9).shape == (0,)


def test_identical_twins_agree_and_different_twins_disagree() -> None:
    cfg = task_config("T3", **SMALL)
    learner = SACD(Args(**{**TINY_SACD, "buffer_size": 100}), seed=0)
    out = critic_gap.measure(learner, cfg, days=[2_000_100])
    assert out["decisions"] > 500 and 0 < out["decisions_with_return"] <= out["decisions"]
    assert out["twin_disagreement_q"][1] > 0  # two initialisations
    assert 0.0 <= out["twins_pick_same_best"] <= 1.0 and 0.0 <= out["actor_greedy_is_critic_best"] <= 1.0
    q1, _ = learner.qf.state_dicts()
    learner.qf.load_state_dicts([q1, q1])
    same = critic_gap.measure(learner, cfg, days=[2_000_100])
    assert max(same["twin_disagreement_q"]) < 1e-6 < out["twin_disagreement_q"][0]  # float rounding of the stack
    assert same["twins_pick_same_best"] > 0.99 and same["gap_below_twin_disagreement"] < 0.01
    assert same["decisions"] > 500 and np.isfinite(same["critic_minus_return"]["rms"])
    assert 0.0 <= out["reached_vertiport"] <= 1.0 and out["flights"] > 0
    critic = critic_gap.measure(learner, cfg, days=[2_000_100], act="critic")
    assert critic["act"] == "critic" and critic["actor_greedy_is_critic_best"] < 1.0  # the untrained actor differs
    with pytest.raises(ValueError, match="actor or critic"):
        critic_gap.measure(learner, cfg, days=[2_000_100], act="q1")


def test_it_refuses_a_ppo_checkpoint_and_evaluation_days(capsys) -> None:
    with pytest.raises(SystemExit, match="d2mav-a"):
        critic_gap.learner_from_checkpoint("agent_client/drl/policies/d2mav-a.pt")
    assert critic_gap.main(["agent_client/drl/policies/sacd-a.pt", "--first", "1000000"]) == 2
    assert "validation days only" in capsys.readouterr().err
