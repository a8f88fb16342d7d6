"""The faster paths of the learners' update step compute what the plain paths compute.

* :class:`~agent_client.drl.attention.ChunkedTokenPool` keeping its hidden activations for the backward pass
  (one chunk, SACD-A's batch) gives the outputs and gradients of recomputing them chunk by chunk;
* the opt-in ``compile`` hyper-parameter of both learners leaves their updates' losses and weights unchanged
  (to float rounding).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import agent_client.drl.attention as attention
from agent_client.drl.attention import AttentionEncoder, ChunkedTokenPool
from agent_client.drl.sacd import TwinSoftQNetwork
from sim_server.core.actions import NO_ACTION
from sim_server.core.features import INDEX, OBS_DIM
from tests.drl.drlkit import stepper


def _obs(n: int) -> torch.Tensor:
    """Observations of real traffic (T3), with a masked vertiport, a masked waypoint and an idle row."""
    st = stepper("T3")
    for _ in range(3):
        st.step(np.full(len(st.slots), NO_ACTION))
    x = torch.as_tensor(st.obs)
    x = torch.cat([x.repeat(-(-n // len(x)), 1)[:n - 1], torch.zeros(1, OBS_DIM)])
    x[0, INDEX["vp03_dist"]:INDEX["vp03_p_hazard"] + 1] = 0.0
    x[1, INDEX["wpt2_dx"]:INDEX["wpt2_dist_dest"] + 1] = 0.0
    return x + 0.01 * torch.randn(x.shape, generator=torch.Generator().manual_seed(0)) * (x != 0)


def _grads(net: torch.nn.Module, x: torch.Tensor, weight: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    out = net(x)
    return out.detach(), list(torch.autograd.grad((out * weight).sum(), list(net.parameters())))


@pytest.mark.parametrize("stacked", [False, True], ids=["encoder", "twin-critics"])
def test_kept_hidden_activations_give_the_recomputed_gradients(stacked, monkeypatch) -> None:
    torch.manual_seed(0)
    net = TwinSoftQNetwork(embed_dim=64, num_heads=4, hidden_dim=64) if stacked else AttentionEncoder(64, 4, 64)
    x = _obs(256)
    k = 2 if stacked else 0
    assert ChunkedTokenPool.keeps(256, 31, 64, k)  # SACD-A's batch keeps them by default
    assert not ChunkedTokenPool.keeps(2048, 31, 64)  # D2MAV-A's minibatch recomputes
    weight = torch.randn(net(x).shape, generator=torch.Generator().manual_seed(1))
    kept, kept_grads = _grads(net, x, weight)
    monkeypatch.setattr(attention, "KEEP_FLOATS", 0)  # the recomputing path, in several row chunks
    monkeypatch.setattr(attention, "TRAIN_CHUNK_FLOATS", 2**17)
    assert not ChunkedTokenPool.keeps(256, 31, 64, k)
    ref, ref_grads = _grads(net, x, weight)
    torch.testing.assert_close(kept, ref, rtol=1e-5, atol=1e-5)
    for (name, _), g, r in zip(net.named_parameters(), kept_grads, ref_grads, strict=True):
        torch.testing.assert_close(g, r, rtol=1e-5, atol=1e-5, msg=name)


def test_inference_does_not_keep_or_change_chunks() -> None:
    """Without gradients the pool runs its usual chunks (what the agents' bit-identical acting relies on)."""
    torch.manual_seed(0)
    enc = AttentionEncoder(64, 4, 64)
    x = _obs(300)
    with torch.no_grad():
        a = enc(x)
    b = enc(x)  # with gradients: one kept chunk
    torch.testing.assert_close(a, b.detach(), rtol=1e-5, atol=1e-5)


def test_fused_adam_is_the_foreach_adam() -> None:
    """attention.Adam (fused) takes the steps of the foreach Adam, moves the weights' version counters (the
    folded-weight cache relies on them) and loads a saved foreach state as it is, staying fused."""
    torch.manual_seed(0)
    a = AttentionEncoder(16, 2, 32)
    b = AttentionEncoder(16, 2, 32)
    b.load_state_dict(a.state_dict())
    x = _obs(40)
    fused = attention.Adam(a.parameters(), lr=1e-3, eps=1e-4)
    ref = torch.optim.Adam(b.parameters(), lr=1e-3, eps=1e-4, foreach=True)
    for _ in range(5):
        for net, opt in ((a, fused), (b, ref)):
            opt.zero_grad(set_to_none=True)
            net(x).square().mean().backward()
            before = [p._version for p in net.parameters()]
            opt.step()
            assert all(p._version > v for p, v in zip(net.parameters(), before, strict=True))
    for p, q in zip(a.parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)
    resumed = attention.Adam(b.parameters(), lr=1e-3, eps=1e-4)
    resumed.load_state_dict(ref.state_dict())  # an older last.pt: the foreach Adam's state
    assert resumed.param_groups[0]["fused"] and not resumed.param_groups[0]["foreach"]
    for p in b.parameters():
        assert torch.equal(resumed.state[p]["exp_avg"], ref.state[p]["exp_avg"])
    b.eval()
    with torch.no_grad():
        b(x)  # fills the folded-weight cache (eval mode, no gradients)
    b.train()
    resumed.zero_grad(set_to_none=True)
    b(x).square().mean().backward()
    resumed.step()
    b.eval()
    with torch.no_grad():  # a fused step is seen by the next folded-weight call
        torch.testing.assert_close(b(x), b.forward_reference(x), rtol=1e-5, atol=1e-5)


@pytest.fixture
def _compile_without_codegen(monkeypatch):
    """The compiled update path with AOTAutograd's graphs run eagerly: what inductor would compile (forward and
    backward, the custom autograd Function included), in seconds instead of minutes of C++."""
    monkeypatch.setattr(attention, "COMPILE_BACKEND", "aot_eager")
    torch._dynamo.reset()
    yield
    torch._dynamo.reset()


@pytest.mark.usefixtures("_compile_without_codegen")
def test_compiled_sacd_update_is_the_eager_update() -> None:
    from agent_client.drl.sacd import SACD, Args
    from tests.drl.drlkit import TINY_SACD

    x = _obs(200)
    learners = [SACD(Args(**{**TINY_SACD, "buffer_size": 500, "compile": c}), seed=0) for c in (False, True)]
    for lr in learners:
        lr.buffer.add(x.numpy(), np.arange(len(x)) % 7, np.linspace(0, 1, len(x), dtype=np.float32),
                      x.roll(1, 0).numpy(), (np.arange(len(x)) % 9 == 0).astype(np.float32), 0.99)
    assert learners[1]._qf is not learners[1].qf and learners[0]._qf is learners[0].qf
    for _ in range(3):
        eager, comp = (lr.update() for lr in learners)
        for key, value in eager.items():
            assert comp[key] == pytest.approx(value, rel=1e-4, abs=1e-6), key
    for name in ("actor", "qf", "qf_target"):
        for p, q in zip(getattr(learners[0], name).parameters(), getattr(learners[1], name).parameters(), strict=True):
            torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6)


