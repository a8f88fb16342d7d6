"""Greedy acting with a fixed policy, cheaply: the encoder's forward pass without the module machinery.

A DRL agent in an evaluation acts on a few dozen aircraft per decision step, thousands of steps a day.
At that size the network's arithmetic (~15 MFLOP for 44 rows) is a small part of one
:meth:`AttentionEncoder.forward`: the rest is per-call cost of ~60 small torch operations, module calls,
the autograd Function's bookkeeping and the folded-weight cache check (docs/training.md, "Evaluation").
:class:`GreedyPolicy` takes a snapshot of a policy's weights once (the weight products of
:meth:`TokenAttention._folded` included) and then runs the same kernels on the same operands in the same
order as the module path, so its logits are bit-identical to ``policy.logits(obs)`` (tested), with the
weight-independent parts done in numpy on the normalised array (the padding mask) and nothing recomputed
per call that does not depend on the batch.

A snapshot does not follow later weight changes: build a new one after training steps
(:class:`~agent_client.drl.agents.PolicyAgent` builds one per episode, in ``reset``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from sim_server.core.features import N_WPT, VP_SLICE, WPT_SLICE

from .attention import QUERY_SLICES, VP_FEATURES, WPT_FEATURES, AttentionEncoder, ChunkedTokenPool


def _no_clock(_stage: str) -> None:
    pass


def policy_head(policy: nn.Module) -> nn.Linear:
    """The logits layer of an SACD-A actor (``head``) or a D2MAV-A actor-critic (``actor``)."""
    head = policy.actor if hasattr(policy, "critic") else getattr(policy, "head", None)
    if not isinstance(head, nn.Linear):
        raise TypeError(f"{type(policy).__name__} has no logits layer (head/actor)")
    return head


class GreedyPolicy:
    """``argmax policy.logits(obs)`` for normalised observations, from a snapshot of ``policy``'s weights."""

    @torch.inference_mode()
    def __init__(self, policy: nn.Module) -> None:
        enc: AttentionEncoder = policy.encoder
        was_training = policy.training
        policy.eval()
        try:
            groups = [(None, net[0], net[2], enc.type_embed.weight[i]) for i, net in enumerate((enc.wpt_net,
                                                                                                 enc.vp_net))]
            self._const, maps = enc.attn._folded(groups)  # the same products the module path uses
        finally:
            policy.train(was_training)
        self._maps = maps
        self._num_heads = enc.attn.num_heads
        q1, q2 = enc.query_net[0], enc.query_net[2]
        self._q_layers = ((q1.weight, q1.bias), (q2.weight, q2.bias))
        self._firsts = [(net[0].weight, net[0].bias) for net in (enc.wpt_net, enc.vp_net)]
        o1, o2 = enc.out[0], enc.out[2]
        self._out_layers = ((o1.weight, o1.bias), (o2.weight, o2.bias))
        head = policy_head(policy)
        self._head = (head.weight, head.bias)

    def multiply_adds(self, n_vertiports: int) -> int:
        """Multiply-adds of one row's forward pass with ``n_vertiports`` vertiport tokens (dense, unmasked).

        What the arithmetic of acting costs, whatever the kernels: the benchmark's floor
        (``benchmarks/eval_cost.py --stages``) divides it by this core's matrix-product rate."""
        (q1, _), (q2, _) = self._q_layers
        total = q1.numel() + q2.numel()
        for (w1, _), (query_map, _, to_out, mass_to_out), tokens in zip(self._firsts, self._maps,
                                                                       (N_WPT, n_vertiports), strict=True):
            d_h = w1.shape[0]
            total += query_map.numel() + to_out.numel() + mass_to_out.numel()  # u and s; pooled and mass out
            total += tokens * (w1.numel() + 2 * self._num_heads * d_h)  # hidden; scores; pooled
        return total + sum(w.numel() for w, _ in self._out_layers) + self._head[0].numel()

    @torch.inference_mode()
    def logits(self, obs: np.ndarray, clock: Callable[[str], None] | None = None) -> torch.Tensor:
        """(n, |A|) logits of normalised float32 observations (n, D), as ``policy.logits``.

        ``clock``, if given, is called with each stage's name as it ends (``prepare``, ``query``, ``u_s``,
        ``tokens``, ``context``, ``output``): what the benchmark times; the arithmetic is the same either way."""
        n = obs.shape[0]
        n_vp, rest = divmod(obs.shape[1] - VP_SLICE.start, VP_FEATURES)
        if n_vp < 0 or rest:
            raise ValueError(f"an observation of {obs.shape[1]} features does not end in whole vertiport tokens")
        # padding mask in numpy (exact: a comparison with zero), as attention.padding_mask
        pad = np.concatenate([(obs[:, WPT_SLICE].reshape(n, N_WPT, WPT_FEATURES) == 0).all(axis=2),
                              (obs[:, VP_SLICE.start:].reshape(n, n_vp, VP_FEATURES) == 0).all(axis=2)], axis=1)
        empty = pad.all(axis=1)
        x = torch.from_numpy(obs)
        query = torch.cat([x[:, sl] for sl in QUERY_SLICES], dim=1)
        feats = (x[:, WPT_SLICE].reshape(n, N_WPT, WPT_FEATURES), x[:, VP_SLICE.start:].reshape(n, n_vp, VP_FEATURES))
        tick = clock or _no_clock
        tick("prepare")
        (w1, b1), (w2, b2) = self._q_layers
        q = F.linear(F.linear(query, w1, b1).relu_(), w2, b2)
        tick("query")
        flat: list[torch.Tensor] = []
        for f, (fw, fb), (query_map, query_bias, _, _) in zip(feats, self._firsts, self._maps, strict=True):
            u_s = torch.addmm(query_bias, q, query_map).view(n, self._num_heads, -1)
            flat += [f, fw, fb, u_s[..., :-1], u_s[..., -1]]
        tick("u_s")
        pad_mask = torch.from_numpy(pad & ~empty[:, None])
        _, pooled_mass = ChunkedTokenPool.pool(pad_mask, 2, *flat)
        tick("tokens")
        out = self._const
        for (_, _, to_out, mass_to_out), pooled, mass in zip(self._maps, pooled_mass[:2], pooled_mass[2:],
                                                             strict=True):
            out = out + pooled.reshape(n, -1) @ to_out + mass @ mass_to_out
        ctx = out.masked_fill(torch.from_numpy(empty)[:, None], 0.0)
        tick("context")
        (w1, b1), (w2, b2) = self._out_layers
        h = F.linear(F.linear(torch.cat([q, ctx], dim=-1), w1, b1).relu_(), w2, b2).relu_()
        logits = F.linear(h, *self._head)
        tick("output")
        return logits

    def actions(self, obs: np.ndarray) -> np.ndarray:
        """argmax_a π(a|s) for normalised observations (n, D), int64."""
        if len(obs) == 0:
            return np.zeros(0, dtype=np.int64)
        return self.logits(np.ascontiguousarray(obs, dtype=np.float32)).argmax(dim=-1).numpy().astype(np.int64)
