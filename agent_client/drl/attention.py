"""The attention encoder shared by SACD-A and D2MAV-A (docs/training.md#the-networks).

The normalised 128-vector (``sim_server.core.features.normalise``) is split, with the slices declared next
to the feature table, into

* the **query**: ownship's scalars of O_t (heading, altitude, acceleration, TAS, E, Ė, P_c, wind) and the
  V_t block (destination bearing/distance/P_H, the ring of hazard probes, P_H at ownship), 9 + 24 = 33;
* **tokens**, the keys and values: one per route waypoint (Δx, Δy, P_H, distance to destination; N_WPT = 2)
  and one per vertiport (ρ, θ, P_H), 3 features each from ``VP_SLICE.start`` to the end of the vector: 29
  on nyc, as many as the scenario has elsewhere. Each kind has its own embedding and a learned type
  embedding is added, so the attention knows which kind a token is.

No parameter's shape depends on the number of tokens (the embeddings act per token, the attention pools
over them), so a policy trained on nyc's 29 vertiports runs unchanged on a scenario of 3 or 40.

Multi-head attention of the query embedding over the tokens gives a context vector; a token whose features
are all zero (an idle slot, a missing waypoint or vertiport) is padding and masked out. (So is the token
of a vertiport exactly under ownship, ρ = θ = P_H = 0, on the first step of a flight: it points nowhere.) The output is
``MLP(concat(query embedding, context))``, as in the attention networks of D2MA/D2MAV-A (Brittain & Wei),
where ownship attends over the intruders.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from sim_server.core.features import DEST_SLICE, N_VERTIPORTS, N_WPT, OWN_SLICE, VP_SLICE, WPT_SLICE

# The query features: O_t without its waypoint group, then all of V_t (as slices: no gather).
QUERY_SLICES: tuple[slice, ...] = tuple(sl for sl in (slice(OWN_SLICE.start, WPT_SLICE.start),
                                                      slice(WPT_SLICE.stop, OWN_SLICE.stop), DEST_SLICE)
                                        if sl.stop > sl.start)
QUERY_IDX: tuple[int, ...] = tuple(i for sl in QUERY_SLICES for i in range(sl.start, sl.stop))
WPT_FEATURES = (WPT_SLICE.stop - WPT_SLICE.start) // N_WPT  # 4 per waypoint token
VP_FEATURES = (VP_SLICE.stop - VP_SLICE.start) // N_VERTIPORTS  # 3 per vertiport token
TOKEN_KINDS = ("waypoint", "vertiport")
N_TOKENS = N_WPT + N_VERTIPORTS  # on nyc; in general N_WPT + n_vertiport_tokens(obs.shape[1])


def n_vertiport_tokens(obs_dim: int) -> int:
    """Vertiport tokens in an observation vector of ``obs_dim`` features (everything after ``VP_SLICE.start``)."""
    n, rest = divmod(obs_dim - VP_SLICE.start, VP_FEATURES)
    if n < 0 or rest:
        raise ValueError(f"an observation of {obs_dim} features does not end in whole vertiport tokens "
                         f"({VP_SLICE.start} + {VP_FEATURES} per vertiport)")
    return n


def split_observation(obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(N, D) normalised observations -> query (N, 33), waypoint tokens (N, N_WPT, 4), vertiport tokens
    (N, V, 3) with V = (D - VP_SLICE.start) / 3 (29 on nyc, D = 128)."""
    n = obs.shape[0]
    query = torch.cat([obs[:, sl] for sl in QUERY_SLICES], dim=1)
    wpt = obs[:, WPT_SLICE].reshape(n, N_WPT, WPT_FEATURES)
    vp = obs[:, VP_SLICE.start:].reshape(n, n_vertiport_tokens(obs.shape[1]), VP_FEATURES)
    return query, wpt, vp


def padding_mask(wpt: torch.Tensor, vp: torch.Tensor) -> torch.Tensor:
    """(N, N_WPT + V) bool, True = padding: every feature of the token is zero (waypoints first)."""
    return torch.cat([(wpt == 0).all(dim=-1), (vp == 0).all(dim=-1)], dim=1)


def layer_init(layer: nn.Linear, std: float = 2**0.5, bias: float = 0.0) -> nn.Linear:
    """Orthogonal weights, constant bias (the PPO implementation detail of Engstrom et al. 2020 / CleanRL)."""
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias)
    return layer