@pytest.mark.usefixtures("_compile_without_codegen")
def test_compiled_ppo_update_is_the_eager_update() -> None:
    from agent_client.drl.ppo import PPO, Args
    from tests.drl.drlkit import TINY_PPO

    x = _obs(300).numpy()
    n = len(x)
    g = np.random.default_rng(0)
    batch = (x, np.arange(n) % 7, np.log(np.full(n, 1 / 7, np.float32)), g.normal(size=n).astype(np.float32),
             g.normal(size=n).astype(np.float32), g.normal(size=n).astype(np.float32))
    learners = [PPO(Args(**{**TINY_PPO, "minibatch_size": 128, "compile": c}), seed=0) for c in (False, True)]
    eager, comp = (lr.update(*batch) for lr in learners)  # minibatches of 100 rows
    for key, value in eager.items():
        assert comp[key] == pytest.approx(value, rel=1e-4, abs=1e-6), key
    for p, q in zip(learners[0].net.parameters(), learners[1].net.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6)


def test_batched_weight_folding_is_the_einsum_folding() -> None:
    """With gradients (training) the folded weight products come from attention.fold_attention; without
    (acting) from the einsums they always came from. The same products, and gradients through them that
    match the plain attention's (test_attention.py::test_factored_attention_is_the_plain_attention)."""
    torch.manual_seed(0)
    enc = AttentionEncoder(64, 4, 64)
    with torch.no_grad():
        enc.type_embed.weight.normal_()
        for p in enc.parameters():
            if p.ndim == 1:
                p.normal_(0.0, 0.3)
    groups = [(None, net[0], net[2], enc.type_embed.weight[i]) for i, net in enumerate((enc.wpt_net, enc.vp_net))]
    const, maps = enc.attn._folded(groups)  # gradients recorded: fold_attention
    assert const.requires_grad
    with torch.no_grad():
        ref_const, ref_maps = enc.attn._folded(groups)  # the einsums
    torch.testing.assert_close(const, ref_const, rtol=1e-5, atol=1e-6)
    for group, ref in zip(maps, ref_maps, strict=True):
        for m, r in zip(group, ref, strict=True):
            assert m.shape == r.shape
            torch.testing.assert_close(m, r, rtol=1e-5, atol=1e-6)
    twin = TwinSoftQNetwork(embed_dim=64, num_heads=4, hidden_dim=64)
    stacked_const, stacked_maps = twin.encoder._folded()
    for i, sd in enumerate(twin.encoder.state_dicts()):
        plain = AttentionEncoder(64, 4, 64)
        plain.load_state_dict(sd)
        pg = [(None, net[0], net[2], plain.type_embed.weight[j]) for j, net in enumerate((plain.wpt_net, plain.vp_net))]
        with torch.no_grad():
            c, ms = plain.attn._folded(pg)
        torch.testing.assert_close(stacked_const[i], c, rtol=1e-5, atol=1e-6)
        for group, ref in zip(stacked_maps, ms, strict=True):
            for m, r in zip(group, ref, strict=True):
                torch.testing.assert_close(m[i], r, rtol=1e-5, atol=1e-6)
