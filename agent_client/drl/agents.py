"""The DRL agent kinds ``sacd-a`` and ``d2mav-a``: a trained policy behind the :class:`Agent` interface.

``--kind sacd-a:PATH`` loads ``PATH``: a ``best.pt`` written by ``aamcm train``, a task folder holding one, or a
run folder (the ``best.pt`` of its last curriculum task that has one). ``--kind sacd-a`` with no path loads the
policy shipped in the package, ``agent_client/drl/policies/<kind>.pt`` (:func:`shipped_policy`). It acts
greedily (the most probable action) on the normalised observation, every aircraft of a batch in one forward
pass (on the CPU through :class:`~agent_client.drl.inference.GreedyPolicy`, the same logits bit for bit
without the module machinery). The training loop evaluates its current policy through the same class
(:meth:`PolicyAgent.from_policy`), so what is evaluated while training is what is deployed.

An agent loaded from a checkpoint sets torch to one CPU thread (:data:`INFERENCE_THREADS`): its batches
are a few hundred rows, where a second thread only waits, and the processes that load one (an
evaluation worker, an agent host) run one per core. With torch's default (every core) on a loaded
2-core machine, one evaluation day took over 300 s instead of 37 s (docs/training.md, "Speed").
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from protocol.vocabulary import TURN_DEG
from sim_server.core.errors import ConfigError
from sim_server.core.features import normalise

from ..agents.base import Agent, AgentContext, AgentOutput, ObservationBatch
from .checkpoints import checkpoint_days, checkpoint_turns
from .inference import GreedyPolicy

log = logging.getLogger(__name__)

INFERENCE_THREADS = 1
SHIPPED_DIR = Path(__file__).resolve().parent / "policies"  # package data: <kind>.pt, one per DRL kind


def shipped_policy(kind: str) -> Path:
    """The checkpoint that ``--agents KIND`` (no path) loads; ConfigError, one line, when it is not there."""
    p = SHIPPED_DIR / f"{kind}.pt"
    if not p.is_file():
        raise ConfigError(f"{kind}: no shipped policy ({p} is missing); train one with `aamcm train --algo {kind}"
                          f" --out runs/{kind}` and fly it with --agents {kind}:runs/{kind}")
    return p


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file from ``path``: the file itself, ``path/best.pt``, or for a run folder the ``best.pt`` of
    its last task (the order of its ``train.json``, else by name) that has one."""
    p = Path(path)
    if not p.is_dir() or (p / "best.pt").is_file():
        return p / "best.pt" if p.is_dir() else p
    tasks: list[str] = []
    try:
        tasks = list(json.loads((p / "train.json").read_text())["train_args"]["tasks"])
    except (OSError, ValueError, KeyError, TypeError):
        tasks = sorted(d.name for d in p.iterdir() if d.is_dir())
    found = [p / t / "best.pt" for t in tasks if (p / t / "best.pt").is_file()]
    return found[-1] if found else p / "best.pt"


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a training checkpoint (see :func:`resolve_checkpoint`); tensors only, no pickled code."""
    p = resolve_checkpoint(path)
    if not p.is_file():
        raise ConfigError(f"checkpoint not found: {p}")
    try:
        return torch.load(p, map_location=device, weights_only=True)
    except Exception as e:  # a truncated or foreign file: say which
        raise ConfigError(f"cannot read checkpoint {p}: {e}") from None


def build_policy(algo: str, model: dict[str, int]) -> nn.Module:
    """An untrained policy network of ``algo`` with the architecture ``model`` (a checkpoint's ``model``)."""
    if algo == "sacd-a":
        from .sacd import build_policy as build
    elif algo == "d2mav-a":
        from .ppo import build_policy as build
    else:
        raise ConfigError(f"unknown DRL algorithm {algo!r}")
    return build(model)


def policy_from_checkpoint(ckpt: dict[str, Any], device: str | torch.device = "cpu") -> nn.Module:
    net = build_policy(ckpt["algo"], ckpt["model"])
    net.load_state_dict(ckpt["policy"])
    return net.to(device).eval()


@torch.inference_mode()
def greedy_actions(policy: nn.Module, obs: np.ndarray, device: torch.device | str = "cpu") -> np.ndarray:
    """argmax_a π(a|s) for normalised observations (n, 128)."""
    if len(obs) == 0:
        return np.zeros(0, dtype=np.int64)
    logits = policy.logits(torch.as_tensor(obs, dtype=torch.float32, device=device))
    return logits.argmax(dim=-1).cpu().numpy().astype(np.int64)


class PolicyAgent(Agent):
    """A trained attention policy acting greedily for every aircraft it controls."""

    kind = "drl"
    algo = ""

    def __init__(self, context: AgentContext, checkpoint: str | None = None, *, policy: nn.Module | None = None,
                 device: str = "cpu") -> None:
        super().__init__(context, checkpoint)
        self.device = torch.device(device)
        self.info: dict[str, Any] = {}
        self.trained_on: list = []
        self.trained_turns: tuple[float, ...] | None = None  # actions 0..4 [deg]; None: an in-memory policy
        if policy is None:
            if not checkpoint:
                checkpoint = self.checkpoint = str(shipped_policy(self.kind))
            ckpt = load_checkpoint(checkpoint, self.device)
            if self.device.type == "cpu" and torch.get_num_threads() != INFERENCE_THREADS:
                torch.set_num_threads(INFERENCE_THREADS)
            if ckpt.get("algo") != self.algo:
                raise ConfigError(f"{checkpoint} holds a {ckpt.get('algo')!r} policy, not {self.algo!r}")
            policy = policy_from_checkpoint(ckpt, self.device)
            self.info = {k: ckpt.get(k) for k in ("task", "iteration", "eval_score")}
            self.trained_on = checkpoint_days(ckpt)  # DayRanges; aamcm eval refuses overlapping days
            self.trained_turns = checkpoint_turns(ckpt)  # aamcm eval refuses another action set
            if self.trained_turns != TURN_DEG:  # only aamcm eval --turns flies its actions as they were trained
                log.warning("%s: %s was trained with the action-set ablation turns %s deg, not the paper's",
                            self.kind, checkpoint, ",".join(f"{d:g}" for d in self.trained_turns))
            if ckpt.get("task") and ckpt["task"] != context.task:
                log.info("%s: checkpoint trained on %s, flying %s", self.kind, ckpt["task"], context.task)
        self.policy = policy
        self._greedy: GreedyPolicy | None = None  # snapshot of the weights for fast acting (CPU), per episode

    def reset(self) -> None:
        """A new episode: the next :meth:`act` snapshots the policy's weights again (they may have been trained)."""
        self._greedy = None

    @classmethod
    def from_policy(cls, context: AgentContext, policy: nn.Module, device: str | torch.device = "cpu") -> PolicyAgent:
        """Wrap an in-memory policy (the training loop's evaluation)."""
        return cls(context, policy=policy, device=str(device))

    def act(self, batch: ObservationBatch) -> AgentOutput:
        obs = normalise(batch.obs)
        if self.device.type != "cpu":
            return AgentOutput(actions=greedy_actions(self.policy, obs, self.device))
        if self._greedy is None:
            self._greedy = GreedyPolicy(self.policy)
        return AgentOutput(actions=self._greedy.actions(obs))


class SACDAgent(PolicyAgent):
    """SACD-A: soft actor-critic (discrete) with attention; acts with the actor's most probable action."""

    kind = "sacd-a"
    algo = "sacd-a"


class D2MAVAgent(PolicyAgent):
    """D2MAV-A: PPO with attention (shared policy); acts with the policy's most probable action."""

    kind = "d2mav-a"
    algo = "d2mav-a"
