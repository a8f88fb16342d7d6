"""The attention encoder: the split of the observation into query and tokens, and the padding mask."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agent_client.drl.attention import (
    N_TOKENS,
    QUERY_IDX,
    AttentionEncoder,
    padding_mask,
    split_observation,
)
from sim_server.core.actions import NO_ACTION
from sim_server.core.features import INDEX, N_VERTIPORTS, N_WPT, OBS_DIM
from tests.drl.drlkit import stepper


def _obs(n: int = 8) -> torch.Tensor:
    """Observations of flying aircraft a few steps after departure (at departure the origin vertiport's
    token is all zero: ρ = θ = P_H = 0)."""
    st = stepper("T3")
    for _ in range(3):
        st.step(np.full(len(st.slots), NO_ACTION))
    return torch.as_tensor(st.obs[:n]).clone()


def test_split_follows_the_feature_table() -> None:
    x = _obs()
    query, wpt, vp = split_observation(x)
    assert query.shape == (len(x), 33) and wpt.shape == (len(x), N_WPT, 4) and vp.shape == (len(x), N_VERTIPORTS, 3)
    assert torch.equal(query, x[:, list(QUERY_IDX)])
    assert INDEX["heading"] in QUERY_IDX and INDEX["own_p_hazard"] in QUERY_IDX and INDEX["wpt1_dx"] not in QUERY_IDX
    for j in range(N_WPT):
        names = [f"wpt{j + 1}_dx", f"wpt{j + 1}_dy", f"wpt{j + 1}_p_hazard", f"wpt{j + 1}_dist_dest"]
        assert torch.equal(wpt[:, j], x[:, [INDEX[n] for n in names]])
    for i in (0, 13, N_VERTIPORTS - 1):
        names = [f"vp{i:02d}_dist", f"vp{i:02d}_bearing", f"vp{i:02d}_p_hazard"]
        assert torch.equal(vp[:, i], x[:, [INDEX[n] for n in names]])


def test_all_zero_tokens_are_padding() -> None:
    x = _obs()
    _, wpt, vp = split_observation(x)
    assert not padding_mask(wpt, vp).any()
    x[0, INDEX["vp03_dist"]:INDEX["vp03_p_hazard"] + 1] = 0.0
    x[1, INDEX["wpt2_dx"]:INDEX["wpt2_dist_dest"] + 1] = 0.0
    _, wpt, vp = split_observation(x)
    m = padding_mask(wpt, vp)
    assert m.shape == (len(x), N_TOKENS)
    assert m[0, N_WPT + 3] and m[1, 1] and int(m.sum()) == 2


def test_masked_token_values_do_not_change_the_output() -> None:
    torch.manual_seed(0)
    enc = AttentionEncoder(embed_dim=16, num_heads=2, hidden_dim=32)
    x = _obs()
    vp3 = slice(INDEX["vp03_dist"], INDEX["vp03_p_hazard"] + 1)
    x[:, vp3] = 0.0  # vertiport 3 missing: padding
    with torch.no_grad():
        ref = enc(x)
        _, wpt, vp = split_observation(x)
        mask = padding_mask(wpt, vp)
        y = x.clone()
        y[:, vp3] = torch.randn(len(x), 3)  # whatever a masked token holds...
        assert torch.equal(enc(y, pad_mask=mask), ref)  # ...never reaches the output
        assert not torch.allclose(enc(y), ref)  # unmasked, the same values do
        z = x.clone()
        z[:, INDEX["vp05_dist"]] += 0.5  # an unmasked token matters
        assert not torch.allclose(enc(z), ref)


def test_idle_rows_and_batch_independence() -> None:
    torch.manual_seed(0)
    enc = AttentionEncoder(embed_dim=16, num_heads=2, hidden_dim=32)
    x = torch.cat([_obs(4), torch.zeros(2, OBS_DIM)])  # two idle slots: every token is padding
    with torch.no_grad():
        out = enc(x)
        assert torch.isfinite(out).all()
        for i in range(len(x)):
            torch.testing.assert_close(enc(x[i:i + 1])[0], out[i])


def test_any_number_of_vertiport_tokens() -> None:
    """The vertiport tokens are everything after VP_SLICE.start: no parameter depends on their count, so a
    network built for nyc (29) runs on 3 or 40 vertiports, and extra all-zero tokens change nothing."""
    from sim_server.core.features import VP_SLICE

    torch.manual_seed(0)
    enc = AttentionEncoder(embed_dim=16, num_heads=2, hidden_dim=32)
    assert all(N_VERTIPORTS not in p.shape for p in enc.parameters())
    gen = torch.Generator().manual_seed(1)
    for n_vp in (N_VERTIPORTS, 3, 40):
        x = torch.rand(5, VP_SLICE.start + 3 * n_vp, generator=gen)
        query, wpt, vp = split_observation(x)
        assert query.shape == (5, 33) and wpt.shape == (5, N_WPT, 4) and vp.shape == (5, n_vp, 3)
        assert torch.equal(vp[:, -1], x[:, -3:])
        assert padding_mask(wpt, vp).shape == (5, N_WPT + n_vp)
        with torch.no_grad():
            out = enc(x)
            assert out.shape == (5, 32) and torch.isfinite(out).all()
            padded = torch.cat([x, torch.zeros(5, 3 * 4)], dim=1)  # 4 missing vertiports: padding
            torch.testing.assert_close(enc(padded), out)
    with pytest.raises(ValueError, match="whole vertiport tokens"):
        split_observation(torch.zeros(2, VP_SLICE.start + 4))


@pytest.mark.parametrize("chunk_floats", [None, 2 * 31 * 32], ids=["one-chunk", "chunks-of-2-rows"])
def test_factored_attention_is_the_plain_attention(chunk_floats, monkeypatch) -> None:
    """The encoder never builds the (N, T, d) tokens (keys and values are linear in them) and runs the
    per-token part in row chunks, recomputed in the backward pass; its output and gradients are those of the
    plain computation that builds every token, masked tokens and idle rows included."""
    import agent_client.drl.attention as attention

    if chunk_floats is not None:  # 7 rows: 4 chunks, the last one short, recomputed in the backward pass
        monkeypatch.setattr(attention, "CHUNK_FLOATS", chunk_floats)
        monkeypatch.setattr(attention, "TRAIN_CHUNK_FLOATS", chunk_floats)
        monkeypatch.setattr(attention, "KEEP_FLOATS", 0)
    torch.manual_seed(0)
    enc = AttentionEncoder(embed_dim=32, num_heads=4, hidden_dim=32)
    x = torch.cat([_obs(6), torch.zeros(1, OBS_DIM)])
    x[0, INDEX["vp03_dist"]:INDEX["vp03_p_hazard"] + 1] = 0.0
    x[1, INDEX["wpt2_dx"]:INDEX["wpt2_dist_dest"] + 1] = 0.0
    with torch.no_grad():
        enc.type_embed.weight.normal_()  # nonzero type embeddings and biases: every term of the algebra counts
        for p in enc.parameters():
            if p.ndim == 1:
                p.normal_(0.0, 0.3)
    out, ref = enc(x), enc.forward_reference(x)
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)
    grads = torch.autograd.grad(out.square().sum(), list(enc.parameters()))
    ref_grads = torch.autograd.grad(ref.square().sum(), list(enc.parameters()))
    for (name, _), g, r in zip(enc.named_parameters(), grads, ref_grads, strict=True):
        torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-5, msg=name)


def test_folded_weights_follow_every_weight_change() -> None:
    """In eval mode without gradients the folded weight products are kept between calls; a step of any weight (in place,
    as optimisers, Polyak averaging and load_state_dict do) must be seen by the next call."""
    torch.manual_seed(0)
    enc = AttentionEncoder(embed_dim=16, num_heads=2, hidden_dim=32).eval()
    x = _obs()
    for p in enc.parameters():
        with torch.no_grad():
            enc(x)  # fills the cache
            p.add_(0.05 * torch.randn_like(p))
            after = enc(x)
            torch.testing.assert_close(after, enc.forward_reference(x), rtol=1e-5, atol=1e-5)
