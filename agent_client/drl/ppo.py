"""D2MAV-A: PPO with attention, one shared policy for every aircraft and a centralised learner (Brittain & Wei).

As in D2MA/D2MAV-A, every aircraft runs the same policy on its own observation and one learner trains it on
the experience of all of them (centralised learning, decentralised execution). The network is the
:class:`~agent_client.drl.attention.AttentionEncoder` with a policy head and a value head.

Reads top to bottom: :class:`Args`, the network, and the learner (:class:`PPO`), whose :meth:`PPO.iterate`
is one training iteration: a rollout of ``num_steps`` decision steps of the batched simulation, generalised
advantage estimates per *flight* trajectory, then ``update_epochs`` epochs of minibatch updates of the
clipped objective (Schulman et al. 2017) with an entropy bonus.

GAE per flight. The rollout is kept dense, (T, S) over decision steps and slots, with a ``valid`` mask. A
flight continues from step t to t + 1 on the same slot unless it ended during step t; the advantage
recursion A_t = δ_t + γλ A_{t+1} runs along a slot only while its flight continues. δ_t bootstraps from

* V(s_{t+1}) of the same flight when it continues (for the last step, V of the observation after it);
* V(final observation) when the window cut the flight (a time limit, see ``experience.py``);
* 0 when the flight reached a terminal state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from sim_server.core.actions import N_ACTIONS, NO_ACTION
from sim_server.core.features import OBS_DIM

from .attention import Adam, AttentionEncoder, compiled, layer_init
from .experience import FleetStepper

ALGO = "d2mav-a"
METRICS = ("losses/policy_loss", "losses/value_loss", "losses/entropy", "losses/approx_kl", "losses/old_approx_kl",
           "losses/clipfrac", "losses/explained_variance", "charts/turn_prob")


@dataclass
class Args:
    """D2MAV-A hyper-parameters. Sources: Schulman et al. (2017), CleanRL ``ppo.py``, the paper."""

    num_steps: int = 64
    """decision steps of the batched simulation per rollout / training iteration (paper: 64)"""
    gamma: float = 0.99
    """discount factor per 5-s decision step"""
    gae_lambda: float = 0.95
    """GAE λ (Schulman et al. 2016)"""
    learning_rate: float = 3e-4
    """Adam learning rate (Schulman et al. 2017)"""
    adam_eps: float = 1e-5
    """Adam epsilon (CleanRL ppo)"""
    update_epochs: int = 4
    """epochs over each rollout (CleanRL ppo)"""
    minibatch_size: int = 2048
    """aircraft transitions per minibatch; a rollout is split into ceil(n / this) equal minibatches"""
    clip_coef: float = 0.2
    """surrogate clipping ε (Schulman et al. 2017)"""
    clip_vloss: bool = True
    """clip the value loss as the policy loss (CleanRL ppo)"""
    norm_adv: bool = True
    """normalise advantages per minibatch"""
    ent_coef: float = 0.01
    """entropy bonus coefficient (CleanRL ppo)"""
    vf_coef: float = 0.5
    """value loss coefficient (CleanRL ppo)"""
    max_grad_norm: float = 0.5
    """global gradient-norm clip (CleanRL ppo)"""
    target_kl: float | None = None
    """stop the epochs of an update early when the approximate KL exceeds this (None = never)"""
    embed_dim: int = 64
    """attention embedding width"""
    num_heads: int = 4
    """attention heads"""
    hidden_dim: int = 256
    """width of the MLP after the attention"""
    compile: bool = False
    """``torch.compile`` the network for the minibatch updates (acting stays eager). Each new minibatch size
    compiles anew (minutes; a rollout's row count, and so its minibatch sizes, change with every rollout) and on
    one CPU core it was not faster at 2,048 rows (docs/training.md, Speed, Round 5): off, and best left off"""


# ---------------------------------------------------------------------------------------------- network
class ActorCritic(nn.Module):
    """Shared attention encoder, a policy head (logits) and a value head."""

    def __init__(self, embed_dim: int = 64, num_heads: int = 4, hidden_dim: int = 256) -> None:
        super().__init__()
        self.encoder = AttentionEncoder(embed_dim, num_heads, hidden_dim)
        self.actor = layer_init(nn.Linear(hidden_dim, N_ACTIONS), std=0.01)  # near-uniform start
        self.critic = layer_init(nn.Linear(hidden_dim, 1), std=1.0)

    def logits(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(self.encoder(obs))

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(self.encoder(obs)).squeeze(-1)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.encoder(obs)
        return self.actor(h), self.critic(h).squeeze(-1)


def model_kwargs(args: Args) -> dict[str, int]:
    """What :func:`build_policy` needs to rebuild the network from a checkpoint."""
    return {"embed_dim": args.embed_dim, "num_heads": args.num_heads, "hidden_dim": args.hidden_dim}


def build_policy(model: dict[str, int]) -> ActorCritic:
    return ActorCritic(**model)


def flight_gae(rewards: np.ndarray, values: np.ndarray, valid: np.ndarray, cont: np.ndarray, boot: np.ndarray,
               gamma: float, lam: float) -> np.ndarray:
    """Generalised advantage estimates (Schulman et al. 2016) on a dense (T, S) rollout, per flight.

    ``valid[t, s]``: slot s flew at step t; ``cont[t, s]``: that flight goes on to step t + 1 on slot s;
    ``boot[t, s]``: the value to bootstrap from where the flight does not continue inside the rollout
    (V(final observation) after a window end, V(s_T) after the last step, 0 after a terminal state).
    The recursion A_t = δ_t + γλ A_{t+1} runs only while the flight continues, so no advantage or value
    crosses from one flight to the next flown by the same slot.
    """
    T = rewards.shape[0]
    adv = np.zeros_like(rewards, dtype=np.float32)
    last = np.zeros(rewards.shape[1], dtype=np.float32)
    for t in reversed(range(T)):
        chain = cont[t] & (t < T - 1)
        next_v = np.where(chain, values[min(t + 1, T - 1)], boot[t])
        delta = rewards[t] + gamma * next_v - values[t]
        last = np.where(valid[t], delta + gamma * lam * chain * last, 0.0).astype(np.float32)
        adv[t] = last
    return adv


# ---------------------------------------------------------------------------------------------- learner
class PPO:
    """The D2MAV-A learner: one shared actor-critic, one optimiser, one rollout per iteration."""

    algo = ALGO

    def __init__(self, args: Args, device: torch.device | str = "cpu", seed: int = 0) -> None:
        self.args = args
        self.device = torch.device(device)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 2]))
        torch.manual_seed(seed)
        self.net = ActorCritic(**model_kwargs(args)).to(self.device)
        # what the minibatch updates call: the network, or (compile) a compiled wrapper sharing its parameters
        self._net = compiled(self.net) if args.compile else self.net
        self.env_steps = 0
        self.updates = 0
        self.reset_optimizers()

    def reset_optimizers(self) -> None:
        # fused Adam (attention.Adam: one kernel per step; it moves the weights' version counters, which
        # attention._folded relies on)
        self.optimizer = Adam(self.net.parameters(), lr=self.args.learning_rate, eps=self.args.adam_eps)

    @property
    def policy(self) -> ActorCritic:
        return self.net

    def _t(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, device=self.device)

    @torch.inference_mode()
    def _values(self, obs: np.ndarray) -> np.ndarray:
        return self.net.value(self._t(obs)).cpu().numpy() if len(obs) else np.zeros(0, np.float32)

    # ------------------------------------------------------------------ one iteration
    def iterate(self, stepper: FleetStepper) -> dict[str, float]:
        """One rollout of ``num_steps`` decision steps, GAE per flight, then the PPO update."""
        a = self.args
        T, S = a.num_steps, stepper.n_slots
        obs_b = np.zeros((T, S, OBS_DIM), dtype=np.float32)
        act_b = np.zeros((T, S), dtype=np.int64)
        logp_b = np.zeros((T, S), dtype=np.float32)
        val_b = np.zeros((T, S), dtype=np.float32)
        rew_b = np.zeros((T, S), dtype=np.float32)
        valid = np.zeros((T, S), dtype=bool)
        cont = np.zeros((T, S), dtype=bool)  # the flight goes on to step t + 1 on this slot
        boot = np.zeros((T, S), dtype=np.float32)  # bootstrap value where it does not continue inside the rollout
        turn_p: list[float] = []
        for t in range(T):
            slots, obs = stepper.slots, stepper.obs
            actions = np.zeros(0, dtype=np.int64)
            if len(slots):
                with torch.inference_mode():
                    logits, value = self.net(self._t(obs))
                    dist = torch.distributions.Categorical(logits=logits)
                    act = dist.sample()
                    logp_b[t, slots] = dist.log_prob(act).cpu().numpy()
                    turn_p.append(float(dist.probs[:, :NO_ACTION].sum(dim=1).mean()))
                actions = act.cpu().numpy()
                val_b[t, slots] = value.cpu().numpy()
            sb = stepper.step(actions)
            obs_b[t, slots] = obs
            act_b[t, slots] = actions
            rew_b[t, slots] = sb.reward
            valid[t, slots] = True
            cont[t, slots] = ~sb.ended
            if sb.truncated.any():
                boot[t, slots[sb.truncated]] = self._values(sb.next_obs[sb.truncated])
        flying = np.flatnonzero(cont[T - 1])  # still airborne after the rollout: bootstrap from V(s_T)
        if len(flying):
            pos = np.searchsorted(stepper.slots, flying)  # active slots are sorted; these are among them
            if not np.array_equal(stepper.slots[np.minimum(pos, len(stepper.slots) - 1)], flying):
                raise RuntimeError("PPO rollout: aircraft still flying at its end are not among the active slots")
            boot[T - 1, flying] = self._values(stepper.obs[pos])

        adv = flight_gae(rew_b, val_b, valid, cont, boot, a.gamma, a.gae_lambda)
        ret = adv + val_b

        n = int(valid.sum())
        self.env_steps += n
        out: dict[str, float] = {"charts/turn_prob": float(np.mean(turn_p)) if turn_p else float("nan")}
        if n == 0:
            return out
        out.update(self.update(obs_b[valid], act_b[valid], logp_b[valid], adv[valid], ret[valid], val_b[valid]))
        return out

    def update(self, obs: np.ndarray, actions: np.ndarray, logp: np.ndarray, adv: np.ndarray, ret: np.ndarray,
               values: np.ndarray) -> dict[str, float]:
        """``update_epochs`` epochs of minibatch steps of the clipped PPO objective on one rollout."""
        a = self.args
        b_obs, b_act, b_logp, b_adv, b_ret, b_val = (self._t(x) for x in (obs, actions, logp, adv, ret, values))
        n = len(obs)
        k = max(1, -(-n // a.minibatch_size))
        clipfracs: list[float] = []
        for _epoch in range(a.update_epochs):
            for mb in np.array_split(self.rng.permutation(n), k):
                i = self._t(mb)
                logits, newv = self._net(b_obs[i])
                dist = torch.distributions.Categorical(logits=logits)
                newlogp = dist.log_prob(b_act[i])
                entropy = dist.entropy().mean()
                logratio = newlogp - b_logp[i]
                ratio = logratio.exp()
                with torch.no_grad():
                    # http://joschu.net/blog/kl-approx.html
                    old_approx_kl = (-logratio).mean()
                    approx_kl = ((ratio - 1) - logratio).mean()
                    clipfracs.append(float(((ratio - 1.0).abs() > a.clip_coef).float().mean()))
                mb_adv = b_adv[i]
                if a.norm_adv and len(mb) > 1:
                    mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg_loss = torch.max(-mb_adv * ratio, -mb_adv * ratio.clamp(1 - a.clip_coef, 1 + a.clip_coef)).mean()
                if a.clip_vloss:
                    v_clipped = b_val[i] + (newv - b_val[i]).clamp(-a.clip_coef, a.clip_coef)
                    v_loss = 0.5 * torch.max((newv - b_ret[i]) ** 2, (v_clipped - b_ret[i]) ** 2).mean()
                else:
                    v_loss = 0.5 * ((newv - b_ret[i]) ** 2).mean()
                loss = pg_loss - a.ent_coef * entropy + a.vf_coef * v_loss
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(self.net.parameters(), a.max_grad_norm)
                self.optimizer.step()
                self.updates += 1
            if a.target_kl is not None and float(approx_kl) > a.target_kl:
                break
        var_y = float(np.var(ret))
        explained = float("nan") if var_y == 0 else 1.0 - float(np.var(ret - values)) / var_y
        return {"losses/policy_loss": pg_loss.item(), "losses/value_loss": v_loss.item(),
                "losses/entropy": entropy.item(), "losses/approx_kl": float(approx_kl),
                "losses/old_approx_kl": float(old_approx_kl), "losses/clipfrac": float(np.mean(clipfracs)),
                "losses/explained_variance": explained}

    # ------------------------------------------------------------------ checkpoints
    def weights(self) -> dict[str, Any]:
        return {"net": self.net.state_dict()}

    def load_weights(self, w: dict[str, Any]) -> None:
        self.net.load_state_dict(w["net"])

    def start_task(self, weights: dict[str, Any] | None) -> None:
        """A new curriculum task: start from ``weights`` (the previous task's best), a fresh optimiser."""
        if weights is not None:
            self.load_weights(weights)
        self.reset_optimizers()

    def state_dict(self) -> dict[str, Any]:
        return {"weights": self.weights(), "optimizer": self.optimizer.state_dict(), "env_steps": self.env_steps,
                "updates": self.updates, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.load_weights(d["weights"])
        self.optimizer.load_state_dict(d["optimizer"])
        self.env_steps = int(d["env_steps"])
        self.updates = int(d["updates"])
        self.rng.bit_generator.state = d["rng"]