def fold_attention(w_q: torch.Tensor, b_q: torch.Tensor, w_kv: torch.Tensor, b_kv: torch.Tensor, w_o: torch.Tensor,
                   b_o: torch.Tensor, seconds: list[tuple[torch.Tensor, torch.Tensor]],
                   num_heads: int) -> tuple[torch.Tensor, list[tuple[torch.Tensor, ...]]]:
    """:meth:`TokenAttention._folded`'s products for K stacked networks in three batched products for all
    groups together, instead of a dozen einsums and products per group (which, at these (d × d) sizes, cost their
    per-call overhead several times over, forward and backward: ~7 ms of an SACD-A update). The same sums, so the
    same values up to float rounding (tests/drl/test_update_paths.py); used where gradients are recorded, while
    acting keeps the einsum path and its bits.

    ``w_q``, ``w_o`` (K, d, d), ``w_kv`` (K, 2d, d), biases (K, ·) as in the modules; ``seconds`` per group
    (w2 (K, d, d_h), c (K, d)): its tokens are w2 @ hidden + c. Returns (const (K, d), per group (query_map
    (K, d, H·(d_h + 1)), query_bias (K, H·(d_h + 1)), to_out (K, H·d_h, d), mass_to_out (K, H, d)))."""
    k, d = w_q.shape[0], w_q.shape[-1]
    h = num_heads
    dh = d // h
    const = torch.baddbmm(b_o[:, :, None], w_o, b_kv[:, d:, None])[..., 0]  # the weights sum to 1: b_v passes once
    w2c = torch.cat([torch.cat([w2, c[:, :, None]], dim=2) for w2, c in seconds], dim=2)  # (K, d, G·(d_h + 1))
    cols = w2c.shape[2]
    kv = torch.bmm(w_kv, w2c)  # keys and values of [w2 | c]: (K, 2d, G·(d_h + 1)), rows (key/value, H, dh)
    # score of head h: q_h · (W_k,h token) / √dh = u_h · hidden + s_h with (u, s) = [W_q,h | b_q,h]ᵀ (W_k,h [w2 | c])
    wqb = torch.cat([w_q.view(k, h, dh, d), b_q.view(k, h, dh, 1)], dim=3).view(k * h, dh, d + 1)
    qres = torch.bmm(wqb.transpose(1, 2), kv[:, :d].reshape(k * h, dh, cols)).mul_(dh**-0.5)
    qres = qres.view(k, h, d + 1, len(seconds), cols // len(seconds))
    # output of head h's value of the weighted mean token: W_o,h W_v,h (w2 pooled_h + mass_h c)
    wo = w_o.view(k, d, h, dh).permute(0, 2, 3, 1).reshape(k * h, dh, d)
    ores = torch.bmm(kv[:, d:].reshape(k * h, dh, cols).transpose(1, 2), wo).view(k, h, len(seconds), -1, d)
    maps = []
    for g in range(len(seconds)):
        d_h = qres.shape[-1] - 1
        maps.append((qres[:, :, :d, g].permute(0, 2, 1, 3).reshape(k, d, -1), qres[:, :, d, g].reshape(k, -1),
                     ores[:, :, g, :d_h].reshape(k, -1, d), ores[:, :, g, d_h]))
    return const, maps


class TokenAttention(nn.Module):
    """Multi-head attention of one query vector per row over that row's tokens, with a padding mask.

    (``nn.MultiheadAttention`` does the same, but for a single query its CPU kernel costs milliseconds a
    call; this is two einsums.) Masked tokens get weight exactly 0, so their values never reach the output.
    """

    def __init__(self, embed_dim: int, num_heads: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.head_dim = embed_dim // num_heads
        self.q_proj = nn.Linear(embed_dim, embed_dim)
        self.kv_proj = nn.Linear(embed_dim, 2 * embed_dim)
        self.out_proj = nn.Linear(embed_dim, embed_dim)

    def forward(self, query: torch.Tensor, tokens: torch.Tensor, pad_mask: torch.Tensor) -> torch.Tensor:
        """``query`` (N, d), ``tokens`` (N, T, d), ``pad_mask`` (N, T) True = ignore; every row must keep one
        token. Returns (N, d)."""
        n, t, d = tokens.shape
        h, dh = self.num_heads, self.head_dim
        q = self.q_proj(query).view(n, h, dh)
        k, v = self.kv_proj(tokens).view(n, t, 2, h, dh).unbind(dim=2)
        scores = torch.einsum("nhd,nthd->nht", q, k) * dh**-0.5
        weights = scores.masked_fill(pad_mask[:, None, :], float("-inf")).softmax(dim=-1)
        return self.out_proj(torch.einsum("nht,nthd->nhd", weights, v).reshape(n, d))


    def forward_factored(self, query: torch.Tensor,
                         groups: list[tuple[torch.Tensor, nn.Linear, nn.Linear, torch.Tensor]],
                         pad_mask: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` over tokens given in factored form, without building them.

        Each group is (``feats`` (N, T_g, F_g), ``first`` F_g -> d_h, ``second`` d_h -> d, ``offset`` (d,)) and
        stands for the tokens ``second(relu(first(feats))) + offset``; the groups' tokens are concatenated in
        order (``pad_mask`` covers them all). The same function as :meth:`forward` on those tokens, up to
        float rounding, but cheaper: keys and values are linear in the token, so the query is carried into
        each group's hidden space (u = W₂ᵀ W_kᵀ q per head) and the attention-weighted mean of the hidden
        vectors is carried back (W_v W₂ h̄ + mass · W_v c) instead of mapping every token through ``second``
        and ``kv_proj``. That is (N·H) small products in place of (N·T) big ones; the key bias adds the same
        to every score of a head and drops out of the softmax. What is left per token (the first layer, the
        scores, the weighted mean) runs in row chunks that stay in cache (:class:`ChunkedTokenPool`).
        """
        n = query.shape[0]
        const, maps = self._folded(groups)
        flat: list[torch.Tensor] = []
        for (feats, first, _, _), (query_map, query_bias, _, _) in zip(groups, maps, strict=True):
            u_s = torch.addmm(query_bias, query, query_map).view(n, self.num_heads, -1)
            flat += [feats, first.weight, first.bias, u_s]
        pooled_mass = ChunkedTokenPool.run(pad_mask, len(groups), *flat)
        out = const
        for (_, _, to_out, mass_to_out), pooled, mass in zip(maps, pooled_mass[:len(groups)],
                                                             pooled_mass[len(groups):], strict=True):
            out = out + pooled.reshape(n, -1) @ to_out + mass @ mass_to_out
        return out

    def _folded(self, groups: list[tuple[torch.Tensor, nn.Linear, nn.Linear, torch.Tensor]]) -> tuple[Any, list]:
        """The products of weights :meth:`forward_factored` needs: the output constant and, per group, the
        map from the query embedding to (u, s) and the maps of the pooled hidden vectors and masses to the
        output. (d × d)-sized, so they cost the same for 1 row as for 2,048; in eval mode without gradients
        (a loaded agent acting) they are kept until a weight changes (its version counter moves: every
        in-place update does, except torch's fused optimisers, whose steps :class:`Adam` follows by moving
        the counters itself). Where gradients are recorded (training) they come from :func:`fold_attention`."""
        if torch.is_grad_enabled():  # training: the batched products (acting keeps the einsums below, bit for bit)
            const, maps = fold_attention(
                self.q_proj.weight[None], self.q_proj.bias[None], self.kv_proj.weight[None], self.kv_proj.bias[None],
                self.out_proj.weight[None], self.out_proj.bias[None],
                [(second.weight[None], (second.bias + offset)[None]) for _, _, second, offset in groups],
                self.num_heads)
            return const[0], [tuple(m[0] for m in group) for group in maps]
        key = None
        if not self.training and not torch.is_grad_enabled():
            tensors = [*self.parameters(), *(t for _, _, second, offset in groups
                                            for t in (second.weight, second.bias, offset))]
            key = tuple((id(t if t._base is None else t._base), t._version) for t in tensors)  # offset: a view
            if getattr(self, "_fold_cache", (None,))[0] == key:
                return self._fold_cache[1]
        d = self.q_proj.in_features
        h, dh = self.num_heads, self.head_dim
        w_q, b_q = self.q_proj.weight.view(h, dh, d), self.q_proj.bias.view(h, dh)
        w_k, w_v = self.kv_proj.weight.view(2, h, dh, d).unbind(0)  # (H, dh, d) each
        b_v = self.kv_proj.bias[d:].view(h, dh)
        w_o = self.out_proj.weight.view(d, h, dh)
        const = self.out_proj.bias + torch.einsum("ohe,he->o", w_o, b_v)  # the weights sum to 1: b_v passes once
        maps = []
        for _, _, second, offset in groups:
            w2, c = second.weight, second.bias + offset  # token = w2 @ hidden + c
            # score of head h: q_h · (W_k,h token) / √dh = u_h · hidden + s_h, q_h = W_q,h query + b_q,h
            key_map = torch.cat([w_k @ w2, (w_k @ c)[..., None]], dim=2) * dh**-0.5  # (H, dh, d_h + 1)
            # output of head h's value of the weighted mean token: W_o,h W_v,h (w2 pooled_h + mass_h c)
            maps.append((torch.einsum("hed,hek->dhk", w_q, key_map).reshape(d, -1),
                         torch.einsum("he,hek->hk", b_q, key_map).reshape(-1),
                         torch.einsum("ohe,hek->hko", w_o, w_v @ w2).reshape(-1, d),
                         torch.einsum("ohe,he->ho", w_o, w_v @ c)))
        if key is not None:
            self._fold_cache = (key, (const, maps))
        return const, maps


CHUNK_FLOATS = 2**18  # hidden activations per row chunk of ChunkedTokenPool (1 MiB of float32: in L2)
# Hidden activations (K·N·T·d_h floats) up to which a pool with gradients keeps them for the backward pass, in
# one chunk, instead of recomputing them chunk by chunk: 8 MiB, so SACD-A's batch of 256 rows (4 MiB for the
# twin critics) keeps them and D2MAV-A's 2,048-row minibatches (16 MiB) recompute (docs/training.md, Round 5).
KEEP_FLOATS = 2**21
# Row chunks of a pool with gradients that recomputes (D2MAV-A's minibatches): twice the inference chunk, measured
# ~4 % faster per minibatch on this machine's 1 MiB L2 (fewer chunks: less per-kernel cost). Inference keeps
# CHUNK_FLOATS, so acting runs exactly the kernels it did.
TRAIN_CHUNK_FLOATS = 2**19


class ChunkedTokenPool(torch.autograd.Function):
    """The per-token part of the factored attention, chunk by chunk over rows, forward and backward.

    Inputs: ``pad_mask`` (N, T) True = ignore, the number of groups G, then per group ``feats`` (N, T_g, F_g),
    ``w1`` (d_h, F_g), ``b1`` (d_h,), ``u`` (N, H, d_h), ``s`` (N, H). With hidden = relu(feats w1ᵀ + b1),
    scores_g = u · hidden + s, weights = softmax over every group's tokens (masked), it returns per group
    ``pooled`` = weights_g @ hidden (N, H, d_h), then per group ``mass`` = Σ_t weights_g (N, H).

    **Stacked networks** (the twin critics, :class:`StackedAttentionEncoder`): ``w1`` (K, d_h, F_g), ``b1``
    (K, d_h), ``u`` (K, N, H, d_h) and ``s`` (K, N, H) hold K networks that read the same ``feats`` and mask;
    the outputs get the leading K too. The K networks' rows are one batch of K·N rows for every kernel, so
    two critics cost one set of kernels, not two. Unstacked inputs run exactly the kernels they always did.

    The hidden activations (N × T × d_h: 30 KB a row) are the only big tensors of the encoder. Autograd would
    keep them for the backward pass and sweep them a dozen times in memory; here, for many rows (D2MAV-A's
    2,048), they live one chunk at a time (:data:`TRAIN_CHUNK_FLOATS`; :data:`CHUNK_FLOATS` without gradients)
    and the backward recomputes them, so every sweep hits the cache, and only the weights (N × H × T) are kept.
    For few rows (up to :data:`KEEP_FLOATS` hidden activations: SACD-A's batch of 256) all rows are one chunk
    and its hidden activations are kept for the backward pass instead: recomputing them, and a dozen small
    kernels per chunk, cost more there than the memory saves. Either way the gradients are those of the plain
    expression (tests/drl/test_attention.py, tests/drl/test_update_paths.py).
    """

    @staticmethod
    def _groups(args: tuple[torch.Tensor, ...], n_groups: int) -> list[tuple[torch.Tensor, ...]]:
        return [tuple(args[5 * g:5 * g + 5]) for g in range(n_groups)]

    @staticmethod
    def _stack(groups: list[tuple[torch.Tensor, ...]]) -> int:
        """K of stacked inputs (``w1`` is (K, d_h, F)), 0 for one network."""
        return groups[0][1].shape[0] if groups[0][1].dim() == 3 else 0

    @staticmethod
    def _hidden(feats: torch.Tensor, w1: torch.Tensor, b1: torch.Tensor) -> torch.Tensor:
        """relu(feats w1ᵀ + b1) of a row chunk (c, T, F): (c, T, d_h), or (K·c, T, d_h) for stacked ``w1``."""
        c, t, f = feats.shape
        if w1.dim() == 2:
            return torch.addmm(b1, feats.reshape(c * t, f), w1.t()).relu_().view(c, t, -1)
        k = w1.shape[0]
        return torch.baddbmm(b1[:, None, :], feats.reshape(1, c * t, f).expand(k, c * t, f),
                             w1.transpose(1, 2)).relu_().view(k * c, t, -1)

    @staticmethod
    def _rows(x: torch.Tensor, i: int, j: int, k: int) -> torch.Tensor:
        """Rows i:j of (N, ...) or, stacked, of (K, N, ...) as (K·(j - i), ...)."""
        return x[i:j] if not k else x[:, i:j].reshape(-1, *x.shape[2:])

    @staticmethod
    def _put(dst: torch.Tensor, i: int, j: int, k: int, value: torch.Tensor) -> None:
        if not k:
            dst[i:j] = value
        else:
            dst[:, i:j] = value.view(k, j - i, *value.shape[1:])

    @staticmethod
    def _chunk(n: int, tokens: int, width: int, k: int = 0, floats: int | None = None) -> int:
        return max(1, (CHUNK_FLOATS if floats is None else floats) // max(1, tokens * width * max(k, 1)))

    @staticmethod
    def keeps(n: int, tokens: int, width: int, k: int = 0) -> bool:
        """Whether a pool with gradients keeps its hidden activations for the backward pass (see the class)."""
        return n * tokens * width * max(k, 1) <= KEEP_FLOATS

    @staticmethod
    def run(pad_mask: torch.Tensor, n_groups: int, *args: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The pool with autograd. ``args`` per group: ``feats``, ``w1``, ``b1`` and ``u_s`` (..., H, d_h + 1), u and
        s in one tensor (its gradient is then one tensor too, not two slices that autograd would zero-fill and
        add). Where a graph is recorded it keeps the hidden activations if they fit in :data:`KEEP_FLOATS`, else
        runs chunks of :data:`TRAIN_CHUNK_FLOATS`; without, the chunks of :data:`CHUNK_FLOATS`, exactly the
        kernels acting always ran. (Decided here: inside ``forward`` grad mode is always off and
        ``needs_input_grad`` ignores it.)"""
        train = torch.is_grad_enabled() and any(t.requires_grad for t in args)
        keep = train and ChunkedTokenPool.keeps(pad_mask.shape[0], pad_mask.shape[1], args[1].shape[-2],
                                                args[1].shape[0] if args[1].dim() == 3 else 0)
        return ChunkedTokenPool.apply(pad_mask, n_groups, keep, TRAIN_CHUNK_FLOATS if train else CHUNK_FLOATS, *args)

    @staticmethod
    def _split_us(args: tuple[torch.Tensor, ...], n_groups: int) -> tuple[torch.Tensor, ...]:
        """Per group (feats, w1, b1, u_s) -> (feats, w1, b1, u, s), the layout of :meth:`pool`."""
        out: list[torch.Tensor] = []
        for g in range(n_groups):
            f, w1, b1, u_s = args[4 * g:4 * g + 4]
            out += [f, w1, b1, u_s[..., :-1], u_s[..., -1]]
        return tuple(out)

    @staticmethod
    def forward(ctx: Any, pad_mask: torch.Tensor, n_groups: int, keep: bool, chunk_floats: int,
                *args: torch.Tensor) -> tuple[torch.Tensor, ...]:
        kept: list[torch.Tensor] = []
        weights, outputs = ChunkedTokenPool.pool(pad_mask, n_groups, *ChunkedTokenPool._split_us(args, n_groups),
                                                 kept=kept if keep else None, chunk_floats=chunk_floats)
        ctx.n_groups = n_groups
        ctx.chunk_floats = chunk_floats
        ctx.n_kept = len(kept)
        ctx.save_for_backward(weights, *args, *kept)
        return outputs

    @staticmethod
    def pool(pad_mask: torch.Tensor, n_groups: int, *args: torch.Tensor, kept: list[torch.Tensor] | None = None,
             chunk_floats: int | None = None) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        """The forward computation without autograd: (attention weights (N, H, T), (*pooled, *masses)).

        With ``kept`` (a list), all rows are one chunk and the groups' hidden activations are appended to it
        (for the backward pass); without, chunks of ``chunk_floats`` hidden activations (default
        :data:`CHUNK_FLOATS`, what inference runs)."""
        groups = ChunkedTokenPool._groups(args, n_groups)
        k = ChunkedTokenPool._stack(groups)
        rows, put = ChunkedTokenPool._rows, ChunkedTokenPool._put
        sizes = [g[0].shape[1] for g in groups]
        n = pad_mask.shape[0]
        weights = groups[0][3].new_empty((*groups[0][4].shape, sum(sizes)))  # (N, H, T) or (K, N, H, T)
        pooled = [u.new_empty(u.shape) for _, _, _, u, _ in groups]
        step = n if kept is not None else ChunkedTokenPool._chunk(n, sum(sizes), groups[0][1].shape[-2], k,
                                                                  chunk_floats)
        for i in range(0, n, step):
            j = min(i + step, n)
            hs = [ChunkedTokenPool._hidden(f[i:j], w1, b1) for f, w1, b1, _, _ in groups]
            if kept is not None:
                kept += hs
            scores = torch.cat([torch.baddbmm(rows(s, i, j, k)[:, :, None], rows(u, i, j, k), hid.transpose(1, 2))
                                for hid, (_, _, _, u, s) in zip(hs, groups, strict=True)], dim=2)
            mask = pad_mask[i:j, None, :] if not k else pad_mask[i:j, None, :].repeat(k, 1, 1)
            w = torch.softmax(scores.masked_fill_(mask, float("-inf")), dim=-1)
            put(weights, i, j, k, w)
            for g, (hid, w_g) in enumerate(zip(hs, w.split(sizes, dim=2), strict=True)):
                put(pooled[g], i, j, k, torch.bmm(w_g, hid))
        masses = [w_g.sum(dim=-1) for w_g in weights.split(sizes, dim=-1)]
        return weights, (*pooled, *masses)

    @staticmethod
    def backward(ctx: Any, *grads: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        weights, *args = ctx.saved_tensors
        G = ctx.n_groups
        kept = args[len(args) - ctx.n_kept:]  # the hidden activations of the forward pass, or none
        us = args[3:4 * G:4]  # each group's u_s
        groups = ChunkedTokenPool._groups(ChunkedTokenPool._split_us(tuple(args[:4 * G]), G), G)
        k = ChunkedTokenPool._stack(groups)
        rows, put = ChunkedTokenPool._rows, ChunkedTokenPool._put
        g_pooled, g_mass = grads[:G], grads[G:]
        sizes = [g[0].shape[1] for g in groups]
        n = weights.shape[-3]
        g_w1 = [torch.zeros_like(w1) for _, w1, _, _, _ in groups]
        g_b1 = [torch.zeros_like(b1) for _, _, b1, _, _ in groups]
        g_us = [torch.empty_like(u_s) for u_s in us]  # written through the views g_u, g_s
        g_u = [g[..., :-1] for g in g_us]
        g_s = [g[..., -1] for g in g_us]
        step = n if kept else ChunkedTokenPool._chunk(n, sum(sizes), groups[0][1].shape[-2], k, ctx.chunk_floats)
        for i in range(0, n, step):
            j = min(i + step, n)
            hs = list(kept) if kept else [ChunkedTokenPool._hidden(f[i:j], w1, b1) for f, w1, b1, _, _ in groups]
            w = rows(weights, i, j, k)
            # d/d weights of pooled = w @ hidden and of mass = Σ w; then through the softmax
            g_w = torch.cat([torch.baddbmm(rows(gm, i, j, k)[:, :, None], rows(gp, i, j, k), hid.transpose(1, 2))
                             for hid, gp, gm in zip(hs, g_pooled, g_mass, strict=True)], dim=2)
            g_scores = w * (g_w - (g_w * w).sum(dim=2, keepdim=True))
            for g, (hid, w_g, gs_g) in enumerate(zip(hs, w.split(sizes, dim=2), g_scores.split(sizes, dim=2),
                                                     strict=True)):
                f, _, _, u, _ = groups[g]
                put(g_s[g], i, j, k, gs_g.sum(dim=2))
                put(g_u[g], i, j, k, torch.bmm(gs_g, hid))
                # hidden feeds the scores (through u) and the pooled mean (through w): one product for both
                g_h = torch.bmm(torch.cat([gs_g, w_g], dim=1).transpose(1, 2),
                                torch.cat([rows(u, i, j, k), rows(g_pooled[g], i, j, k)], 1))
                # relu: no gradient where it was cut (in place: g_h is this chunk's own)
                torch.ops.aten.threshold_backward.grad_input(g_h, hid, 0.0, grad_input=g_h)
                # w1 and b1 together: [feats, 1]ᵀ g_h over the chunk's c·T tokens, (F + 1) × d_h. (The same sums
                # as g_hᵀ feats, but that orientation, (d_h × c·T)·(c·T × F), runs ~5x slower in MKL.)
                f1 = torch.cat([f[i:j].reshape(-1, f.shape[2]), f.new_ones(((j - i) * f.shape[1], 1))], dim=1)
                nf = f.shape[2]
                if not k:
                    gwb = torch.mm(f1.t(), g_h.view(-1, g_h.shape[2]))  # (F + 1, d_h)
                    g_w1[g] += gwb[:nf].t()
                    g_b1[g] += gwb[nf]
                else:
                    gwb = torch.matmul(f1.t(), g_h.view(k, -1, g_h.shape[2]))  # (K, F + 1, d_h)
                    g_w1[g] += gwb[:, :nf].transpose(1, 2)
                    g_b1[g] += gwb[:, nf]
        out: list[torch.Tensor | None] = [None, None, None, None]
        for g in range(G):
            out += [None, g_w1[g], g_b1[g], g_us[g]]
        return tuple(out)


class AttentionEncoder(nn.Module):
    """Ownship query attending over waypoint and vertiport tokens; output (N, ``hidden_dim``)."""

    def __init__(self, embed_dim: int = 64, num_heads: int = 4, hidden_dim: int = 256) -> None:
        super().__init__()
        if embed_dim % num_heads:
            raise ValueError(f"embed_dim ({embed_dim}) must be a multiple of num_heads ({num_heads})")
        self.embed_dim = embed_dim
        self.output_dim = hidden_dim
        self.query_net = nn.Sequential(layer_init(nn.Linear(len(QUERY_IDX), embed_dim)), nn.ReLU(inplace=True),
                                       layer_init(nn.Linear(embed_dim, embed_dim)))
        self.wpt_net = nn.Sequential(layer_init(nn.Linear(WPT_FEATURES, embed_dim)), nn.ReLU(inplace=True),
                                     layer_init(nn.Linear(embed_dim, embed_dim)))
        self.vp_net = nn.Sequential(layer_init(nn.Linear(VP_FEATURES, embed_dim)), nn.ReLU(inplace=True),
                                    layer_init(nn.Linear(embed_dim, embed_dim)))
        self.type_embed = nn.Embedding(len(TOKEN_KINDS), embed_dim)
        self.attn = TokenAttention(embed_dim, num_heads)
        self.out = nn.Sequential(layer_init(nn.Linear(2 * embed_dim, hidden_dim)), nn.ReLU(inplace=True),
                                 layer_init(nn.Linear(hidden_dim, hidden_dim)), nn.ReLU(inplace=True))

    def forward(self, obs: torch.Tensor, pad_mask: torch.Tensor | None = None) -> torch.Tensor:
        """``obs`` (N, D) normalised (D = 128 on nyc); ``pad_mask`` (N, N_WPT + V) True = ignore (default:
        all-zero tokens)."""
        query, wpt, vp = split_observation(obs)
        if pad_mask is None:
            pad_mask = padding_mask(wpt, vp)
        q = self.query_net(query)
        # Token = second layer of its kind's MLP (linear) + type embedding: given to the attention in that
        # factored form (TokenAttention.forward_factored), so no (N, T, d) token tensor is ever built.
        groups = [(x, net[0], net[2], self.type_embed.weight[i])
                  for i, (net, x) in enumerate(((self.wpt_net, wpt), (self.vp_net, vp)))]
        # A row with every token masked (an idle slot) would give NaN from the softmax: attend over
        # everything there and zero its context instead.
        empty = pad_mask.all(dim=1)
        ctx = self.attn.forward_factored(q, groups, pad_mask & ~empty[:, None]).masked_fill(empty[:, None], 0.0)
        return self.out(torch.cat([q, ctx], dim=-1))

    def forward_reference(self, obs: torch.Tensor, pad_mask: torch.Tensor | None = None) -> torch.Tensor:
        """:meth:`forward` the plain way, every token built and projected (for the tests: the same function)."""
        query, wpt, vp = split_observation(obs)
        if pad_mask is None:
            pad_mask = padding_mask(wpt, vp)
        q = self.query_net(query)
        tokens = torch.cat([self.wpt_net(wpt) + self.type_embed.weight[0],
                            self.vp_net(vp) + self.type_embed.weight[1]], dim=1)
        empty = pad_mask.all(dim=1)
        ctx = self.attn(q, tokens, pad_mask & ~empty[:, None]).masked_fill(empty[:, None], 0.0)
        return self.out(torch.cat([q, ctx], dim=-1))


# ---------------------------------------------------------------------------------------------- stacked
def stacked_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """K linear layers at once: ``weight`` (K, out, in), ``bias`` (K, out); ``x`` (K, N, in), or (N, in) read
    by all K. Returns (K, N, out)."""
    if x.dim() == 2:
        x = x.expand(weight.shape[0], *x.shape)
    return torch.baddbmm(bias[:, None, :], x, weight.transpose(1, 2))


class StackedAttentionEncoder(nn.Module):
    """K :class:`AttentionEncoder` networks of one architecture that read the same observations, computed
    together: every parameter has a leading dimension K, and each step of the forward pass is one batched
    kernel for all K (``torch.baddbmm``/``bmm`` over K, the per-token part as K·N rows of
    :class:`ChunkedTokenPool`). The twin critics of SACD-A are one of these (K = 2).

    The parameters are named as the plain encoder's, with ``.`` written ``__`` (``query_net__0__weight``
    holds (K, 64, 33)); :meth:`from_state_dicts` / :meth:`state_dicts` convert from and to K plain state
    dicts, so checkpoints keep the plain layout. The output (K, N, ``hidden_dim``) is the plain encoders'
    up to float rounding (tests/drl/test_attention.py).
    """

    def __init__(self, encoders: list[AttentionEncoder]) -> None:
        super().__init__()
        first = encoders[0]
        self.k = len(encoders)
        self.num_heads = first.attn.num_heads
        self.embed_dim = first.embed_dim
        self.output_dim = first.output_dim
        self.names = [name for name, _ in first.named_parameters()]
        self.params = nn.ParameterDict({name.replace(".", "__"): nn.Parameter(torch.stack([
            dict(e.named_parameters())[name].detach() for e in encoders]).clone()) for name in self.names})

    def load_state_dicts(self, state_dicts: list[dict[str, torch.Tensor]]) -> None:
        """Stack K plain :class:`AttentionEncoder` state dicts into the parameters (KeyError on a missing name)."""
        if len(state_dicts) != self.k:
            raise ValueError(f"{len(state_dicts)} state dicts for {self.k} stacked encoders")
        with torch.no_grad():
            for name in self.names:
                self.p(name).copy_(torch.stack([sd[name] for sd in state_dicts]))

    def state_dicts(self) -> list[dict[str, torch.Tensor]]:
        """K plain :class:`AttentionEncoder` state dicts (copies)."""
        return [{name: self.params[name.replace(".", "__")].detach()[i].clone() for name in self.names}
                for i in range(self.k)]

    def p(self, name: str) -> torch.Tensor:
        return self.params[name.replace(".", "__")]

    def forward(self, obs: torch.Tensor, pad_mask: torch.Tensor | None = None) -> torch.Tensor:
        """``obs`` (N, D) normalised, read by all K; returns (K, N, ``hidden_dim``) (see AttentionEncoder)."""
        p = self.p
        query, wpt, vp = split_observation(obs)
        if pad_mask is None:
            pad_mask = padding_mask(wpt, vp)
        n, k, h = obs.shape[0], self.k, self.num_heads
        q = stacked_linear(stacked_linear(query, p("query_net.0.weight"), p("query_net.0.bias")).relu_(),
                           p("query_net.2.weight"), p("query_net.2.bias"))  # (K, N, d)
        const, maps = self._folded()
        flat: list[torch.Tensor] = []
        for (net, x), (query_map, query_bias, _, _) in zip((("wpt_net", wpt), ("vp_net", vp)), maps, strict=True):
            u_s = torch.baddbmm(query_bias[:, None, :], q, query_map).view(k, n, h, -1)
            flat += [x, p(f"{net}.0.weight"), p(f"{net}.0.bias"), u_s]
        empty = pad_mask.all(dim=1)
        pooled_mass = ChunkedTokenPool.run(pad_mask & ~empty[:, None], 2, *flat)
        out = const[:, None, :]
        for (_, _, to_out, mass_to_out), pooled, mass in zip(maps, pooled_mass[:2], pooled_mass[2:], strict=True):
            out = out + torch.bmm(pooled.reshape(k, n, -1), to_out) + torch.bmm(mass, mass_to_out)
        ctx = out.masked_fill(empty[None, :, None], 0.0)
        hid = stacked_linear(torch.cat([q, ctx], dim=-1), p("out.0.weight"), p("out.0.bias")).relu_()
        return stacked_linear(hid, p("out.2.weight"), p("out.2.bias")).relu_()

    def _folded(self) -> tuple[torch.Tensor, list[tuple[torch.Tensor, ...]]]:
        """:meth:`TokenAttention._folded` for K networks at once (:func:`fold_attention`; the critics never act,
        so there is no einsum path to keep bit for bit here)."""
        p = self.p
        return fold_attention(p("attn.q_proj.weight"), p("attn.q_proj.bias"), p("attn.kv_proj.weight"),
                              p("attn.kv_proj.bias"), p("attn.out_proj.weight"), p("attn.out_proj.bias"),
                              [(p(f"{net}.2.weight"), p(f"{net}.2.bias") + p("type_embed.weight")[:, i])
                               for i, net in enumerate(("wpt_net", "vp_net"))], self.num_heads)


class StackedLinear(nn.Module):
    """K ``nn.Linear`` layers of one shape as one module: ``weight`` (K, out, in), ``bias`` (K, out)."""

    def __init__(self, layers: list[nn.Linear]) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.stack([lin.weight.detach() for lin in layers]).clone())
        self.bias = nn.Parameter(torch.stack([lin.bias.detach() for lin in layers]).clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return stacked_linear(x, self.weight, self.bias)


# ---------------------------------------------------------------------------------------------- compile, optimiser
COMPILE_BACKEND = "inductor"  # the tests use "aot_eager": the same captured graphs, forward and backward, no codegen


def compiled(module: nn.Module, dynamic: bool | None = False) -> Any:
    """``torch.compile(module)`` for a learner's update step (its ``compile`` hyper-parameter): a wrapper that
    shares the module's parameters. ``dynamic=False`` specialises on the batch shape (one compile per shape)."""
    return torch.compile(module, backend=COMPILE_BACKEND, dynamic=dynamic)


class Adam(torch.optim.Adam):
    """``torch.optim.Adam`` with ``fused=True``: the same Adam (same state, same hyper-parameters), one kernel
    per step instead of foreach's few per parameter list, ~3x faster on CPU (docs/training.md, Round 5).

    The fused kernel writes the parameters without moving their version counters; :meth:`step` moves them
    itself, because :meth:`TokenAttention._folded`'s cache (and autograd's checks) rely on them. A saved
    state of the unfused Adam (an older ``last.pt``) loads as it is, and stays fused."""

    def __init__(self, params: Any, **kwargs: Any) -> None:
        super().__init__(params, **{**kwargs, "fused": True, "foreach": None})

    def step(self, closure: Any = None) -> Any:
        loss = super().step(closure)
        torch.autograd.graph.increment_version([p for g in self.param_groups for p in g["params"]])
        return loss

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        # the saved groups carry their fused/foreach flags, which load_state_dict would restore
        groups = [{**g, "fused": True, "foreach": None} for g in state_dict["param_groups"]]
        super().load_state_dict({**state_dict, "param_groups": groups})
