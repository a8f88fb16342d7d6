"""The fused computations of the learners and agents compute what the plain modules compute.

* the stacked twin critics (:class:`TwinSoftQNetwork`) give the Q-values and gradients of two separate
  :class:`SoftQNetwork` with the same weights, and read and write the two-network checkpoint layout
  (weights and the critic optimiser's state);
* the shipped SACD-A checkpoint loads into the learner and into an agent, which act as the actor with those
  weights does;
* :class:`GreedyPolicy` (the agents' fast path) gives the logits of ``policy.logits`` bit for bit.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
import torch

from agent_client.agents import AgentContext, make_agent
from agent_client.drl.agents import load_checkpoint, policy_from_checkpoint, shipped_policy
from agent_client.drl.inference import GreedyPolicy
from agent_client.drl.sacd import SACD, Actor, Args, SoftQNetwork, TwinSoftQNetwork, stacked_optimizer_state
from agent_client.local import observation_batch
from sim_server.core.actions import NO_ACTION
from sim_server.core.features import normalise
from tests.drl.drlkit import stepper

SMALL = {"embed_dim": 16, "num_heads": 2, "hidden_dim": 32}


@lru_cache(maxsize=1)
def _traffic() -> np.ndarray:
    st = stepper("T3")
    for _ in range(30):
        st.step(np.full(len(st.slots), NO_ACTION))
    return np.array(st.obs, dtype=np.float32)


def _observations() -> np.ndarray:
    """Normalised observations of real traffic (T3: hazards), plus an idle (all-zero) row and a row whose
    vertiport tokens are all padding."""
    obs = _traffic()
    extra = np.zeros((2, obs.shape[1]), dtype=np.float32)
    extra[1, :40] = obs[0, :40]
    return np.concatenate([obs, extra])


def _two_critics(twin: TwinSoftQNetwork) -> list[SoftQNetwork]:
    nets = [SoftQNetwork(**SMALL) for _ in range(2)]
    for net, sd in zip(nets, twin.state_dicts(), strict=True):
        net.load_state_dict(sd)
    return nets


def test_stacked_twin_critics_are_two_critics() -> None:
    torch.manual_seed(3)
    twin = TwinSoftQNetwork(**SMALL)
    nets = _two_critics(twin)
    obs = torch.as_tensor(_observations())
    q = twin(obs)
    assert q.shape == (2, len(obs), 7)
    for i, net in enumerate(nets):
        torch.testing.assert_close(q[i], net(obs), rtol=1e-5, atol=1e-6)
    # the gradients of a loss on both, per network
    w = torch.randn_like(q)
    (q * w).sum().backward()
    (sum((net(obs) * w[i]).sum() for i, net in enumerate(nets))).backward()
    for i, net in enumerate(nets):
        for name, p in net.named_parameters():
            stacked = twin.head if name.startswith("head.") else None
            g = (getattr(stacked, name.split(".")[1]).grad if stacked is not None
                 else twin.encoder.p(name[len("encoder."):]).grad)[i]
            torch.testing.assert_close(g, p.grad, rtol=1e-4, atol=1e-6, msg=name)


def test_stacked_critics_read_and_write_the_two_network_layout() -> None:
    torch.manual_seed(4)
    a, b = SoftQNetwork(**SMALL), SoftQNetwork(**SMALL)
    twin = TwinSoftQNetwork(**SMALL)
    twin.load_state_dicts([a.state_dict(), b.state_dict()])
    for net, sd in zip((a, b), twin.state_dicts(), strict=True):
        assert sd.keys() == net.state_dict().keys()
        assert all(torch.equal(sd[k], v) for k, v in net.state_dict().items())
    # the critic optimiser of an old last.pt (one Adam over qf1's then qf2's parameters), restacked
    obs = torch.as_tensor(_observations()[:16])
    old = torch.optim.Adam(list(a.parameters()) + list(b.parameters()), lr=1e-3)
    (a(obs).square().mean() + b(obs).square().mean()).backward()
    old.step()
    new = torch.optim.Adam(twin.parameters(), lr=1e-3)
    new.load_state_dict(stacked_optimizer_state(old.state_dict(), new, 2))
    names = [n for n, _ in a.named_parameters()]
    for i, p in enumerate(twin.parameters()):
        st = new.state[p]
        for j, net in enumerate((a, b)):
            want = old.state[dict(net.named_parameters())[names[i]]]
            assert torch.equal(st["exp_avg"][j], want["exp_avg"]) and torch.equal(st["exp_avg_sq"][j],
                                                                                 want["exp_avg_sq"])
        assert float(st["step"]) == 1.0
    assert stacked_optimizer_state(new.state_dict(), new, 2) == new.state_dict()  # the new layout: as it is


def test_shipped_sacd_policy_loads_and_acts_as_its_actor() -> None:
    ckpt = load_checkpoint(shipped_policy("sacd-a"))
    actor = Actor(**ckpt["model"])
    actor.load_state_dict(ckpt["policy"])
    actor.eval()
    learner = SACD(Args(buffer_size=10, **ckpt["model"]), seed=0)
    learner.load_weights(ckpt["weights"])
    st = stepper("T3")
    for _ in range(30):
        st.step(np.full(len(st.slots), NO_ACTION))
    batch = observation_batch(st.sim, st.sim.active_slots)
    obs = torch.as_tensor(normalise(batch.obs))
    with torch.no_grad():
        want = actor.encoder.forward_reference(obs)  # the plain computation with the loaded weights
        want_actions = actor.head(want).argmax(dim=1).numpy()
        torch.testing.assert_close(learner.actor.logits(obs), actor.head(want), rtol=1e-5, atol=1e-5)
        for i, name in enumerate(("qf1", "qf2")):  # the old two-critic weights, stacked
            q = SoftQNetwork(**ckpt["model"])
            q.load_state_dict(ckpt["weights"][name])
            torch.testing.assert_close(learner.qf(obs)[i], q(obs), rtol=1e-5, atol=1e-5)
    assert learner.weights()["qf2_target"].keys() == ckpt["weights"]["qf2_target"].keys()
    agent = make_agent("sacd-a", AgentContext(scenario=st.sim.scenario, task="T3"))
    np.testing.assert_array_equal(agent.act(batch).actions, want_actions)


@pytest.mark.parametrize("kind", ["sacd-a", "d2mav-a"])
def test_greedy_policy_is_the_module_bit_for_bit(kind) -> None:
    policy = policy_from_checkpoint(load_checkpoint(shipped_policy(kind)))
    fast = GreedyPolicy(policy)
    obs = _observations()
    for x in (obs, obs[:1], np.repeat(obs, 8, axis=0)):  # one row; several row chunks of the token pool
        with torch.inference_mode():
            want = policy.logits(torch.as_tensor(x))
        assert torch.equal(fast.logits(x), want)
    assert fast.actions(obs[:0]).shape == (0,)


def test_greedy_policy_counts_its_multiply_adds_and_times_its_stages() -> None:
    """The benchmark's arithmetic floor (benchmarks/eval_cost.py --stages) rests on two things: the count of
    multiply-adds is what torch's own FLOP counter sees the forward pass run, and the clock splits a call
    into its stages in order without changing the logits."""
    from torch.utils.flop_counter import FlopCounterMode

    fast = GreedyPolicy(policy_from_checkpoint(load_checkpoint(shipped_policy("d2mav-a"))))
    obs = _observations()
    with FlopCounterMode(display=False) as counter:
        plain = fast.logits(obs)
    assert counter.get_total_flops() == 2 * len(obs) * fast.multiply_adds(29)
    assert fast.multiply_adds(3) < fast.multiply_adds(29)  # each vertiport token adds its share
    stages: list[str] = []
    assert torch.equal(fast.logits(obs, clock=stages.append), plain)
    assert stages == ["prepare", "query", "u_s", "tokens", "context", "output"]
