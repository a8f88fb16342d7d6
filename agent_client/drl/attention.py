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


    def forward_factored(self, query: torch.Tensor, groups: list[tuple[torch.Tensor, nn.Linear, torch.Tensor]],
                         pad_mask: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` over tokens given in factored form, without building them.

        Each group is (``hidden`` (N, T_g, d_h), ``linear`` d_h -> d, ``offset`` (d,)) and stands for the
        tokens ``linear(hidden) + offset``; the groups' tokens are concatenated in order (``pad_mask`` covers
        them all). The same function as :meth:`forward` on those tokens, up to float rounding, but cheaper:
        keys and values are linear in the token, so the query is carried into each group's hidden space
        (u = W₂ᵀ W_kᵀ q per head) and the attention-weighted mean of the hidden vectors is carried back
        (W_v W₂ h̄ + mass · W_v c) instead of mapping every token through ``linear`` and ``kv_proj``. That
        is (N·H) small products in place of (N·T) big ones; the key bias adds the same to every score of a
        head and drops out of the softmax.
        """
        n, d = query.shape
        h, dh = self.num_heads, self.head_dim
        w_k, w_v = self.kv_proj.weight.view(2, h, dh, d).unbind(0)  # (H, dh, d) each
        b_v = self.kv_proj.bias[d:].view(h, dh)
        q = self.q_proj(query).view(n, h, dh) * dh**-0.5
        u = torch.einsum("nhe,hed->nhd", q, w_k)  # the query in token space, (N, H, d)
        scores = []
        for hidden, linear, offset in groups:
            u_g = u @ linear.weight  # (N, H, d_h)
            scores.append(u_g @ hidden.transpose(1, 2) + (u @ (linear.bias + offset))[..., None])
        weights = torch.cat(scores, dim=2).masked_fill(pad_mask[:, None, :], float("-inf")).softmax(dim=-1)
        mean = torch.zeros_like(u)  # Σ_t w_t · token_t per head, (N, H, d)
        for w_g, (hidden, linear, offset) in zip(weights.split([g[0].shape[1] for g in groups], dim=2), groups,
                                                strict=True):
            mean = mean + (w_g @ hidden) @ linear.weight.T + w_g.sum(dim=2, keepdim=True) * (linear.bias + offset)
        ctx = torch.einsum("nhd,hed->nhe", mean, w_v) + b_v  # the weights sum to 1: b_v passes once
        return self.out_proj(ctx.reshape(n, d))


class AttentionEncoder(nn.Module):
    """Ownship query attending over waypoint and vertiport tokens; output (N, ``hidden_dim``)."""

    def __init__(self, embed_dim: int = 64, num_heads: int = 4, hidden_dim: int = 256) -> None:
        super().__init__()
        if embed_dim % num_heads:
            raise ValueError(f"embed_dim ({embed_dim}) must be a multiple of num_heads ({num_heads})")
        self.embed_dim = embed_dim
        self.output_dim = hidden_dim
        self.query_net = nn.Sequential(layer_init(nn.Linear(len(QUERY_IDX), embed_dim)), nn.ReLU(),
                                       layer_init(nn.Linear(embed_dim, embed_dim)))
        self.wpt_net = nn.Sequential(layer_init(nn.Linear(WPT_FEATURES, embed_dim)), nn.ReLU(),
                                     layer_init(nn.Linear(embed_dim, embed_dim)))
        self.vp_net = nn.Sequential(layer_init(nn.Linear(VP_FEATURES, embed_dim)), nn.ReLU(),
                                    layer_init(nn.Linear(embed_dim, embed_dim)))
        self.type_embed = nn.Embedding(len(TOKEN_KINDS), embed_dim)
        self.attn = TokenAttention(embed_dim, num_heads)
        self.out = nn.Sequential(layer_init(nn.Linear(2 * embed_dim, hidden_dim)), nn.ReLU(),
                                 layer_init(nn.Linear(hidden_dim, hidden_dim)), nn.ReLU())

    def forward(self, obs: torch.Tensor, pad_mask: torch.Tensor | None = None) -> torch.Tensor:
        """``obs`` (N, D) normalised (D = 128 on nyc); ``pad_mask`` (N, N_WPT + V) True = ignore (default:
        all-zero tokens)."""
        query, wpt, vp = split_observation(obs)
        if pad_mask is None:
            pad_mask = padding_mask(wpt, vp)
        q = self.query_net(query)
        # Token = second layer of its kind's MLP (linear) + type embedding: given to the attention in that
        # factored form (TokenAttention.forward_factored), so no (N, T, d) token tensor is ever built.
        groups = [(torch.relu(net[0](x)), net[2], self.type_embed.weight[i])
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
