"""SACD-A: soft actor-critic for discrete actions (Christodoulou 2019) with the attention encoder.

The networks: docs/training.md#the-networks.

Reads top to bottom: the hyper-parameters (:class:`Args`), the networks (an actor and twin soft-Q critics,
each with its own :class:`~agent_client.drl.attention.AttentionEncoder`), the replay buffer, and the learner
(:class:`SACD`), whose :meth:`SACD.iterate` is one training iteration: ``num_steps`` decision steps of the
batched simulation, every aircraft's transition into the one replay buffer (parameter sharing), and
``updates_per_step`` gradient updates after each step.

Discrete SAC needs no reparameterisation: with a categorical policy every expectation over actions is an
exact sum, so (Christodoulou 2019, eqs. 10-12)

    target     y   = r + γ (1 − d) Σ_a' π(a'|s') [min_i Q̄_i(s', a') − α log π(a'|s')]
    critics    L_Q = Σ_i (Q_i(s, a) − y)²
    actor      L_π = Σ_a π(a|s) [α log π(a|s) − min_i Q_i(s, a)]
    temperature L_α = Σ_a π(a|s) [−α (log π(a|s) + H̄)],   H̄ = 0.98 · log |A|

and the target critics Q̄_i follow the critics by Polyak averaging.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from sim_server.core.actions import N_ACTIONS
from sim_server.core.features import OBS_DIM

from .attention import Adam, AttentionEncoder, StackedAttentionEncoder, StackedLinear, compiled, layer_init
from .experience import FleetStepper, StepBatch
from .nstep import NStepReturns

ALGO = "sacd-a"
METRICS = ("losses/qf1_loss", "losses/qf2_loss", "losses/qf1_values", "losses/actor_loss", "losses/alpha_loss",
           "losses/alpha", "losses/entropy", "charts/buffer_size")


@dataclass
class Args:
    """SACD-A hyper-parameters. Sources: Christodoulou (2019, Table 1), CleanRL ``sac_atari.py``, the paper."""

    num_steps: int = 64
    """decision steps of the batched simulation per training iteration (paper: 64)"""
    gamma: float = 0.99
    """discount factor per 5-s decision step (Christodoulou 2019)"""
    n_step: int = 1
    """steps summed into each replay target before bootstrapping (1: Christodoulou's one-step target; n > 1:
    ``agent_client.drl.nstep``, docs/training.md#sacd-a-n-step-returns-round-9)"""
    buffer_size: int = 1_000_000
    """replay capacity in aircraft transitions (Christodoulou: 1 M; the paper needed 4 M, then 8 M)"""
    keep_buffer_across_tasks: bool = True
    """carry the replay buffer from one curriculum task to the next (the paper's defence against forgetting)"""
    batch_size: int = 256
    """transitions per gradient update (Christodoulou: 64; larger batches suit thousands of aircraft a step)"""
    learning_starts: int = 20_000
    """transitions collected with uniform random actions before learning (Christodoulou: 20,000 steps)"""
    updates_per_step: int = 1
    """gradient updates after every decision step of the batched simulation"""
    policy_lr: float = 3e-4
    """actor learning rate, Adam (Christodoulou 2019)"""
    q_lr: float = 3e-4
    """critic learning rate, Adam (Christodoulou 2019)"""
    alpha_lr: float = 3e-4
    """temperature learning rate, Adam"""
    adam_eps: float = 1e-4
    """Adam epsilon (CleanRL sac_atari)"""
    tau: float = 0.005
    """Polyak coefficient of the target critics, applied every update (Haarnoja et al. 2018)"""
    target_entropy_scale: float = 0.98
    """target entropy = scale · log |A|
    (Christodoulou 2019; docs/training.md#hyper-parameters-and-where-they-come-from)"""
    autotune: bool = True
    """tune the entropy temperature α automatically"""
    alpha_init: float = 0.01
    """initial temperature; small because per-step rewards are ~1e-4 and a flight's bonus is ~1 (ours)"""
    embed_dim: int = 64
    """attention embedding width"""
    num_heads: int = 4
    """attention heads"""
    hidden_dim: int = 256
    """width of the MLP after the attention"""
    compile: bool = False
    """``torch.compile`` the networks of the update step (the batch of ``batch_size`` rows, forward and backward;
    acting stays eager). The same algorithm and weights, to float rounding; one to two minutes of compiling at
    the start of a run (seconds with inductor's cache warm), for ~1.2x updates per second on one CPU core
    (docs/training.md, Speed, Round 5)"""


# ---------------------------------------------------------------------------------------------- networks
class Actor(nn.Module):
    """Categorical policy π(·|s): attention encoder, then one logit per action."""

    def __init__(self, embed_dim: int = 64, num_heads: int = 4, hidden_dim: int = 256) -> None:
        super().__init__()
        self.encoder = AttentionEncoder(embed_dim, num_heads, hidden_dim)
        self.head = layer_init(nn.Linear(hidden_dim, N_ACTIONS), std=0.01)

    def logits(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(probabilities, log-probabilities), each (N, |A|)."""
        logp = F.log_softmax(self.logits(obs), dim=-1)
        return logp.exp(), logp


class SoftQNetwork(nn.Module):
    """Q(s, ·): attention encoder, then one soft Q-value per action."""

    def __init__(self, embed_dim: int = 64, num_heads: int = 4, hidden_dim: int = 256) -> None:
        super().__init__()
        self.encoder = AttentionEncoder(embed_dim, num_heads, hidden_dim)
        self.head = layer_init(nn.Linear(hidden_dim, N_ACTIONS), std=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs))


class TwinSoftQNetwork(nn.Module):
    """K soft-Q networks (the twin critics, K = 2) computed together: one set of kernels for all K
    (:class:`~agent_client.drl.attention.StackedAttentionEncoder`). ``forward`` gives (K, N, |A|), network
    i's Q-values in row i, the same as K :class:`SoftQNetwork` with those weights up to float rounding.
    Checkpoints keep the plain layout: :meth:`state_dicts` / :meth:`load_state_dicts` convert K
    :class:`SoftQNetwork` state dicts."""

    def __init__(self, embed_dim: int = 64, num_heads: int = 4, hidden_dim: int = 256, k: int = 2) -> None:
        super().__init__()
        nets = [SoftQNetwork(embed_dim, num_heads, hidden_dim) for _ in range(k)]  # the plain initialisation
        self.k = k
        self.encoder = StackedAttentionEncoder([net.encoder for net in nets])
        self.head = StackedLinear([net.head for net in nets])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs))

    def state_dicts(self) -> list[dict[str, torch.Tensor]]:
        """K :class:`SoftQNetwork` state dicts (copies)."""
        return [{**{f"encoder.{k}": v for k, v in enc.items()}, "head.weight": self.head.weight.detach()[i].clone(),
                 "head.bias": self.head.bias.detach()[i].clone()}
                for i, enc in enumerate(self.encoder.state_dicts())]

    def load_state_dicts(self, state_dicts: list[dict[str, torch.Tensor]]) -> None:
        """Load K :class:`SoftQNetwork` state dicts (an old checkpoint's ``qf1``, ``qf2``)."""
        self.encoder.load_state_dicts([{k[len("encoder."):]: v for k, v in sd.items() if k.startswith("encoder.")}
                                       for sd in state_dicts])
        with torch.no_grad():
            self.head.weight.copy_(torch.stack([sd["head.weight"] for sd in state_dicts]))
            self.head.bias.copy_(torch.stack([sd["head.bias"] for sd in state_dicts]))


def model_kwargs(args: Args) -> dict[str, int]:
    """What :func:`build_policy` needs to rebuild the actor from a checkpoint."""
    return {"embed_dim": args.embed_dim, "num_heads": args.num_heads, "hidden_dim": args.hidden_dim}


def build_policy(model: dict[str, int]) -> Actor:
    return Actor(**model)


def stacked_optimizer_state(saved: dict[str, Any], optimizer: torch.optim.Optimizer, k: int) -> dict[str, Any]:
    """A saved critic optimiser state for the stacked critics: as it is, or, from a checkpoint of the
    two-network layout (one Adam over ``qf1``'s then ``qf2``'s parameters, k·P of them), each moment of
    parameter i stacked from the K networks' (i, i + P, ...) — the same optimiser state, restacked."""
    params = [p for g in optimizer.param_groups for p in g["params"]]
    old = saved["param_groups"][0]["params"]
    if len(saved["param_groups"]) != 1 or len(old) == len(params):
        return saved
    if len(old) != k * len(params):
        raise ValueError(f"critic optimiser state for {len(old)} parameters, expected {len(params)} or "
                         f"{k * len(params)}")
    n, state = len(params), {}
    for i in range(n):
        parts = [saved["state"].get(old[i + j * n]) for j in range(k)]
        if any(p is None for p in parts):
            continue  # never stepped
        state[i] = {key: (torch.stack([p[key] for p in parts]) if key != "step" else parts[0][key])
                    for key in parts[0]}
    group = {**saved["param_groups"][0], "params": list(range(n))}
    return {"state": state, "param_groups": [group]}


# ---------------------------------------------------------------------------------------------- buffer
class ReplayBuffer:
    """A numpy ring buffer of aircraft transitions (pages are touched only as it fills)."""

    def __init__(self, capacity: int, obs_dim: int = OBS_DIM) -> None:
        if capacity < 1:
            raise ValueError(f"buffer_size must be >= 1, got {capacity}")
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.dones = np.zeros(capacity, dtype=np.float32)
        self.discounts = np.zeros(capacity, dtype=np.float32)  # γ^m of each row's bootstrap (n-step returns)
        self.pos = 0
        self.size = 0

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
            dones: np.ndarray, discounts: np.ndarray | float) -> None:
        n = len(obs)
        discounts = np.broadcast_to(np.asarray(discounts, dtype=np.float32), (n,))
        if n > self.capacity:  # keep the newest
            obs, actions, rewards, next_obs, dones, discounts = (
                x[-self.capacity:] for x in (obs, actions, rewards, next_obs, dones, discounts))
            n = self.capacity
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx] = obs
        self.next_obs[idx] = next_obs
        self.actions[idx] = actions
        self.rewards[idx] = rewards
        self.dones[idx] = dones
        self.discounts[idx] = discounts
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """``(obs, actions, rewards, next_obs, dones, discounts)`` of ``batch_size`` rows drawn uniformly."""
        i = rng.integers(0, self.size, size=batch_size)
        return self.obs[i], self.actions[i], self.rewards[i], self.next_obs[i], self.dones[i], self.discounts[i]


# ---------------------------------------------------------------------------------------------- learner
class SACD:
    """The SACD-A learner: networks, optimisers, replay buffer, one training iteration at a time."""

    algo = ALGO

    def __init__(self, args: Args, device: torch.device | str = "cpu", seed: int = 0) -> None:
        self.args = args
        self.device = torch.device(device)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
        torch.manual_seed(seed)
        kw = model_kwargs(args)
        self.actor = Actor(**kw).to(self.device)
        # the twin critics and their targets, each pair one stacked network (row 0: Q1, row 1: Q2)
        self.qf = TwinSoftQNetwork(**kw).to(self.device)
        self.qf_target = TwinSoftQNetwork(**kw).to(self.device)
        self.log_alpha = torch.tensor(float(np.log(args.alpha_init)), device=self.device, requires_grad=True)
        self.target_entropy = args.target_entropy_scale * float(np.log(N_ACTIONS))
        self.buffer = ReplayBuffer(args.buffer_size)
        # what update() calls: the modules themselves, or (compile) compiled wrappers sharing their parameters,
        # one fixed batch shape (batch_size), so no recompiles; sample_actions always calls the eager actor
        self._actor, self._qf, self._qf_target = self.actor, self.qf, self.qf_target
        if args.compile:
            self._actor, self._qf, self._qf_target = (compiled(m) for m in (self.actor, self.qf, self.qf_target))
        self.env_steps = 0  # aircraft transitions collected
        self.updates = 0
        self._nstep: NStepReturns | None = None  # n_step > 1: the pending returns of the stepper being collected
        self._nstep_of: FleetStepper | None = None
        if args.n_step < 1:
            raise ValueError(f"n_step must be >= 1, got {args.n_step}")
        self.reset_optimizers()
        self._sync_targets()

    def reset_optimizers(self) -> None:
        a = self.args
        # fused Adam (attention.Adam: one kernel per step; it moves the weights' version counters, which
        # attention._folded relies on). Adam is elementwise: one optimiser over the stacked critics is the old
        # one over qf1's and qf2's parameters (same order: every parameter of Q1 and Q2 stacked, see
        # load_state_dict)
        self.q_optimizer = Adam(self.qf.parameters(), lr=a.q_lr, eps=a.adam_eps)
        self.actor_optimizer = Adam(self.actor.parameters(), lr=a.policy_lr, eps=a.adam_eps)
        self.alpha_optimizer = Adam([self.log_alpha], lr=a.alpha_lr, eps=a.adam_eps)

    def _sync_targets(self) -> None:
        self.qf_target.load_state_dict(self.qf.state_dict())

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    @property
    def policy(self) -> Actor:
        return self.actor

    # ------------------------------------------------------------------ acting
    @torch.inference_mode()
    def sample_actions(self, obs: np.ndarray) -> np.ndarray:
        """Actions drawn from π for normalised observations (n, 128)."""
        if len(obs) == 0:
            return np.zeros(0, dtype=np.int64)
        if self.updates == 0 and self.buffer.size < self.args.learning_starts:  # warm-up, before any learning
            return self.rng.integers(0, N_ACTIONS, size=len(obs))
        logits = self.actor.logits(torch.as_tensor(obs, device=self.device))
        return torch.distributions.Categorical(logits=logits).sample().cpu().numpy()

    # ------------------------------------------------------------------ one iteration
    def iterate(self, stepper: FleetStepper) -> dict[str, float]:
        """Collect ``num_steps`` decision steps into the buffer, updating after each; returns mean losses."""
        a = self.args
        stats: dict[str, list[float]] = defaultdict(list)
        for _ in range(a.num_steps):
            sb = stepper.step(self.sample_actions(stepper.obs))
            if len(sb.slots):
                self._store(stepper, sb)
                self.env_steps += len(sb.slots)
            if self.buffer.size >= max(a.learning_starts, a.batch_size):
                for _ in range(a.updates_per_step):
                    for k, v in self.update().items():
                        stats[k].append(v)
        out = {k: float(np.mean(v)) for k, v in stats.items()}
        out["charts/buffer_size"] = float(self.buffer.size)
        out["losses/alpha"] = self.alpha
        return out

    def _store(self, stepper: FleetStepper, sb: StepBatch) -> None:
        """One decision step's transitions into the replay buffer, as n-step ones when ``n_step > 1``."""
        a = self.args
        if a.n_step == 1:
            self.buffer.add(sb.obs, sb.actions, sb.reward, sb.next_obs, sb.done, a.gamma)
            return
        if self._nstep_of is not stepper:  # a new task's stepper: the old one's pending returns are dropped
            self._nstep = NStepReturns(a.n_step, a.gamma, stepper.n_slots, sb.obs.shape[1])
            self._nstep_of = stepper
        t = self._nstep.push(sb)
        if len(t.actions):
            self.buffer.add(t.obs, t.actions, t.returns, t.next_obs, t.done, t.discount)

    def update(self) -> dict[str, float]:
        """One gradient step of the critics, the actor and the temperature on a replay batch."""
        a = self.args
        obs, act, rew, nxt, done, disc = (torch.as_tensor(x, device=self.device)
                                          for x in self.buffer.sample(a.batch_size, self.rng))
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            p_next, logp_next = self._actor(nxt)
            q_next_both = self._qf_target(nxt)
            q_next = torch.min(q_next_both[0], q_next_both[1])
            v_next = (p_next * (q_next - alpha * logp_next)).sum(dim=1)
            target = rew + disc * (1.0 - done) * v_next  # disc: γ^m of the row (γ itself for one-step rows)
        q1_all, q2_all = self._qf(obs).unbind(0)
        q1 = q1_all.gather(1, act[:, None]).squeeze(1)
        q2 = q2_all.gather(1, act[:, None]).squeeze(1)
        qf1_loss = F.mse_loss(q1, target)
        qf2_loss = F.mse_loss(q2, target)
        self.q_optimizer.zero_grad(set_to_none=True)
        (qf1_loss + qf2_loss).backward()
        self.q_optimizer.step()

        # The actor is scored by the critics of this batch (taken before their step, detached).
        p, logp = self._actor(obs)
        q_min = torch.min(q1_all, q2_all).detach()
        actor_loss = (p * (alpha * logp - q_min)).sum(dim=1).mean()
        self.actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optimizer.step()
        entropy = -(p.detach() * logp.detach()).sum(dim=1).mean()

        alpha_loss = torch.zeros(())
        if a.autotune:
            # CRUCIAL: the expectation over actions uses the policy's probabilities, not a sampled action.
            alpha_loss = (p.detach() * (-self.log_alpha.exp() * (logp.detach() + self.target_entropy))).sum(1).mean()
            self.alpha_optimizer.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_optimizer.step()

        with torch.no_grad():
            torch._foreach_lerp_(list(self.qf_target.parameters()), list(self.qf.parameters()), a.tau)
        self.updates += 1
        return {"losses/qf1_loss": qf1_loss.item(), "losses/qf2_loss": qf2_loss.item(),
                "losses/qf1_values": q1.mean().item(), "losses/actor_loss": actor_loss.item(),
                "losses/alpha_loss": alpha_loss.item(), "losses/entropy": entropy.item()}

    # ------------------------------------------------------------------ checkpoints
    def weights(self) -> dict[str, Any]:
        """The networks and the temperature: what a checkpoint keeps and the next task starts from."""
        (q1, q2), (q1_target, q2_target) = self.qf.state_dicts(), self.qf_target.state_dicts()
        return {"actor": self.actor.state_dict(), "qf1": q1, "qf2": q2, "qf1_target": q1_target,
                "qf2_target": q2_target, "log_alpha": self.log_alpha.detach().clone()}

    def load_weights(self, w: dict[str, Any]) -> None:
        self.actor.load_state_dict(w["actor"])
        self.qf.load_state_dicts([w["qf1"], w["qf2"]])
        self.qf_target.load_state_dicts([w["qf1_target"], w["qf2_target"]])
        with torch.no_grad():
            self.log_alpha.copy_(w["log_alpha"])

    def start_task(self, weights: dict[str, Any] | None) -> None:
        """A new curriculum task: start from ``weights`` (the previous task's best), fresh optimisers."""
        if weights is not None:
            self.load_weights(weights)
        self.reset_optimizers()
        if not self.args.keep_buffer_across_tasks:
            self.buffer = ReplayBuffer(self.args.buffer_size)

    def state_dict(self) -> dict[str, Any]:
        """Everything to resume except the replay buffer (gigabytes; it refills)."""
        return {"weights": self.weights(), "q_optimizer": self.q_optimizer.state_dict(),
                "actor_optimizer": self.actor_optimizer.state_dict(),
                "alpha_optimizer": self.alpha_optimizer.state_dict(), "env_steps": self.env_steps,
                "updates": self.updates, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.load_weights(d["weights"])
        self.q_optimizer.load_state_dict(stacked_optimizer_state(d["q_optimizer"], self.q_optimizer, self.qf.k))
        self.actor_optimizer.load_state_dict(d["actor_optimizer"])
        self.alpha_optimizer.load_state_dict(d["alpha_optimizer"])
        self.env_steps = int(d["env_steps"])
        self.updates = int(d["updates"])
        self.rng.bit_generator.state = d["rng"]
